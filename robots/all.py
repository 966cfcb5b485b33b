"""Importing this module registers every robot (spec + ManiSkill agent)."""
from s2r.robots import panda, piper, widowx  # noqa: F401
