"""Importing this module registers every expert."""
from s2r.envs.experts import pick_cube, place_cube, push_cube, stack_cube  # noqa: F401
