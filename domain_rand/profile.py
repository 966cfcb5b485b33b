"""Transfer profiles: transfer randomization ranges measured on a real arm (``s2r sysid``'s output,
``--transfer-profile`` of ``s2r train`` and ``s2r eval``).

A profile is a YAML file whose ``ranges`` replace entries of ``domain_rand.transfer.TRANSFER``
(same keys, same kind: an integer range for ``transfer.action_latency``, uniform otherwise);
the groups that are switched on still decide what is drawn at all. ``fitted`` records what
sysid measured, for the reader::

    s2r_transfer_profile: 1
    robot: piper
    fitted: {action_latency_s: 0.101, action_latency_steps: 2, stiffness_scale: 0.73, ...}
    ranges:
      transfer.action_latency: [1, 3]
      transfer.stiffness_scale: [0.66, 0.80]
      transfer.damping_scale: [1.21, 1.48]
"""
from __future__ import annotations

import functools
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

from s2r.domain_rand.levels import I, Range, U
from s2r.domain_rand.transfer import TRANSFER, TRANSFER_KEYS
from s2r.errors import S2RError

FORMAT = 1
# keys whose values must be > 0 (scales); the others must be >= 0
_POSITIVE = {"transfer.mass_scale", "transfer.stiffness_scale", "transfer.damping_scale", "transfer.image_gain",
             "transfer.friction"}
_SIGNED = {"transfer.image_bias"}


@dataclass
class TransferProfile:
    ranges: dict[str, tuple[float, float]]
    robot: str = ""
    fitted: dict[str, Any] = field(default_factory=dict)

    def range_of(self, key: str) -> Range:
        """The profile's range for ``key`` in the kind of the nominal table's."""
        nominal = _nominal(key)
        lo, hi = self.ranges[key]
        if nominal.kind == "randint":
            return I(int(lo), int(hi), unit=nominal.unit, doc=nominal.doc)
        return U(float(lo), float(hi), unit=nominal.unit, doc=nominal.doc)

    def table(self) -> dict[str, dict[str, Range]]:
        """``TRANSFER`` with this profile's ranges in place of the nominal ones."""
        return {g: {k: (self.range_of(k) if k in self.ranges else r) for k, r in rows.items()}
                for g, rows in TRANSFER.items()}

    def to_dict(self) -> dict[str, Any]:
        return {"s2r_transfer_profile": FORMAT, "robot": self.robot, "fitted": self.fitted,
                "ranges": {k: [_plain(a), _plain(b)] for k, (a, b) in self.ranges.items()}}


def _plain(x: float) -> float | int:
    return int(x) if float(x).is_integer() else round(float(x), 6)


def _nominal(key: str) -> Range:
    for rows in TRANSFER.values():
        if key in rows:
            return rows[key]
    raise S2RError(f"Transfer profile range {key!r} is not a transfer value; accepted: {', '.join(TRANSFER_KEYS)}.")


def check_profile(data: Any, where: str) -> TransferProfile:
    """A :class:`TransferProfile` from a loaded YAML mapping; S2RError naming what is wrong."""
    if not isinstance(data, Mapping) or data.get("s2r_transfer_profile") != FORMAT or not isinstance(
            data.get("ranges"), Mapping):
        raise S2RError(f"{where} is not an s2r transfer profile: expected a mapping with s2r_transfer_profile: "
                       f"{FORMAT} and ranges: {{transfer key: [low, high]}} (written by `s2r sysid`).")
    ranges: dict[str, tuple[float, float]] = {}
    for key, v in data["ranges"].items():
        nominal = _nominal(str(key))
        ok = isinstance(v, (list, tuple)) and len(v) == 2 and all(
            isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) for x in v)
        if ok:
            lo, hi = float(v[0]), float(v[1])
            ok = lo <= hi and (key in _SIGNED or (lo > 0 if key in _POSITIVE else lo >= 0))
            ok = ok and (nominal.kind != "randint" or (lo.is_integer() and hi.is_integer()))
        if not ok:
            kind = "whole numbers" if nominal.kind == "randint" else "numbers"
            sign = "" if key in _SIGNED else (" above 0" if key in _POSITIVE else " of at least 0")
            raise S2RError(f"{where}: range {key} must be [low, high] with low <= high, {kind}{sign} "
                           f"({nominal.doc}, nominal {nominal.describe()}); got {v!r}.")
        ranges[str(key)] = (lo, hi)
    fitted = data.get("fitted") or {}
    return TransferProfile(ranges, str(data.get("robot") or ""), dict(fitted) if isinstance(fitted, Mapping) else {})


def load_profile(path: str | os.PathLike) -> TransferProfile:
    import yaml

    p = Path(path)
    try:
        data = yaml.safe_load(p.read_text())
    except (OSError, yaml.YAMLError) as e:
        raise S2RError(f"Cannot read the transfer profile {str(path)!r}: {e}") from None
    return check_profile(data, f"Transfer profile {str(path)!r}")


@functools.lru_cache(maxsize=8)
def _cached_table(path: str, mtime: float) -> dict[str, dict[str, Range]]:
    return load_profile(path).table()


def transfer_table(path: str | os.PathLike | None) -> dict[str, dict[str, Range]]:
    """The ranges the env draws from: ``TRANSFER``, or with the profile at ``path`` applied."""
    if not path:
        return TRANSFER
    p = Path(path)
    if not p.is_file():
        raise S2RError(f"Transfer profile {str(path)!r} does not exist (write one with `s2r sysid LOG --robot R`).")
    return _cached_table(str(p.resolve()), p.stat().st_mtime)


def save_profile(profile: TransferProfile, path: str | os.PathLike) -> Path:
    import yaml

    from s2r.io import write_text_atomic

    check_profile(profile.to_dict(), "The profile to save")
    write_text_atomic(path, yaml.safe_dump(profile.to_dict(), sort_keys=False))
    return Path(path)


def profile_from_fit(fit: Any, spread: float = 0.1, latency_spread: int = 1) -> TransferProfile:
    """The profile centred on a :class:`~s2r.domain_rand.sysid.SysIdResult`: the arm joints'
    median latency in whole control steps ± ``latency_spread``, their gain scales ± ``spread``
    (relative) or ± 2 bootstrap std, whichever is wider, widened to the gain level that fits the
    log as well (``level_low`` .. ``level_high``: a log that does not pin the level down gives a
    range that says so)."""
    import numpy as np

    arm = fit.arm_mask()
    lat_s = float(np.median(fit.latency_s[arm]))
    steps = int(round(float(np.median(fit.latency_steps[arm]))))
    rows: dict[str, tuple[float, float]] = {
        "transfer.action_latency": (max(0, steps - latency_spread), steps + latency_spread)}
    fitted: dict[str, Any] = {"action_latency_s": round(lat_s, 4), "action_latency_steps": steps}
    for key, val, std in (("stiffness_scale", fit.stiffness_scale, fit.stiffness_scale_std),
                          ("damping_scale", fit.damping_scale, fit.damping_scale_std)):
        v = float(np.median(val[arm]))
        s = float(np.nan_to_num(np.median(std[arm]), nan=0.0))
        half = max(spread * v, 2 * s)
        lo, hi = max(v - half, 0.05 * v), v + half
        if getattr(fit, "level_low", None) is not None:
            lo = min(lo, v * float(np.median(fit.level_low[arm])))
            hi = max(hi, v * float(np.median(fit.level_high[arm])))
        rows[f"transfer.{key}"] = (round(lo, 4), round(hi, 4))
        fitted[key], fitted[f"{key}_std"] = round(v, 4), round(s, 4)
    if fit.gripper:
        g = ~arm
        fitted["gripper"] = {"latency_s": round(float(np.median(fit.latency_s[g])), 4),
                             "stiffness_scale": round(float(np.median(fit.stiffness_scale[g])), 4),
                             "damping_scale": round(float(np.median(fit.damping_scale[g])), 4)}
    fitted["rms_before_rad"] = round(float(np.mean(fit.rms_before)), 5)
    fitted["rms_after_rad"] = round(float(np.mean(fit.rms_after)), 5)
    return TransferProfile(rows, fit.robot, fitted)
