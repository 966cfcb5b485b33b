"""What a local worker process costs before its first episode: a pool of two workers, each building
a PickCube env and resetting it once, started twice in a row, from freshly spawned interpreters
(``spawn``) and from the trainers' preloaded forkserver (``trainers.processes.worker_context``).

    python bench/worker_startup.py [--rounds 2]

Prints per start method and round the pool's wall time (start, env, reset, results back) and the
CPU seconds inside each worker's task (imports it still had to do, env creation, the reset).
"""
from __future__ import annotations

import argparse
import concurrent.futures as cf
import multiprocessing as mp
import time


def build_env(_: int) -> float:
    """CPU seconds to import the env code (if not yet imported), build an env and reset it."""
    t0 = time.process_time()
    from s2r.envs import make_env

    env = make_env("PickCube", "panda", "front", "L0", image_size=(32, 32))
    env.reset(seed=0)
    env.close()
    return time.process_time() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rounds", type=int, default=2, help="pools started one after another per method (default 2)")
    a = ap.parse_args()
    from s2r.trainers.processes import worker_context

    print("| start method | round | pool wall s | CPU s in each worker |")
    print("|---|---|---|---|")
    for name, ctx in (("spawn", mp.get_context("spawn")), ("preloaded forkserver", worker_context())):
        for r in range(1, a.rounds + 1):
            t0 = time.time()
            with cf.ProcessPoolExecutor(2, mp_context=ctx) as pool:
                cpu = list(pool.map(build_env, range(2)))
            print(f"| {name} | {r} | {time.time() - t0:.1f} | {', '.join(f'{c:.2f}' for c in cpu)} |", flush=True)


if __name__ == "__main__":
    main()
