"""Run a finished run's select stage again with today's code and ``a.b=value`` overrides (e.g.
``eval.select_levels=[L2+actuation,L2]``), and print its table. It rewrites the run's
``selection.json`` and ``checkpoints/ppo.pt``, so run it on a copy:

    cp -r runs/RUN runs/RUN-sel && python bench/reselect.py runs/RUN-sel eval.workers=1

Validation episodes already in ``selection/`` (same seeds, same execution mode) are reused.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path


def main(argv: list[str] | None = None) -> int:
    from s2r.config import apply_overrides
    from s2r.errors import S2RError
    from s2r.trainers.config import validate
    from s2r.trainers.run import load_run_config, ppo_snapshots, stage_select
    from s2r.trainers.selection import selection_markdown

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run", type=Path, help="a copy of a run directory whose PPO stage finished")
    ap.add_argument("overrides", nargs="*", help="config overrides, e.g. eval.workers=1")
    ap.add_argument("--no-progress", action="store_true")
    a = ap.parse_args(argv)
    try:
        cfg = apply_overrides(load_run_config(a.run), a.overrides)
        validate(cfg)
        if not (a.run / "checkpoints" / "bc.pt").is_file() or not all(
                p.is_file() for p in ppo_snapshots(a.run).values()):
            raise S2RError(f"{a.run}: no finished imitation and PPO policies (checkpoints/bc.pt, "
                           "checkpoints/ppo_snapshots/ or ppo.pt); finish the run with s2r train --resume first.")
    except S2RError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(selection_markdown(stage_select(cfg, a.run, not a.no_progress)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
