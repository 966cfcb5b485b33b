"""A PPO-only rerun of a finished run: copy its imitation stage (config, demos reference,
bc checkpoints, the imitation evaluation, metrics up to PPO) into a new run directory, apply
``a.b=value`` overrides, and let ``s2r train --resume DEST`` run PPO and its evaluation from the
same imitation checkpoint. PPO ablations then differ in PPO only.

    python bench/ppo_rerun.py runs/RUN runs/RUN-replay ppo.replay_probe=400 'eval.levels=[L2]' eval.episodes=400
    s2r train --resume runs/RUN-replay

The imitation results are not copied with ``--no-bc-eval`` (when the evaluation set changes).
"""
from __future__ import annotations

import argparse
import csv
import io
import json
import shutil
import sys
from pathlib import Path


def main(argv: list[str] | None = None) -> int:
    from s2r.config import apply_overrides, save
    from s2r.errors import S2RError
    from s2r.io import write_json_atomic, write_text_atomic
    from s2r.trainers.config import validate
    from s2r.trainers.run import load_run_config

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("src", type=Path, help="a run directory whose imitation stage finished")
    ap.add_argument("dest", type=Path, help="new run directory (must not exist)")
    ap.add_argument("overrides", nargs="*", help="config overrides, e.g. ppo.total_frames=192000")
    ap.add_argument("--no-bc-eval", action="store_true", help="do not copy eval/bc")
    a = ap.parse_args(argv)
    try:
        cfg = apply_overrides(load_run_config(a.src), a.overrides)
        cfg.eval.stages = ["ppo"]
        validate(cfg)
        prog = json.loads((a.src / "progress.json").read_text())
        if not {"demos", "bc"} <= set(prog["done"]) or not (a.src / "checkpoints" / "bc.pt").is_file():
            raise S2RError(f"{a.src}: its imitation stage has not finished (progress.json, checkpoints/bc.pt).")
        if a.dest.exists():
            raise S2RError(f"{a.dest} exists; pass a new directory.")
    except S2RError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    tmp = a.dest.with_name(a.dest.name + ".partial")
    shutil.rmtree(tmp, ignore_errors=True)
    (tmp / "checkpoints").mkdir(parents=True)
    shutil.copy(a.src / "demos.json", tmp / "demos.json")
    for name in ("bc.pt", "bc_last.pt"):
        if (a.src / "checkpoints" / name).is_file():
            shutil.copy(a.src / "checkpoints" / name, tmp / "checkpoints" / name)
    done = ["demos", "bc"]
    if not a.no_bc_eval and (a.src / "eval" / "bc").is_dir():
        shutil.copytree(a.src / "eval" / "bc", tmp / "eval" / "bc")
        done.append("eval_bc")
    rows = list(csv.reader(io.StringIO((a.src / "metrics.csv").read_text())))
    out = io.StringIO()
    csv.writer(out).writerows(r for r in rows if r and r[0] not in ("ppo", "eval_ppo"))
    write_text_atomic(tmp / "metrics.csv", out.getvalue())
    kept = {k: v for k, v in prog.items() if not k.startswith("peak_")}  # measured again by the rerun
    write_json_atomic(tmp / "progress.json", {**kept, "done": done,
                                              "times": {k: v for k, v in prog["times"].items() if k in done}})
    save(cfg, tmp / "config.yaml")
    tmp.rename(a.dest)
    print(f"made {a.dest}: `s2r train --resume {a.dest}` runs PPO from {a.src}'s imitation checkpoint")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
