"""Where one s2r step's time goes: cProfile over N random-action steps (resets included), cumulative
time of each component's entry point, in ms per step.

    python bench/step_profile.py --obs state --steps 200      # no rendering
    python bench/step_profile.py --obs front --steps 200      # front RGB-D + depth noise
    python bench/step_profile.py --obs front --top 25         # also the raw cProfile table
    python bench/step_profile.py --obs state --idle-ms 1.3    # the thread sleeps after each step

``--idle-ms`` sleeps after every step, outside the timing, as the ``front`` step's thread blocks
while lavapipe draws: on this VM a thread that blocked comes back slower (colder caches, a vCPU
that halted), which the main-thread CPU per step shows.

Components overlap only where noted (``controller`` includes ``ik``; ``render`` includes ``depth
noise``). cProfile adds per-call overhead, so pure-Python parts read larger than they run; the
first line is the unprofiled rate of the same env on the same machine for reference.
"""
from __future__ import annotations

import argparse
import cProfile
import os
import pstats
import sys
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")

# (label, file suffix, function name(s) separated by |); cumulative time of those functions
COMPONENTS = [
    ("env.step total", "mani_skill/envs/sapien_env.py", "step"),
    ("controller set_action (incl. IK)", "mani_skill/agents/base_agent.py", "set_action"),
    ("  IK (clamped_ik)", "robots/common.py", "clamped_ik"),
    ("physx scene.step", "mani_skill/envs/scene.py", "step"),
    ("controller per-substep", "mani_skill/agents/base_agent.py", "before_simulation_step"),
    ("evaluate (success, is_grasping)", "mani_skill/envs/sapien_env.py", "get_info"),
    ("reward", "mani_skill/envs/sapien_env.py", "get_reward"),
    ("obs: proprio + privileged", "envs/base.py", "_common_obs"),
    ("render_rig (render + readback + depth)", "envs/base.py", "render_rig"),
    ("  update_render", "mani_skill/envs/scene.py", "update_render"),
    ("  take_picture", "mani_skill/sensors/camera.py", "capture"),
    ("  depth noise model", "envs/cameras.py", "apply"),
    ("transfer rand (action/proprio/image)", "domain_rand/transfer.py", "action|proprio|image"),
    ("reset (episode randomization)", "mani_skill/envs/sapien_env.py", "reset"),
    ("gym wrapper unbatch", "envs/wrappers.py", "unbatch"),
]


def _cumulative(stats: pstats.Stats, suffix: str, name: str) -> float:
    """Cumulative seconds of the functions matching (file suffix, one of the |-separated names),
    outermost calls only."""
    names = set(name.split("|"))
    total = 0.0
    for (file, _line, func), (_cc, _nc, _tt, _ct, callers) in stats.stats.items():
        if func in names and file.replace(os.sep, "/").endswith(suffix):
            # skip recursive/self calls: count only time entered from a different function
            total += sum(v[3] for k, v in callers.items() if not (k[0] == file and k[2] == func))
    return total


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--obs", choices=["state", "front", "stereo", "multiview"], default="front")
    ap.add_argument("--task", default="PickCube")
    ap.add_argument("--robot", default="panda")
    ap.add_argument("--rand", default="L2")
    ap.add_argument("--control", default="pd_ee_delta_pos")
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--size", type=int, default=128)
    ap.add_argument("--top", type=int, default=0, help="also print the N most expensive functions (tottime)")
    ap.add_argument("--idle-ms", type=float, default=0.0, help="sleep this long after every step (not timed)")
    args = ap.parse_args(argv)

    import numpy as np
    import torch

    from s2r.envs import make_env

    torch.set_num_threads(1)
    kw = dict(obs_mode="state_dict") if args.obs == "state" else {}
    rig = "front" if args.obs == "state" else args.obs
    env = make_env(args.task, args.robot, rig, args.rand, image_size=(args.size, args.size),
                   control_mode=args.control, **kw)
    env.reset(seed=0)
    space = env.unwrapped.single_action_space
    rng = np.random.default_rng(0)

    def run(n: int) -> tuple[float, float]:
        """(wall, main-thread CPU) seconds of n steps, the idle sleeps excluded."""
        wall = cpu = 0.0
        for _ in range(n):
            t, c = time.perf_counter(), time.thread_time()
            _, _, term, trunc, _ = env.step(rng.uniform(space.low, space.high).astype(np.float32))
            if term or trunc:
                env.reset()
            wall, cpu = wall + time.perf_counter() - t, cpu + time.thread_time() - c
            if args.idle_ms > 0:
                time.sleep(args.idle_ms / 1000)
        return wall, cpu

    run(10)
    wall, cpu = run(args.steps)
    rate = args.steps / wall
    prof = cProfile.Profile()
    prof.enable()
    run(args.steps)
    prof.disable()
    env.close()
    stats = pstats.Stats(prof)
    slept = sum(v[2] for k, v in stats.stats.items() if k[2] == "<built-in method time.sleep>")
    total = stats.total_tt - slept
    print(f"{args.task} {args.robot} {args.obs} {args.rand} {args.control}: unprofiled {rate:.1f} steps/s "
          f"({1000 / rate:.2f} ms/step, main thread CPU {1000 * cpu / args.steps:.2f} ms/step"
          f"{f', {args.idle_ms:g} ms idle after each' if args.idle_ms else ''}); "
          f"profiled {1000 * total / args.steps:.2f} ms/step")
    for label, suffix, name in COMPONENTS:
        s = _cumulative(stats, suffix, name)
        print(f"  {label:40} {1000 * s / args.steps:7.3f} ms/step  {100 * s / total:5.1f} %")
    if args.top:
        stats.sort_stats("tottime").print_stats(args.top)
    return 0


if __name__ == "__main__":
    sys.exit(main())
