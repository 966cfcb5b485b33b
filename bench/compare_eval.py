"""Seed-by-seed comparison of two evaluations of the same (task, level) on the same seeds, e.g.
two PPO reruns from one imitation checkpoint: seeds the second fixed and broke, exact McNemar p.

    python bench/compare_eval.py runs/A/eval/ppo/PickCube-L2.json runs/B/eval/ppo/PickCube-L2.json
    python bench/compare_eval.py A/eval/bc/PickCube-L2+actuation.json A/eval/ppo/PickCube-L2+actuation.json \
        --by transfer.action_latency        # one row per latency drawn (redrawn from each seed)
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


def main(argv: list[str] | None = None) -> int:
    from s2r.errors import S2RError
    from s2r.trainers.evaluate import paired_markdown, paired_rows

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("base", type=Path, help="eval/<stage>/<task>-<level>.json of the first policy")
    ap.add_argument("new", type=Path, help="the same file of the second policy")
    ap.add_argument("--by", default=None, help="split the seeds by a transfer value each one drew, e.g. "
                    "transfer.action_latency (s2r rand show L2 --transfer lists them)")
    a = ap.parse_args(argv)
    try:
        split = _splitter(a.by) if a.by else (lambda seed: "-")
        res = []
        for tag, path in (("base", a.base), ("new", a.new)):
            res += [dict(r, stage=tag, task="-", level=split(r["seed"])) for r in json.loads(path.read_text())["results"]]
    except S2RError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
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


def _splitter(key: str):
    """seed -> "key=value": the value of transfer ``key`` that the episode of that seed drew (the
    draw depends on the seed alone, domain_rand.transfer.TransferState)."""
    from s2r.domain_rand.transfer import TRANSFER, TRANSFER_KEYS, TransferState, parse_transfer
    from s2r.errors import S2RError

    group = next((g for g, keys in TRANSFER.items() if key in keys), None)
    if group is None:
        raise S2RError(f"--by {key!r} is not a transfer value; accepted: "
                       f"{', '.join(TRANSFER_KEYS)}.")
    state = TransferState(parse_transfer(group))
    rng, name = TRANSFER[group][key], key.removeprefix("transfer.")

    def value(seed: int) -> str:
        draw: dict = {}
        state.begin_episode(draw, int(seed))
        v = draw[key]
        if rng.kind == "randint":
            return f"{name}={v}"
        lo, hi = float(rng.low), float(rng.high)  # a continuous value: its third of the range
        third = min(2, int(3 * (float(v) - lo) / (hi - lo)))
        return f"{name} in [{lo + third * (hi - lo) / 3:.3g}, {lo + (third + 1) * (hi - lo) / 3:.3g}]"

    return value


if __name__ == "__main__":
    sys.exit(main())
