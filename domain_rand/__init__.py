"""Randomization levels L0..L3 (declarative tables), seeded draws and transfer noise."""
from s2r.domain_rand.levels import LEVEL_ORDER, LEVELS, Level, Range, format_level, get_level
from s2r.domain_rand.sampler import check_draw, sample_draw

__all__ = ["LEVELS", "LEVEL_ORDER", "Level", "Range", "check_draw", "format_level", "get_level", "sample_draw"]
