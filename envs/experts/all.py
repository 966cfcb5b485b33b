"""Importing this module registers every expert."""
from s2r.envs.experts import pick_cube  # noqa: F401
