"""``s2r doctor``: versions, the Vulkan device SAPIEN picks, and the cost of one rendered frame.

The render probe runs in a child process: a missing or too-old Vulkan driver can abort the
interpreter inside SAPIEN's C++ code, and the doctor must still print the fix.
"""
from __future__ import annotations

import json
import os
import platform
import subprocess
import sys
from dataclasses import dataclass
from importlib.metadata import PackageNotFoundError, version

MIN_MESA = (24, 3)
APT_FIX = (
    "echo 'deb http://deb.debian.org/debian bookworm-backports main' | "
    "sudo tee /etc/apt/sources.list.d/s2r-backports.list && sudo apt-get update && "
    "sudo apt-get install -y -t bookworm-backports mesa-vulkan-drivers libvulkan1"
    "  (or simply: bash scripts/setup.sh)"
)

PACKAGES = ["torch", "mani_skill", "sapien", "torchrl", "tensordict", "gymnasium", "numpy",
            "open3d", "opencv-python-headless", "mcap"]


@dataclass
class ProbeResult:
    ok: bool
    device: str = ""
    ms_per_frame: float = float("nan")
    triangles: int = -1
    error: str = ""


def package_versions() -> dict[str, str]:
    out = {"python": platform.python_version()}
    for p in PACKAGES:
        try:
            out[p] = version(p)
        except PackageNotFoundError:
            out[p] = "not installed"
    return out


def mesa_version() -> str:
    try:
        return subprocess.run(
            ["dpkg-query", "-W", "-f=${Version}", "mesa-vulkan-drivers"],
            capture_output=True, text=True, timeout=10,
        ).stdout.strip() or "not installed"
    except (OSError, subprocess.TimeoutExpired):
        return "unknown"


def mesa_too_old(v: str) -> bool:
    try:
        major, minor = (int(x) for x in v.split(".")[:2])
    except ValueError:
        return v == "not installed"
    return (major, minor) < MIN_MESA


def icd_problem() -> str | None:
    """A VK_ICD_FILENAMES entry that points at a missing file silently hides every driver."""
    for var in ("VK_ICD_FILENAMES", "VK_DRIVER_FILES"):
        for f in filter(None, os.environ.get(var, "").split(os.pathsep)):
            if not os.path.isfile(f):
                return f"{var} points at {f!r}, which does not exist"
    return None


PROBE = r"""
import json, sys, time
out = {}
try:
    import sapien
    summary = sapien.render.get_device_summary()
    out["summary"] = summary
    from s2r.doctor_scene import render_probe
    out.update(render_probe())
    out["ok"] = True
except Exception as e:
    out["ok"] = False
    out["error"] = f"{type(e).__name__}: {e}"
print("S2R_PROBE" + json.dumps(out))
"""


def run_probe(timeout: float = 300.0) -> ProbeResult:
    try:
        p = subprocess.run([sys.executable, "-c", PROBE], capture_output=True, text=True,
                           timeout=timeout)
    except subprocess.TimeoutExpired:
        return ProbeResult(False, error=f"render probe did not finish within {timeout:.0f} s")
    line = next((ln for ln in p.stdout.splitlines() if ln.startswith("S2R_PROBE")), None)
    if line is None:
        tail = (p.stderr or p.stdout).strip().splitlines()[-3:]
        return ProbeResult(False, error=f"render probe crashed (exit {p.returncode}): {' | '.join(tail)}")
    d = json.loads(line[len("S2R_PROBE"):])
    dev = _device_line(d.get("summary", ""))
    if not d.get("ok"):
        return ProbeResult(False, device=dev, error=d.get("error", "unknown error"))
    return ProbeResult(True, device=dev, ms_per_frame=d["ms_per_frame"], triangles=d["triangles"])


def _device_line(summary: str) -> str:
    """First 'GPU: ...' entry SAPIEN marks as supported."""
    blocks = summary.split("GPU:")[1:]
    for b in blocks:
        if "Supported: 1" in b:
            return b.splitlines()[0].strip()
    return blocks[0].splitlines()[0].strip() if blocks else ""


def doctor(render: bool = True) -> int:
    for k, v in package_versions().items():
        print(f"{k:>24}: {v}")
    mesa = mesa_version()
    print(f"{'mesa-vulkan-drivers':>24}: {mesa}")
    problems = []
    if (p := icd_problem()) is not None:
        problems.append(p)
    if mesa_too_old(mesa):
        problems.append(f"mesa-vulkan-drivers {mesa} is older than {MIN_MESA[0]}.{MIN_MESA[1]}; "
                        "SAPIEN's renderer needs descriptorBindingPartiallyBound from a newer lavapipe")
    if render:
        r = run_probe()
        print(f"{'vulkan device':>24}: {r.device or 'none'}")
        if r.ok:
            print(f"{'render 128x128':>24}: {r.ms_per_frame:.1f} ms/frame "
                  f"({r.triangles} visual triangles in the scene)")
        else:
            problems.append(f"SAPIEN could not render: {r.error}")
    if problems:
        print("\nProblems found:", file=sys.stderr)
        for p in problems:
            print(f"  - {p}", file=sys.stderr)
        print(f"\nFix (Debian 12): {APT_FIX}", file=sys.stderr)
        print("and unset VK_ICD_FILENAMES if it points at a missing file.", file=sys.stderr)
        return 1
    print("\nall good")
    return 0
