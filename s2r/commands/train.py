from __future__ import annotations

ORDER = 30

import argparse


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "train", help="demos -> imitation -> PPO fine-tuning -> evaluation, in one run directory",
        description="Run the whole job: record (or reuse) scripted demonstrations, train the chunk_vla "
        "policy by behaviour cloning, fine-tune it with PPO (TorchRL collectors), and evaluate it on "
        "held-out seeds at every randomisation level. Writes runs/<time>-<task>-<robot>/ with config.yaml, "
        "checkpoints/, metrics.csv, TensorBoard events, curves.png, eval.md/eval.csv and videos/.")
    p.add_argument("--env", action="append", dest="tasks", metavar="TASK",
                   help="task (repeat for several; the policy is conditioned on the instruction)")
    p.add_argument("--rand", help="randomisation level for demos and PPO (default L2)")
    p.add_argument("--robot", help="robot (default panda)")
    p.add_argument("--cameras", help="camera rig (default stereo)")
    p.add_argument("--preset", default=None, choices=["quick", "default"],
                   help="budgets: quick (~5 min smoke run) or default")
    p.add_argument("--out", default="runs", help="folder holding run directories (default runs/)")
    p.add_argument("--resume", metavar="RUN", help="continue an interrupted run directory")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a config field, e.g. --set bc.steps=2000 (repeatable)")
    p.add_argument("--no-progress", action="store_true", help="no progress bars (logs only)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from s2r.errors import S2RError

    if args.resume:
        from s2r.trainers.run import load_run_config, run_pipeline

        if args.tasks or args.set or args.preset:
            raise S2RError("--resume continues a run with its saved config.yaml; drop --env/--set/--preset.")
        run_dir = Path(args.resume)
        load_run_config(run_dir)
        run_pipeline(run_dir, progress=not args.no_progress)
        return 0
    if not args.tasks:
        raise S2RError("Pass --env TASK (e.g. s2r train --env PickCube --rand L2), or --resume RUN.")
    from s2r.trainers.config import make_config
    from s2r.trainers.run import new_run_dir, run_pipeline

    _validate_names(args)
    cfg = make_config(args.preset or "default", args.set, tasks=args.tasks, rand=args.rand,
                      robot=args.robot, cameras=args.cameras)
    run_dir = new_run_dir(cfg, args.out)
    run_pipeline(run_dir, progress=not args.no_progress)
    return 0


def _validate_names(args: argparse.Namespace) -> None:
    """Unknown task/robot/rig/level fail here, before anything heavy starts."""
    from s2r.domain_rand import LEVELS
    from s2r.envs import TASKS
    from s2r.envs.cameras import RIGS
    from s2r.robots import ROBOTS

    for t in args.tasks:
        TASKS.get(t)
    if args.robot:
        ROBOTS.get(args.robot)
    if args.cameras:
        RIGS.get(args.cameras)
    if args.rand:
        LEVELS.get(args.rand)
