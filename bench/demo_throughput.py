"""Demo recording speed with 1 worker against 2 workers (same seeds, same rig).

    python bench/demo_throughput.py [-n 8] [--cameras stereo] [--rand L2]
"""
import argparse
import shutil
import tempfile
import time

from s2r.trainers.demos import DemoConfig, record_demos


def timed(workers: int, a) -> tuple[float, float, int]:
    """(total s, s spent playing after every worker's env was built, steps kept)."""
    out = tempfile.mkdtemp(prefix="s2r-demos-")
    cfg = DemoConfig(task=a.env, robot=a.robot, cameras=a.cameras, rand=a.rand, n=a.n, workers=workers)
    t, tm = time.time(), {}
    ds = record_demos(cfg, out, progress=False, timings=tm)
    dt = time.time() - t
    steps = sum(e["length"] for e in ds.infos)
    shutil.rmtree(out)
    return dt, tm["record_s"], steps


if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("-n", type=int, default=8)
    ap.add_argument("--env", default="PickCube")
    ap.add_argument("--robot", default="panda")
    ap.add_argument("--cameras", default="stereo")
    ap.add_argument("--rand", default="L2")
    a = ap.parse_args()
    t1, r1, s1 = timed(1, a)
    t2, r2, s2 = timed(2, a)
    print(f"{a.env}/{a.robot}/{a.cameras}/{a.rand}, {a.n} episodes kept")
    print(f"1 worker : total {t1:6.1f} s, recording {r1:6.1f} s = {s1 / r1:6.1f} steps/s")
    print(f"2 workers: total {t2:6.1f} s, recording {r2:6.1f} s = {s2 / r2:6.1f} steps/s")
    print(f"speed-up : {t1 / t2:.2f}x total, {(s2 / r2) / (s1 / r1):.2f}x recording (after env creation)")
