"""A/B of the overlapped render: s2r's step submits the rig's pictures right after the physics and
collects them after success and reward (``S2RTabletopEnv.begin_render``); the serial side gets
ManiSkill's own ``_step_action`` back, so it renders inside ``get_obs`` and waits at once.
Both envs live in one process and run interleaved rounds of random actions (resets included).

    python bench/render_overlap.py --rig front --steps 200 --rounds 4
"""
from __future__ import annotations

import argparse
import os
import statistics
import time
import types

os.environ.setdefault("OMP_NUM_THREADS", "1")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rig", default="front")
    ap.add_argument("--rand", default="L2")
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--rounds", type=int, default=4)
    args = ap.parse_args()

    import numpy as np
    import torch
    from mani_skill.envs.sapien_env import BaseEnv

    from s2r.envs import make_env

    torch.set_num_threads(1)
    envs = {}
    for mode in ("overlapped", "serial"):
        env = make_env("PickCube", "panda", args.rig, args.rand, image_size=(128, 128),
                       control_mode="pd_ee_delta_pos")
        if mode == "serial":
            env.unwrapped._step_action = types.MethodType(BaseEnv._step_action, env.unwrapped)
        env.reset(seed=0)
        envs[mode] = env
    rates: dict[str, list[float]] = {m: [] for m in envs}
    for r in range(args.rounds):
        for mode, env in envs.items():
            rng = np.random.default_rng(r)
            env.reset(seed=r)
            t = time.perf_counter()
            for _ in range(args.steps):
                _, _, term, trunc, _ = env.step(rng.uniform(-1, 1, env.action_space.shape).astype(np.float32))
                if term or trunc:
                    env.reset()
            rates[mode].append(args.steps / (time.perf_counter() - t))
    for mode, v in rates.items():
        print(f"{args.rig} {mode:10s}: median {statistics.median(v):6.1f} steps/s  rounds "
              + " ".join(f"{x:.1f}" for x in v))
    print(f"{args.rig} overlapped / serial: {statistics.median(rates['overlapped']) / statistics.median(rates['serial']):.3f}")
    for env in envs.values():
        env.close()


if __name__ == "__main__":
    main()
