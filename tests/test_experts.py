"""Every task's expert succeeds for every robot at L0 (small sample; bench/expert_success.py
measures the full table)."""
import numpy as np
import pytest

from s2r.envs import TASKS, make_env
from s2r.envs.experts import EXPERTS, make_expert
from s2r.errors import S2RError
from s2r.robots import ROBOTS
from s2r.trainers.demos import play_episode

SEEDS = [101, 102, 103]


def cells():
    return [(t, r) for t in TASKS.names() for r in ROBOTS.names()]


def test_every_task_has_an_expert():
    assert set(TASKS.names()) <= set(EXPERTS.names())


@pytest.mark.parametrize("task, robot", cells())
def test_expert_succeeds_at_L0(task, robot):
    env = make_env(task, robot, "front", "L0", obs_mode="state_dict")
    try:
        expert = make_expert(task, robot)
        results = [play_episode(env, expert, s) for s in SEEDS]
    finally:
        env.close()
    ok = [summary["success"] for _, summary in results]
    assert sum(ok) >= len(SEEDS) - 0, f"{task}/{robot}: {ok}"
    for arrays, summary in results:
        a = arrays["action"]
        assert a.shape[1] == 4 and np.all(np.abs(a[:, :3]) <= 0.05 + 1e-6)
        assert set(np.unique(a[:, 3])) <= {-1.0, 1.0}
        # purposeful: no run of 10+ steps where the arm is commanded to stay put with the gripper unchanged
        still = np.all(np.abs(a[:, :3]) < 1e-4, axis=1)
        runs = max((len(r) for r in "".join("1" if x else "0" for x in still).split("0")), default=0)
        assert runs < 10, f"{task}/{robot} seed {summary['seed']}: {runs} idle steps"


def test_unknown_task_expert_is_clear():
    with pytest.raises(S2RError, match="Accepted values"):
        make_expert("PickCub", "panda")


def test_piper_push_stays_on_the_line_with_fingertips_off_the_table():
    """PIPER's fingertips sit 2 cm below its TCP: the push must keep them off the table and keep
    the TCP on the cube->target line (seeds the per-axis-clipped expert lost)."""
    from s2r.envs.experts.base import fingertip_drop

    env = make_env("PushCube", "piper", "front", "L0", obs_mode="state_dict")
    try:
        drop = fingertip_drop(env)
        assert 0.015 < drop < 0.025  # measured from the finger boxes: ~0.020 m
        expert = make_expert("PushCube", "piper")
        for seed in (10007, 10008):
            arrays, summary = play_episode(env, expert, seed)
            assert summary["success"], f"seed {seed}"
            s = [expert.unpack({"privileged": p}) for p in arrays["obs"]["privileged"]]
            line = (s[0]["goal_pos"] - s[0]["cube_pos"])[:2]
            line /= np.linalg.norm(line)
            start = s[0]["cube_pos"][:2]
            touching = [x for x in s if np.linalg.norm(x["tcp_pos"][:2] - x["cube_pos"][:2]) < 0.035
                        and x["tcp_pos"][2] < 2 * expert.half]  # beside the cube, not above it
            assert touching, "the fingers never reached the cube"
            for x in touching:
                off = x["tcp_pos"][:2] - start
                assert abs(off[0] * line[1] - off[1] * line[0]) < 0.004  # m off the line
                assert x["tcp_pos"][2] - drop > 0.0  # fingertips above the table
    finally:
        env.close()


def test_hold_steps_record_the_goal_state_held():
    """With hold_steps the episode goes on after the expert's first success, and the expert
    holds it: the last recorded steps are successes (what success_at_end needs to imitate)."""
    env = make_env("PickCube", "panda", "front", "L0", obs_mode="state_dict")
    try:
        expert = make_expert("PickCube", "panda")
        short, _ = play_episode(env, expert, 101)
        held, summary = play_episode(env, expert, 101, hold_steps=10)
    finally:
        env.close()
    assert summary["success"]
    assert len(held["action"]) == len(short["action"]) + 10
    assert held["success"][-5:].all()
    np.testing.assert_allclose(held["action"][: len(short["action"])], short["action"])
