"""Which finished policy a run ships: imitation or PPO, chosen on validation seeds.

With ``ppo.snapshot_every`` > 0 PPO keeps a snapshot of the policy every that many batches and
after its last one (``checkpoints/ppo_snapshots/bNNNN.pt``; otherwise its last batch's ``ppo.pt`` is
the only one). After PPO, imitation and every snapshot run on
``eval.select_episodes`` validation seeds per task in PPO's condition (from
``eval.select_seed_offset``, disjoint from the demo, held-out evaluation and replay-probe seeds).
The best snapshot becomes PPO's result (``checkpoints/ppo.pt``: what ``stage="ppo"`` and the
held-out evaluation use); then imitation or that snapshot ships. ``selection.json`` records every
result and both choices; ``stage="best"`` (``s2r export``, ``s2r eval``) loads the shipped one.
Why: PPO fine-tuning of a 97 % imitation policy has moved held-out success by -5 to +2 points and
two runs of one setting ended 6.8 points apart (docs/training.md), so the last batch's policy is
one draw, "PPO if it ran" could ship the worse policy, and choosing on the held-out seeds would
leak them into the reported figures. (Picking among six snapshots on 300 seeds tied imitation on
held-out seeds in two runs, so snapshots are off by default.)"""
from __future__ import annotations

import json
from pathlib import Path
from typing import Any

SELECTION_FILE = "selection.json"
SNAPSHOT_DIR = "ppo_snapshots"


def _rank(summary: dict[str, float]) -> tuple[float, float]:
    return summary["success_at_end"], summary["success_once"]


def pick_snapshot(summaries: dict[str, dict[str, float]]) -> str:
    """The PPO snapshot (names ``bNNNN``, in batch order) with the highest validation success_at_end,
    then success_once; a tie goes to the later one, which trained longer. Why choose at all: two
    PPO runs of one configuration from one checkpoint ended 6.8 points apart (docs/training.md), and
    the last batch's policy is one draw of that spread."""
    if not summaries:
        raise ValueError("pick_snapshot needs at least one snapshot")
    names = sorted(summaries)
    return max(reversed(names), key=lambda n: _rank(summaries[n]))


def choose(summaries: dict[str, dict[str, float]]) -> str:
    """"bc" or "ppo": the higher validation success_at_end (the metric a held goal needs), then
    success_once; a tie keeps PPO, which the run trained last to improve on imitation."""
    return "bc" if _rank(summaries["bc"]) > _rank(summaries["ppo"]) else "ppo"


def chosen_stage(run_dir: str | Path) -> str | None:
    """The stage ``selection.json`` chose, or None when the run has no selection (PPO off, or a run
    made before selection existed)."""
    path = Path(run_dir) / SELECTION_FILE
    if not path.is_file():
        return None
    return str(json.loads(path.read_text())["chosen"])


def selection_markdown(sel: dict[str, Any]) -> str:
    lines = [f"Shipped policy (`stage=best`): **{sel['chosen']}**, chosen on {sel['episodes']} validation "
             f"seeds per task at {sel['level']} (seeds {sel['seed_offset']}+)", "",
             "| stage | success_once | success_at_end | mean return |", "|---|---|---|---|"]

    def row(name: str, s: dict[str, float]) -> str:
        return f"| {name} | {s['success_once']:.1%} | {s['success_at_end']:.1%} | {s['return']:.2f} |"

    for stage in ("bc", "ppo"):
        if stage in sel["stages"]:
            pick = sel.get("ppo_snapshot")
            lines.append(row(f"ppo (snapshot {pick})" if stage == "ppo" and pick else stage, sel["stages"][stage]))
    for name, s in sorted(sel.get("snapshots", {}).items()):
        lines.append(row(f"ppo snapshot {name}", s))
    return "\n".join(lines) + "\n"
