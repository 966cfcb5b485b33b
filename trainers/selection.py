"""Which finished policy a run ships: imitation or PPO, chosen on validation seeds.

With ``ppo.snapshots`` > 0 PPO keeps that many snapshots of the policy, evenly spaced, the last
batch's among them (``checkpoints/ppo_snapshots/bNNNN.pt``; otherwise its last batch's ``ppo.pt`` is
the only one). After PPO, imitation and every snapshot run on ``eval.select_episodes`` validation
seeds per task at each validation level (``eval.select_levels``; by default PPO's condition and
the training level, e.g. L2+actuation and L2), from ``eval.select_seed_offset``, disjoint from the
demo, held-out evaluation and replay-probe seeds. A policy's score is the mean over those levels.
The best snapshot becomes PPO's result (``checkpoints/ppo.pt``: what ``stage="ppo"`` and the
held-out evaluation use); then imitation or that snapshot ships. ``selection.json`` records every
result and both choices; ``stage="best"`` (``s2r export``, ``s2r eval``) loads the shipped one.
Why: PPO fine-tuning of an imitation policy has moved held-out success by -5 to +5 points and two
runs of one setting ended 6.8 points apart (docs/training.md), so the last batch's policy is one
draw, "PPO if it ran" could ship the worse policy, and choosing on the held-out seeds would leak
them into the reported figures. Why both levels: a snapshot picked in PPO's condition alone
raised it by 5.4 points and lowered plain L2 by 3.0 on held-out seeds."""
from __future__ import annotations

import json
from pathlib import Path
from typing import Any

SELECTION_FILE = "selection.json"
SNAPSHOT_DIR = "ppo_snapshots"


def _rank(summary: dict[str, float]) -> tuple[float, float]:
    return summary["success_at_end"], summary["success_once"]


def over_levels(per_level: dict[str, dict[str, float]]) -> dict[str, Any]:
    """One validation score from each level's summary (``pooled``): the mean of each rate and of
    the return over the levels, weighed alike, the episodes summed, and the levels kept under
    ``levels``."""
    if not per_level:
        raise ValueError("over_levels needs at least one level")
    rates = {k: sum(s[k] for s in per_level.values()) / len(per_level)
             for k in ("success_once", "success_at_end", "return")}
    return {"episodes": sum(int(s["episodes"]) for s in per_level.values()), **rates, "levels": dict(per_level)}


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
    """The select stage's table: each policy's validation success per level and their mean (a
    selection.json from before ``levels`` has its one ``level``)."""
    levels = sel.get("levels") or [sel["level"]]
    lines = [f"Shipped policy (`stage=best`): **{sel['chosen']}**, chosen on {sel['episodes']} validation "
             f"seeds per task at {', '.join(levels)} (seeds {sel['seed_offset']}+)", "",
             "| stage | " + " | ".join(f"{lv} once / at_end" for lv in levels) + " | mean at_end | mean return |",
             "|---|" + "---|" * (len(levels) + 2)]

    def row(name: str, s: dict[str, Any]) -> str:
        per = s.get("levels") or {levels[0]: s}
        cells = " | ".join(f"{per[lv]['success_once']:.1%} / {per[lv]['success_at_end']:.1%}" for lv in levels)
        return f"| {name} | {cells} | {s['success_at_end']:.1%} | {s['return']:.2f} |"

    for stage in ("bc", "ppo"):
        if stage in sel["stages"]:
            pick = sel.get("ppo_snapshot")
            lines.append(row(f"ppo (snapshot {pick})" if stage == "ppo" and pick else stage, sel["stages"][stage]))
    for name, s in sorted(sel.get("snapshots", {}).items()):
        lines.append(row(f"ppo snapshot {name}", s))
    return "\n".join(lines) + "\n"
