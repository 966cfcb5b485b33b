"""Expert success per task x robot at L0 and L3 (the table in docs/demos.md).

    python bench/expert_success.py [-n 20] [--levels L0 L3]
"""
import argparse
import time

from s2r.trainers.demos import expert_success_table

if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("-n", type=int, default=20)
    ap.add_argument("--levels", nargs="+", default=["L0", "L3"])
    ap.add_argument("--tasks", nargs="*", default=None)
    ap.add_argument("--robots", nargs="*", default=None)
    ap.add_argument("--workers", type=int, default=2)
    a = ap.parse_args()
    t = time.time()
    print(expert_success_table(a.tasks, a.robots, a.levels, n=a.n, workers=a.workers))
    print(f"\n{a.n} episodes per cell, seeds 10000.., wall {time.time() - t:.0f} s")
