"""Where the trainers' local worker processes come from: a forkserver that has imported torch,
ManiSkill, TorchRL and s2r's env and trainer modules once, so each worker (a demo recorder, an
evaluation pool worker, a PPO collector) is forked ready to build its env.

Why: a freshly spawned worker imports all of that itself, about 4.5 CPU-s before its first step
(docs/experiments/training-cost.md), and a run starts a dozen workers. Forked from the preloaded
server, a worker starts in well under a second. Forking the driver itself is not safe (it runs
SAPIEN, OpenMP and TorchRL threads; a child forked from a threaded process can deadlock); the
forkserver is a fresh single-threaded process that has only imported modules and never made an env.
"""
from __future__ import annotations

import multiprocessing as mp
from multiprocessing.context import BaseContext

# imported by the forkserver before it forks any worker; "__main__" first, as multiprocessing's
# default, so functions defined in a script's __main__ still reach its workers
PRELOAD = ["__main__", "torch", "mani_skill.envs", "torchrl.collectors", "s2r.envs", "s2r.envs.torchrl_env",
           "s2r.trainers.policies", "s2r.trainers.evaluate", "s2r.trainers.demos"]


def worker_context() -> BaseContext:
    """The multiprocessing context for local workers: the preloaded forkserver."""
    ctx = mp.get_context("forkserver")
    ctx.set_forkserver_preload(PRELOAD)  # takes effect when the server starts, on first use
    return ctx


def use_worker_context_globally() -> None:
    """Make the preloaded forkserver the process's default start method, for libraries that
    start their processes from the global setting (TorchRL's collectors)."""
    worker_context()
    if mp.get_start_method(allow_none=True) != "forkserver":
        mp.set_start_method("forkserver", force=True)
