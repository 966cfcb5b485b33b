"""Which finished policy a run ships: imitation or PPO, chosen on validation seeds.

After PPO, both policies run on ``eval.select_episodes`` validation seeds per task at the training
level (from ``eval.select_seed_offset``, disjoint from the demo, held-out evaluation and replay-probe
seeds). ``selection.json`` records both results and the choice; ``stage="best"`` (``s2r export``,
``s2r eval``) then loads the chosen one. Why: PPO fine-tuning of a 97 % imitation policy has moved
held-out success by -5 to +2 points (docs/training.md), so "PPO if it ran" could ship the worse
policy, and choosing on the held-out seeds would leak them into the reported figures."""
from __future__ import annotations

import json
from pathlib import Path
from typing import Any

SELECTION_FILE = "selection.json"


def choose(summaries: dict[str, dict[str, float]]) -> str:
    """"bc" or "ppo": the higher validation success_at_end (the metric a held goal needs), then
    success_once; a tie keeps PPO, which the run trained last to improve on imitation."""
    def key(stage: str) -> tuple[float, float]:
        return summaries[stage]["success_at_end"], summaries[stage]["success_once"]

    return "bc" if key("bc") > key("ppo") else "ppo"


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
    for stage in ("bc", "ppo"):
        if stage in sel["stages"]:
            s = sel["stages"][stage]
            lines.append(f"| {stage} | {s['success_once']:.1%} | {s['success_at_end']:.1%} | {s['return']:.2f} |")
    return "\n".join(lines) + "\n"
