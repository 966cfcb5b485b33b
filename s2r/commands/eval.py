from __future__ import annotations

ORDER = 31

import argparse


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("eval", help="evaluate a trained run on held-out seeds",
                       description="Closed-loop evaluation of a run's policy (--stage best: the one the run "
                       "chose on validation seeds; without a choice, after PPO if it ran, else after imitation) on held-out seeds; prints and saves the success table "
                       "(eval.md / eval.csv in the run directory).")
    p.add_argument("run", help="run directory made by `s2r train`")
    p.add_argument("--rand", action="append", metavar="LEVEL",
                   help="level(s) to evaluate (repeatable; default: the run's eval.levels); a level may add "
                   "transfer randomization after a '+', e.g. L2+actuation or L3+actuation,physics")
    p.add_argument("-n", "--episodes", type=int, default=None, help="episodes per level (default 100)")
    p.add_argument("--stage", default="best", choices=["best", "bc", "ppo"], help="which policy")
    p.add_argument("--execute", type=int, default=None, help="actions executed per predicted chunk (default: the run's eval.bc_execute_steps "
                   "for the imitation policy, eval.execute_steps for the PPO one)")
    p.add_argument("--latency-compensation", choices=["on", "off"], default=None,
                   help="execute each chunk from the episode's action latency on (on) or from its first action "
                   "(off); default: the run's eval.bc_compensate_latency for the imitation policy, "
                   "eval.compensate_latency for the PPO one. Results of a setting other than the "
                   "run's go under eval/<stage>-comp/ or eval/<stage>-nocomp/")
    p.add_argument("--no-progress", action="store_true")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from s2r.errors import S2RError
    from s2r.trainers.metrics import MetricsLogger
    from s2r.trainers.run import finished_stage, load_run_config, stage_eval

    run_dir = Path(args.run)
    cfg = load_run_config(run_dir)
    if args.rand:
        from s2r.domain_rand.transfer import split_condition

        for lv in args.rand:
            split_condition(lv)
    if args.episodes is not None and args.episodes < 1:
        raise S2RError("-n must be at least 1.")
    stage = finished_stage(run_dir, args.stage)
    if args.execute is not None:
        cfg.eval.execute_steps = cfg.eval.bc_execute_steps = args.execute
    tag = stage if args.execute is None else f"{stage}-exec{args.execute}"
    comp = args.latency_compensation
    if comp is not None and (comp == "on") != cfg.eval.compensate_for(stage):
        cfg.eval.compensate_latency = cfg.eval.bc_compensate_latency = comp == "on"
        tag += "-comp" if comp == "on" else "-nocomp"
    logger = MetricsLogger(run_dir)
    try:
        stage_eval(cfg, run_dir, stage, logger, not args.no_progress, levels=args.rand,
                   episodes=args.episodes or cfg.eval.episodes, tag=tag)
    finally:
        logger.close()
    print((run_dir / "eval.md").read_text())
    return 0
