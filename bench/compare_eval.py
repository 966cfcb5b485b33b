"""Seed-by-seed comparison of two evaluations of the same (task, level) on the same seeds, e.g.
two PPO reruns from one imitation checkpoint: seeds the second fixed and broke, exact McNemar p.

    python bench/compare_eval.py runs/A/eval/ppo/PickCube-L2.json runs/B/eval/ppo/PickCube-L2.json
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


def main(argv: list[str] | None = None) -> int:
    from s2r.trainers.evaluate import paired_markdown, paired_rows

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("base", type=Path, help="eval/<stage>/<task>-<level>.json of the first policy")
    ap.add_argument("new", type=Path, help="the same file of the second policy")
    a = ap.parse_args(argv)
    try:
        res = []
        for tag, path in (("base", a.base), ("new", a.new)):
            res += [dict(r, stage=tag, task="-", level="-") for r in json.loads(path.read_text())["results"]]
    except (OSError, ValueError, KeyError, TypeError) as e:
        print(f"error: cannot read evaluation results ({e}); pass two eval/<stage>/<task>-<level>.json "
              "files written by s2r train or s2r eval.", file=sys.stderr)
        return 2
    rows = [r for m in ("success_once", "success_at_end") for r in paired_rows(res, "base", "new", m)]
    if not rows or rows[0]["seeds"] == 0:
        print("error: the two files share no seed.", file=sys.stderr)
        return 2
    print(f"base: {a.base}\nnew:  {a.new}\n")
    print(paired_markdown(rows, "base", "new"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
