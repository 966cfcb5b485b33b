"""Robot registry, specs, assets and agent interface (fast checks)."""
from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

from s2r.robots import ROBOTS, get_robot

NAMES = ["panda", "piper", "widowx"]
AVAILABLE = [n for n in NAMES if n in ROBOTS]


def test_panda_registered_first():
    assert "panda" in ROBOTS
    assert get_robot("panda").agent_uid == "s2r_panda"


@pytest.mark.parametrize("name", AVAILABLE)
def test_spec_and_assets(name):
    from mani_skill.agents.registration import REGISTERED_AGENTS

    spec = get_robot(name)
    assert spec.agent_uid in REGISTERED_AGENTS
    assert spec.tcp_link == "tcp"
    urdf = Path(spec.urdf_path)
    assert urdf.is_file()
    root = ET.parse(urdf).getroot()
    links = {l.get("name") for l in root.iter("link")}
    assert "tcp" in links and spec.flange_link in links
    # every referenced mesh ships with the URDF, total asset size stays small
    for mesh in root.iter("mesh"):
        assert (urdf.parent / mesh.get("filename")).is_file(), mesh.get("filename")
    size = sum(p.stat().st_size for p in urdf.parent.rglob("*") if p.is_file())
    assert size < 3 * 2**20
    assert 0 < spec.visual_triangles <= 10_500
    n_joints = sum(1 for j in root.iter("joint") if j.get("type") in ("revolute", "prismatic", "continuous"))
    assert len(spec.rest_qpos) == n_joints == spec.arm_dof + 2
    assert 0 < spec.cube_half_size * 2 < spec.gripper_stroke


@pytest.fixture(scope="module")
def sandbox():
    import gymnasium as gym
    import s2r.robots.sandbox  # noqa: F401

    envs = {}

    def make(name, mode):
        key = (name, mode)
        if key not in envs:
            envs[key] = gym.make("S2RRobotSandbox-v0", robot_uids=get_robot(name).agent_uid,
                                 control_mode=mode, obs_mode="state_dict", render_backend="none")
        env = envs[key]
        env.reset(seed=0)
        return env

    yield make
    for e in envs.values():
        e.close()


@pytest.mark.parametrize("name", AVAILABLE)
def test_agent_interface_and_rest_pose(name, sandbox):
    env = sandbox(name, "pd_ee_delta_pos")
    agent = env.unwrapped.agent
    spec = get_robot(name)
    assert agent.tcp.name == "tcp"
    assert env.action_space.shape == (4,)
    np.testing.assert_allclose(env.action_space.high, [0.05, 0.05, 0.05, 1.0], atol=1e-6)
    # rest pose: above the table, tool pointing down, gripper open
    T = agent.tcp_pose.to_transformation_matrix()[0].numpy()
    assert 0.08 < T[2, 3] < 0.35
    assert T[2, 2] < -0.99
    assert float(agent.gripper_opening[0]) == pytest.approx(spec.gripper_stroke, abs=2e-3)
    assert bool(agent.is_static(0.2)[0])
    assert not bool(agent.is_grasping(env.unwrapped.cube)[0])


@pytest.mark.parametrize("name", AVAILABLE)
def test_ee_delta_pos_moves_in_si_units(name, sandbox):
    env = sandbox(name, "pd_ee_delta_pos")
    agent = env.unwrapped.agent
    p0 = agent.tcp_pose.p[0].numpy().copy()
    for _ in range(10):
        env.step(np.array([0.005, -0.003, -0.003, 1.0], np.float32))
    for _ in range(5):
        env.step(np.array([0, 0, 0, 1.0], np.float32))
    d = agent.tcp_pose.p[0].numpy() - p0
    # each step moves the TCP by the commanded delta (relative to its current pose), ~90% tracked
    # within the step by the PD drives
    np.testing.assert_allclose(d, [0.05, -0.03, -0.03], rtol=0.2, atol=0.004)
    # out-of-bounds actions are clipped to the documented bound (0.05 m per step)
    p1 = agent.tcp_pose.p[0].numpy().copy()
    env.step(np.array([0, 0.5, 0, 1.0], np.float32))
    for _ in range(3):
        env.step(np.array([0, 0, 0, 1.0], np.float32))
    assert agent.tcp_pose.p[0, 1].item() - p1[1] == pytest.approx(0.05, abs=0.012)
