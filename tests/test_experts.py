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


# PIPER cannot bring its pointing-down fingertips below ~2 cm near its base, so its push contact
# sits above the cube's centre and ~30 % of pushes tip the cube away (docs/demos.md).
KNOWN_WEAK = {("PushCube", "piper"): "PIPER pushes above the cube centre; ~70% expert success"}


def cells():
    return [pytest.param(t, r, marks=pytest.mark.xfail(reason=KNOWN_WEAK[(t, r)], strict=False))
            if (t, r) in KNOWN_WEAK else (t, r)
            for t in TASKS.names() for r in ROBOTS.names()]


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
