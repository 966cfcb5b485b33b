"""Evaluation tables, metrics rewind and held-out seeds."""
from __future__ import annotations

from s2r.trainers.evaluate import eval_seeds, summarize, table_csv, table_markdown
from s2r.trainers.metrics import MetricsLogger, read_metrics


def test_summary_table_per_stage_task_level():
    res = [dict(stage="bc", task="PickCube", level="L2", success_once=s1, success_at_end=s2, **{"return": 1.0})
           for s1, s2 in [(True, True), (True, False), (False, False), (True, True)]]
    res += [dict(stage="ppo", task="PickCube", level="L2", success_once=True, success_at_end=True, **{"return": 3.0})]
    rows = summarize(res)
    assert [(r["stage"], r["episodes"], r["success_once"], r["success_at_end"]) for r in rows] == [
        ("bc", 4, 0.75, 0.5), ("ppo", 1, 1.0, 1.0)]
    md = table_markdown(rows)
    assert "| bc | PickCube | L2 | 4 | 75.0% | 50.0% |" in md
    assert table_csv(rows).splitlines()[1].startswith("bc,PickCube,L2,4,0.75,0.5")


def test_eval_seeds_are_disjoint_from_demo_seeds():
    seeds = eval_seeds(100, 1_000_000)
    assert len(set(seeds)) == 100 and min(seeds) >= 1_000_000


def test_metrics_rewind_drops_rows_after_checkpoint(tmp_path):
    log = MetricsLogger(tmp_path, tensorboard=False)
    for step in (10, 20, 30):
        log.log("bc", step, {"loss": step / 10})
    log.log("ppo", 5, {"reward_mean": 0.1})
    log.rewind("bc", 20)
    rows = read_metrics(tmp_path / "metrics.csv")
    assert [(r["stage"], int(r["step"])) for r in rows] == [("bc", 10), ("bc", 20), ("ppo", 5)]
