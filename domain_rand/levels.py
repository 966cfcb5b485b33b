"""Declarative randomization tables, one per level (L0..L3), each including the lower ones.

Level order follows the ISF-VLA Table II / RoboVerse paper (§V-B) definition:
L0 object initialisation, L1 + materials & scene, L2 + camera, L3 + lighting & reflection.
(The RoboVerse refactor swaps camera and lighting; s2r does not.)

Every factor is a named :class:`Range`. Positions are in units of the robot's spawn box
(``-1..1`` = its half extent, see ``RobotSpec.spawn_half_extent_xy``) so one table serves
every robot; the task scales them. ``s2r rand show L2`` prints a table.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Literal, Sequence

import numpy as np

from s2r.registry import Registry

LEVEL_ORDER = "ISF-VLA/RoboVerse paper order: L0 object init, L1 +materials&scene, L2 +camera, L3 +lighting&reflection"


@dataclass(frozen=True)
class Range:
    """One randomized factor: ``uniform`` in [low, high] (per component), ``randint`` in
    [low, high] inclusive, or ``choice`` among ``choices``; ``size`` > 1 draws a vector."""

    kind: Literal["uniform", "randint", "choice", "fixed"]
    low: float | tuple[float, ...] = 0.0
    high: float | tuple[float, ...] = 0.0
    choices: tuple[Any, ...] = ()
    size: int = 1
    unit: str = ""
    doc: str = ""
    avoid_hues: tuple[float, ...] = ()   # RGB colours: redraw saturated ones within AVOID_HUE_DEG of these

    def sample(self, rng: np.random.Generator) -> Any:
        if self.kind == "fixed":
            return _plain(self.low)
        if self.kind == "choice":
            return self.choices[int(rng.integers(len(self.choices)))]
        if self.kind == "randint":
            v = rng.integers(int(self.low), int(self.high) + 1, size=self.size)
        else:
            lo = np.broadcast_to(np.asarray(self.low, float), (self.size,))
            hi = np.broadcast_to(np.asarray(self.high, float), (self.size,))
            v = rng.uniform(lo, hi)
            for _ in range(100):  # rejection keeps the draw uniform over the allowed colours
                if not _hue_clash(v, self.avoid_hues):
                    break
                v = rng.uniform(lo, hi)
        return _plain(v[0]) if self.size == 1 else [_plain(x) for x in v]

    def contains(self, value: Any) -> bool:
        if self.kind == "fixed":
            return bool(np.allclose(value, self.low))
        if self.kind == "choice":
            return value in self.choices
        v = np.atleast_1d(np.asarray(value, float))
        if v.shape != (self.size,):
            return False
        lo = np.broadcast_to(np.asarray(self.low, float), v.shape)
        hi = np.broadcast_to(np.asarray(self.high, float), v.shape)
        ok = bool(np.all(v >= lo - 1e-9) and np.all(v <= hi + 1e-9)) and not _hue_clash(v, self.avoid_hues)
        return ok and (self.kind != "randint" or bool(np.all(v == np.round(v))))

    def describe(self) -> str:
        if self.kind == "fixed":
            return f"fixed {self.low}"
        if self.kind == "choice":
            return "one of {" + ", ".join(map(str, self.choices)) + "}"
        lo, hi = _fmt(self.low), _fmt(self.high)
        vec = f" x{self.size}" if self.size > 1 and not isinstance(self.low, tuple) else ""
        word = "integer" if self.kind == "randint" else "U"
        avoid = (" not hue " + "/".join(f"{h:g}" for h in self.avoid_hues) + f"±{AVOID_HUE_DEG:g}°"
                 if self.avoid_hues else "")
        return f"{word}[{lo}, {hi}]{vec}{avoid}"


# Scene colours keep clear of the task objects' hues (red cube, green goal / second cube): a
# green wall or a green ball beside "the green target" makes the instruction ambiguous, and
# on held-out L2 scenes such confusers were where a policy's goal estimate failed (5 of 20
# episodes with > 6 cm median error had a saturated green table, floor, wall or distractor).
TASK_HUES = (0.0, 120.0)
AVOID_HUE_DEG = 30.0
AVOID_MIN_SATURATION = 0.3


def _hue_clash(rgb: np.ndarray, hues: tuple[float, ...]) -> bool:
    if not hues or rgb.shape != (3,):
        return False
    import colorsys

    h, s, _v = colorsys.rgb_to_hsv(*(float(x) for x in rgb))
    if s < AVOID_MIN_SATURATION:
        return False  # greys and pastels are no confusers
    return any(abs((h * 360.0 - t + 180.0) % 360.0 - 180.0) < AVOID_HUE_DEG for t in hues)


def _plain(v: Any) -> Any:
    if isinstance(v, np.generic):
        return v.item()
    if isinstance(v, np.ndarray):
        return v.tolist()
    return v


def _fmt(v: float | tuple[float, ...]) -> str:
    if isinstance(v, tuple):
        return "(" + ", ".join(f"{x:g}" for x in v) + ")"
    return f"{v:g}"


def U(low, high, size: int = 1, unit: str = "", doc: str = "", avoid_hues: tuple[float, ...] = ()) -> Range:
    if isinstance(low, (list, tuple)):
        size = len(low)
        low, high = tuple(low), tuple(high)
    return Range("uniform", low, high, size=size, unit=unit, doc=doc, avoid_hues=tuple(avoid_hues))


def I(low: int, high: int, unit: str = "", doc: str = "") -> Range:
    return Range("randint", low, high, unit=unit, doc=doc)


def C(choices: Sequence[Any], doc: str = "") -> Range:
    return Range("choice", choices=tuple(choices), doc=doc)


def F(value: Any, unit: str = "", doc: str = "") -> Range:
    return Range("fixed", value, value, unit=unit, doc=doc)


# Procedural texture names understood by s2r.envs.scene (kept low-cost: 64x64 images).
TEXTURES = ("none", "checker", "stripes", "noise", "grain")

# ---- the four tables --------------------------------------------------------------------

_L0: dict[str, Range] = {
    "object.xy": U((-1.0, -1.0), (1.0, 1.0), unit="spawn box", doc="object centre in the robot's spawn box"),
    "object.yaw": U(-math.pi, math.pi, unit="rad", doc="object yaw (flat on the table)"),
    "object2.xy": U((-1.0, -1.0), (1.0, 1.0), unit="spawn box", doc="second object (StackCube base cube) centre"),
    "object2.yaw": U(-math.pi, math.pi, unit="rad", doc="second object yaw"),
    "goal.xy": U((-1.0, -1.0), (1.0, 1.0), unit="spawn box", doc="goal / target region centre"),
    "goal.height": U(0.0, 1.0, unit="fraction", doc="PickCube goal height as a fraction of the task's max height"),
    "robot.qpos_noise": U(-0.02, 0.02, size=7, unit="rad", doc="added to rest qpos (arm joints; gripper ignored)"),
    "instruction": I(0, 10**6, doc="index (mod the task's list length) of the episode's instruction"),
}

_L1: dict[str, Range] = {
    "table.rgb": U((0.25, 0.2, 0.15), (0.95, 0.9, 0.85), doc="table colour", avoid_hues=TASK_HUES),
    "table.texture": C(TEXTURES, doc="table texture"),
    "floor.rgb": U((0.05, 0.05, 0.05), (0.8, 0.8, 0.8), doc="floor colour", avoid_hues=TASK_HUES),
    "floor.texture": C(TEXTURES, doc="floor texture"),
    "background.rgb": U((0.05, 0.05, 0.05), (0.95, 0.95, 0.95), doc="background wall colour", avoid_hues=TASK_HUES),
    "background.texture": C(TEXTURES, doc="background texture"),
    "object.hue_shift": U(-0.06, 0.06, unit="hue", doc="object colour hue jitter (keeps 'red' red so instructions stay true)"),
    "object.saturation": U(0.55, 1.0, doc="object colour saturation"),
    "object.value": U(0.45, 1.0, doc="object colour value"),
    "distractors.count": I(0, 3, doc="low-poly visual distractors outside the task region"),
    "distractors.shape": C(("box", "sphere", "cylinder"), doc="shape of each distractor (drawn per distractor)"),
    "distractors.size": U(0.012, 0.03, unit="m", doc="half size of each distractor"),
    "distractors.rgb": U((0.0, 0.0, 0.0), (1.0, 1.0, 1.0), doc="colour of each distractor", avoid_hues=TASK_HUES),
    "distractors.polar": U((0.0, 1.4), (2 * math.pi, 2.2), doc="(angle rad, radius in spawn-box units) around the workspace centre"),
}

_L2: dict[str, Range] = {
    "camera.eye_offset": U((-0.05, -0.05, -0.04), (0.05, 0.05, 0.04), unit="m", doc="static camera eye offset (rig moves rigidly)"),
    "camera.target_offset": U((-0.03, -0.03, -0.02), (0.03, 0.03, 0.02), unit="m", doc="look-at point offset"),
    "camera.roll": U(-0.05, 0.05, unit="rad", doc="roll about the optical axis"),
    "camera.fov_scale": U(0.92, 1.08, doc="focal length scale (fx = fy)"),
    "camera.principal_offset": U((-2.0, -2.0), (2.0, 2.0), unit="px@128", doc="principal point shift, scaled to the image size"),
    "wrist.offset": U((-0.005, -0.005, -0.005), (0.005, 0.005, 0.005), unit="m", doc="wrist camera mount offset"),
    "wrist.tilt": U(-0.05, 0.05, unit="rad", doc="wrist camera pitch jitter"),
}

_L3: dict[str, Range] = {
    "light.count": I(1, 3, doc="number of directional lights"),
    "light.azimuth": U(0.0, 2 * math.pi, unit="rad", doc="direction of each light"),
    "light.elevation": U(0.5, 1.45, unit="rad", doc="elevation of each light above the horizon"),
    "light.temperature": U(3000.0, 8000.0, unit="K", doc="colour temperature of each light"),
    "light.intensity": U(0.2, 1.0, doc="intensity of each light (scales its colour)"),
    "light.ambient": U(0.08, 0.4, doc="ambient light level"),
    "material.roughness": U(0.0, 1.0, doc="roughness of table, floor, background, objects"),
    "material.metallic": U(0.0, 1.0, doc="metallic of table, floor, background, objects"),
    "material.specular": U(0.0, 1.0, doc="specular of table, floor, background, objects"),
}

# What a factor is set to when its level is off (the L0 look).
DEFAULTS: dict[str, Any] = {
    "table.rgb": [0.62, 0.5, 0.38], "table.texture": "none",
    "floor.rgb": [0.3, 0.3, 0.32], "floor.texture": "none",
    "background.rgb": [0.75, 0.75, 0.78], "background.texture": "none",
    "object.hue_shift": 0.0, "object.saturation": 0.9, "object.value": 0.9,
    "distractors.count": 0,
    "camera.eye_offset": [0.0, 0.0, 0.0], "camera.target_offset": [0.0, 0.0, 0.0],
    "camera.roll": 0.0, "camera.fov_scale": 1.0, "camera.principal_offset": [0.0, 0.0],
    "wrist.offset": [0.0, 0.0, 0.0], "wrist.tilt": 0.0,
    "light.count": 2, "light.azimuth": [0.8, 3.9], "light.elevation": [0.9, 1.3],
    "light.temperature": [6500.0, 6500.0], "light.intensity": [0.6, 0.25], "light.ambient": 0.25,
    "material.roughness": 0.7, "material.metallic": 0.0, "material.specular": 0.3,
}

# Factors drawn once per item (distractor / light) rather than once per episode.
PER_ITEM = {"distractors.shape": "distractors.count", "distractors.size": "distractors.count",
            "distractors.rgb": "distractors.count", "distractors.polar": "distractors.count",
            "light.azimuth": "light.count", "light.elevation": "light.count",
            "light.temperature": "light.count", "light.intensity": "light.count"}


@dataclass(frozen=True)
class Level:
    name: str
    title: str
    ranges: dict[str, Range] = field(default_factory=dict)
    order: str = LEVEL_ORDER

    def groups(self) -> list[str]:
        return sorted({k.split(".")[0] for k in self.ranges})


LEVELS: Registry[Level] = Registry("randomization level")


def _register(name: str, title: str, *tables: dict[str, Range]) -> Level:
    merged: dict[str, Range] = {}
    for t in tables:
        merged.update(t)
    return LEVELS.register(name)(Level(name, title, merged))


_register("L0", "object initial poses (+ instruction)", _L0)
_register("L1", "L0 + materials & scene (table/floor/background colour+texture, object colour, distractors)", _L0, _L1)
_register("L2", "L1 + camera pose and intrinsics", _L0, _L1, _L2)
_register("L3", "L2 + lighting and reflection (lights, roughness/metallic/specular)", _L0, _L1, _L2, _L3)


def get_level(name: str) -> Level:
    return LEVELS.get(name)


def format_level(level: Level) -> str:
    """The table ``s2r rand show`` prints: one row per factor, grouped, with the level it enters at."""
    intro = {k: "L0" for k in _L0} | {k: "L1" for k in _L1} | {k: "L2" for k in _L2} | {k: "L3" for k in _L3}
    rows = [(k, intro[k], r.describe() + (f" {r.unit}" if r.unit else ""), r.doc) for k, r in level.ranges.items()]
    w0 = max(len(r[0]) for r in rows)
    w2 = max(len(r[2]) for r in rows)
    lines = [f"Randomization level {level.name}: {level.title}", f"Level order: {level.order}", ""]
    lines.append(f"{'factor'.ljust(w0)}  from  {'range'.ljust(w2)}  meaning")
    for k, lvl, rng_, doc in rows:
        lines.append(f"{k.ljust(w0)}  {lvl:4}  {rng_.ljust(w2)}  {doc}")
    off = [k for k in DEFAULTS if k not in level.ranges]
    if off:
        lines += ["", "Fixed at this level: " + ", ".join(f"{k}={DEFAULTS[k]}" for k in off)]
    return "\n".join(lines)
