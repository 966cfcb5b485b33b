"""Seeded draws from a level table: same seed, same draw (a JSON-able dict)."""
from __future__ import annotations

import zlib
from typing import Any

import numpy as np

from s2r.domain_rand.levels import DEFAULTS, PER_ITEM, Level, get_level


def sample_draw(level: Level | str, seed: int) -> dict[str, Any]:
    """Draw every factor of ``level`` from ``np.random.default_rng(seed)``.

    Factors in ``PER_ITEM`` are lists with one value per distractor/light; factors of higher
    levels take their ``DEFAULTS`` value. Keys are sorted so the draw order (and hence the
    draw) depends only on the table, not on dict insertion order.
    """
    level = get_level(level) if isinstance(level, str) else level
    draw: dict[str, Any] = {"level": level.name, "seed": int(seed)}
    counts: dict[str, int] = {}
    per_item = sorted(k for k in level.ranges if k in PER_ITEM)
    for key in sorted(k for k in level.ranges if k not in PER_ITEM):
        draw[key] = level.ranges[key].sample(_factor_rng(seed, key))
        if key.endswith(".count"):
            counts[key] = int(draw[key])
    for key, default in DEFAULTS.items():
        draw.setdefault(key, default)
        if key.endswith(".count"):
            counts.setdefault(key, int(draw[key]))
    for key in per_item:
        rng = _factor_rng(seed, key)
        draw[key] = [level.ranges[key].sample(rng) for _ in range(counts[PER_ITEM[key]])]
    return draw


def _factor_rng(seed: int, key: str) -> np.random.Generator:
    # One stream per factor: a seed gives the same object poses at L0 and at L3, so results
    # across levels are paired, and adding a factor never shifts the others.
    return np.random.default_rng([int(seed) & 0xFFFFFFFF, zlib.crc32(key.encode())])


def check_draw(level: Level | str, draw: dict[str, Any]) -> list[str]:
    """Names of factors whose drawn value lies outside its range (empty = all inside)."""
    level = get_level(level) if isinstance(level, str) else level
    bad = []
    for key, rng_ in level.ranges.items():
        values = draw[key] if key in PER_ITEM else [draw[key]]
        if not all(rng_.contains(v) for v in values):
            bad.append(key)
    return bad
