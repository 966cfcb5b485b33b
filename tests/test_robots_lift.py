"""Each robot grasps and lifts a cube sized for its gripper with a scripted pd_ee_delta_pos
sequence (move above, descend, close, lift), and its spawn box lies in its top-down workspace."""
from __future__ import annotations

import numpy as np
import pytest

from s2r.robots import get_robot

ROBOTS = ["panda", "piper", "widowx"]


def _run_lift(name: str, cube_xy):
    import gymnasium as gym
    import s2r.robots.sandbox  # noqa: F401

    spec = get_robot(name)
    env = gym.make("S2RRobotSandbox-v0", robot_uids=spec.agent_uid, control_mode="pd_ee_delta_pos",
                   obs_mode="state_dict", render_backend="none", cube_xy=cube_xy)
    env.reset(seed=0)
    u = env.unwrapped
    tcp = lambda: u.agent.tcp.pose.p[0].numpy()
    cube = lambda: u.cube.pose.p[0].numpy()

    def go(target, g, n=60, tol=0.002):
        for _ in range(n):
            err = target - tcp()
            if np.linalg.norm(err) < tol:
                break
            env.step(np.r_[np.clip(err, -0.02, 0.02), g].astype(np.float32))

    h = spec.cube_half_size
    c0 = cube().copy()
    go(c0 + [0, 0, 0.06], 1.0)                    # above the cube, open
    go(c0 + [0, 0, max(0.0, 0.003)], 1.0)         # descend around it
    for _ in range(8):                            # close
        env.step(np.array([0, 0, 0, -1.0], np.float32))
    grasped_before_lift = bool(u.agent.is_grasping(u.cube)[0])
    go(c0 + [0, 0, 0.08], -1.0)                   # lift 8 cm
    for _ in range(5):
        env.step(np.array([0, 0, 0, -1.0], np.float32))
    out = dict(gain=float(cube()[2] - c0[2]), grasping=bool(u.agent.is_grasping(u.cube)[0]),
               grasped_before_lift=grasped_before_lift, opening=float(u.agent.gripper_opening[0]),
               cube_size=2 * h)
    env.close()
    return out


@pytest.mark.parametrize("name", ROBOTS)
def test_scripted_grasp_and_lift(name):
    spec = get_robot(name)
    r = _run_lift(name, spec.spawn_center_xy)
    assert r["grasped_before_lift"], r
    assert r["gain"] >= 0.05, r
    assert r["grasping"], r
    # the fingers hold the cube: the gap is about the cube's size
    assert r["opening"] == pytest.approx(r["cube_size"], abs=0.006), r


@pytest.mark.parametrize("name", ROBOTS)
def test_lift_at_spawn_box_corner(name):
    spec = get_robot(name)
    (cx, cy), (hx, hy) = spec.spawn_center_xy, spec.spawn_half_extent_xy
    r = _run_lift(name, (cx + hx, cy + hy))
    assert r["gain"] >= 0.05 and r["grasping"], r


@pytest.mark.parametrize("name", ROBOTS)
def test_spawn_box_inside_topdown_workspace(name):
    from s2r.robots.workspace import topdown_ik

    spec = get_robot(name)
    (cx, cy), (hx, hy) = spec.spawn_center_xy, spec.spawn_half_extent_xy
    for x in (cx - hx, cx, cx + hx):
        for y in (cy - hy, cy, cy + hy):
            for z in (spec.cube_half_size, spec.cube_half_size + 0.06, spec.max_tcp_z):
                assert topdown_ik(name, (x, y, z)) is not None, (x, y, z)
