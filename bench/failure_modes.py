"""Where a trained PickCube policy fails: each held-out episode is sorted into the first stage it
never reached (grasp, bring to goal, hold still), with the cube-goal offset at its closest approach.

    python bench/failure_modes.py runs/<run> [-n 100] [--rand L2] [--stage best] [--execute N]

Episodes use the evaluation seeds (1,000,000..), so the outcome of seed s matches the run's
``eval/<stage>/PickCube-<level>.json``. Runs in this one process (one torch thread).
"""
from __future__ import annotations

import argparse
from collections import Counter

import numpy as np
import torch


def classify(trace: list[dict]) -> str:
    """The first stage the episode never reached, or how it ended after success."""
    if any(t["success"] for t in trace):
        return "success, held to the end" if trace[-1]["success"] else "success, then lost"
    if not any(t["is_grasped"] for t in trace):
        return "never grasped"
    if not any(t["is_obj_placed"] for t in trace):
        return "grasped, never at the goal"
    return "at the goal, never static"


def _cm(v: np.ndarray) -> str:
    return "(" + ", ".join(f"{x:+.1f}" for x in v) + ")"


def main() -> int:
    from s2r.envs import make_env
    from s2r.trainers.evaluate import eval_seeds, run_episode
    from s2r.trainers.run import finished_stage, load_policy

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run")
    ap.add_argument("-n", type=int, default=100)
    ap.add_argument("--rand", default="L2")
    ap.add_argument("--stage", default="best", choices=["best", "bc", "ppo"])
    ap.add_argument("--execute", type=int, default=None, help="actions per chunk (default: the run's for the stage)")
    a = ap.parse_args()
    torch.set_num_threads(1)
    policy, cfg = load_policy(a.run, a.stage)
    execute = a.execute or cfg.eval.execute_for(finished_stage(a.run, a.stage))
    env = make_env(cfg.env.tasks[0], cfg.env.robot, cfg.env.cameras, a.rand,
                   image_size=tuple(cfg.env.image_size), control_mode=cfg.env.control_mode)
    u = env.unwrapped
    kinds: Counter[str] = Counter()
    gaps: dict[str, list[float]] = {}
    vecs: dict[str, list[np.ndarray]] = {}  # goal - cube at the closest approach (world frame)
    for seed in eval_seeds(a.n, cfg.eval.seed_offset):
        trace: list[dict] = []

        def on_step(info: dict) -> None:
            v = (u.goal_site.p - u.pose_of(u.cube).p)[0]
            trace.append({**{k: bool(info[k]) for k in ("success", "is_grasped", "is_obj_placed")},
                          "cube_to_goal": float(torch.linalg.norm(v)), "vec": v.numpy().copy()})

        run_episode(env, policy, seed, execute, on_step=on_step)
        kind = classify(trace)
        kinds[kind] += 1
        closest = min(trace, key=lambda t: t["cube_to_goal"])
        gaps.setdefault(kind, []).append(closest["cube_to_goal"])
        vecs.setdefault(kind, []).append(closest["vec"])
    env.close()
    print(f"{a.run} stage {a.stage} (execute {execute}), PickCube {a.rand}, {a.n} seeds:")
    for kind, n in kinds.most_common():
        v = 100 * np.asarray(vecs[kind])
        print(f"  {kind:28s} {n:4d}   closest cube-goal distance median {100 * np.median(gaps[kind]):.1f} cm; "
              f"goal - cube there, mean (x, y, z) {_cm(v.mean(0))} cm, mean |.| {_cm(np.abs(v).mean(0))} cm")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
