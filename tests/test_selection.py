"""Choosing the shipped policy (stage "best") on validation seeds."""
from __future__ import annotations

import json

import pytest

from s2r.errors import S2RError
from s2r.trainers.config import make_config
from s2r.trainers.run import finished_stage
from s2r.trainers.evaluate import pooled
from s2r.trainers.selection import choose, pick_snapshot, selection_markdown


def _eps(successes: list[bool], at_end: list[bool] | None = None) -> list[dict]:
    at_end = successes if at_end is None else at_end
    return [{"success_once": a, "success_at_end": b, "return": 1.0} for a, b in zip(successes, at_end)]


def test_choose_the_higher_validation_success_and_keep_ppo_on_a_tie():
    bc = pooled(_eps([True] * 97 + [False] * 3))
    assert bc["episodes"] == 100 and bc["success_at_end"] == pytest.approx(0.97)
    worse = pooled(_eps([True] * 95 + [False] * 5))
    better = pooled(_eps([True] * 99 + [False]))
    assert choose({"bc": bc, "ppo": worse}) == "bc"
    assert choose({"bc": bc, "ppo": better}) == "ppo"
    assert choose({"bc": bc, "ppo": dict(bc)}) == "ppo"
    # success_at_end decides before success_once
    held = pooled(_eps([True] * 97 + [False] * 3, [True] * 97 + [False] * 3))
    reached_dropped = pooled(_eps([True] * 100, [True] * 96 + [False] * 4))
    assert choose({"bc": held, "ppo": reached_dropped}) == "bc"


def test_pick_the_best_validation_snapshot_and_the_later_one_on_a_tie():
    a, b = pooled(_eps([True] * 9 + [False])), pooled(_eps([True] * 8 + [False] * 2))
    assert pick_snapshot({"b0008": a, "b0016": b, "b0024": dict(b)}) == "b0008"
    assert pick_snapshot({"b0008": a, "b0016": b, "b0024": dict(a)}) == "b0024"   # tie: trained longer
    # success_at_end decides before success_once
    held, dropped = pooled(_eps([True] * 9 + [False])), pooled(_eps([True] * 10, [True] * 8 + [False] * 2))
    assert pick_snapshot({"b0008": held, "b0016": dropped}) == "b0008"
    assert pick_snapshot({"ppo": b}) == "ppo"
    with pytest.raises(ValueError):
        pick_snapshot({})


def test_best_stage_follows_the_selection(tmp_path):
    (tmp_path / "checkpoints").mkdir()
    (tmp_path / "checkpoints" / "bc.pt").write_bytes(b"x")
    assert finished_stage(tmp_path) == "bc"
    (tmp_path / "checkpoints" / "ppo.pt").write_bytes(b"x")
    assert finished_stage(tmp_path) == "ppo"                    # no selection: PPO if it ran
    sel = {"chosen": "bc", "level": "L2", "episodes": 3, "seed_offset": 3_000_000,
           "stages": {"bc": pooled(_eps([True] * 3)), "ppo": pooled(_eps([False] * 3))}}
    (tmp_path / "selection.json").write_text(json.dumps(sel))
    assert finished_stage(tmp_path) == "bc" and finished_stage(tmp_path, "ppo") == "ppo"
    assert "**bc**" in selection_markdown(sel) and "| ppo | 0.0% | 0.0% | 1.00 |" in selection_markdown(sel)
    sel.update(ppo_snapshot="b0002", snapshots={"b0001": pooled(_eps([False] * 3)), "b0002": sel["stages"]["ppo"]})
    md = selection_markdown(sel)
    assert "| ppo (snapshot b0002) | 0.0% |" in md and "| ppo snapshot b0001 | 0.0% |" in md


def test_validation_seeds_must_not_overlap_held_out_or_probe_seeds():
    with pytest.raises(S2RError, match=r"eval.seed_offset \(1000000, 100 seeds\) overlaps eval.select_seed_offset"):
        make_config("default", ["eval.select_seed_offset=1000099"])
    with pytest.raises(S2RError, match="ppo.replay_seed_offset .* overlaps eval.select_seed_offset"):
        make_config("default", ["ppo.replay_probe=400", "eval.select_seed_offset=2000399"])
    assert make_config("default", ["eval.select_seed_offset=1000100"]).eval.select_seed_offset == 1000100
    assert make_config("default", ["eval.select_episodes=0", "eval.select_seed_offset=1000000"])
