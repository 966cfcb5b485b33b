"""Demo recording speed with 1 worker against 2 workers (same seeds, same rig).

    python bench/demo_throughput.py [-n 8] [--cameras stereo] [--rand L2]
"""
import argparse
import shutil
import tempfile
import time

from s2r.trainers.demos import DemoConfig, record_demos


def timed(workers: int, a) -> tuple[float, int]:
    out = tempfile.mkdtemp(prefix="s2r-demos-")
    cfg = DemoConfig(task=a.env, robot=a.robot, cameras=a.cameras, rand=a.rand, n=a.n, workers=workers)
    t = time.time()
    ds = record_demos(cfg, out, progress=False)
    dt = time.time() - t
    steps = sum(e["length"] for e in ds.infos)
    shutil.rmtree(out)
    return dt, steps


if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("-n", type=int, default=8)
    ap.add_argument("--env", default="PickCube")
    ap.add_argument("--robot", default="panda")
    ap.add_argument("--cameras", default="stereo")
    ap.add_argument("--rand", default="L2")
    a = ap.parse_args()
    t1, s1 = timed(1, a)
    t2, s2 = timed(2, a)
    print(f"{a.env}/{a.robot}/{a.cameras}/{a.rand}, {a.n} episodes (wall time includes env creation)")
    print(f"1 worker : {t1:6.1f} s  {s1 / t1:6.1f} steps/s")
    print(f"2 workers: {t2:6.1f} s  {s2 / t2:6.1f} steps/s")
    print(f"speed-up : {t1 / t2:.2f}x")
