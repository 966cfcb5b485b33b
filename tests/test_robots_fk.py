"""Forward kinematics of the shipped URDFs against independent implementations of the
manufacturers' published parameters: 1000 random configurations inside the joint limits,
tool frame within 1 mm and 0.5 deg.

The reference models below are written from the published tables only (they do not read the
URDFs nor ``s2r.robots.params``):

* Panda: Franka's modified DH table, flange d = 0.107, hand Rz(-pi/4), TCP +0.1034 (franka docs).
* PIPER: piper_sdk ``piper_fk.py`` modified DH in mm/deg with the firmware >= S-V1.6-3 offsets;
  s2r's TCP is the fixed gripper_base Rz(+90 deg) then +120.8 mm along the tool axis.
* WidowX 250s: Interbotix ``wx250s.urdf.xacro`` joint table (origins, axes) down to
  ``ee_gripper_link``; s2r's ``tcp`` is that point with z turned onto the gripper's x axis.
"""
from __future__ import annotations

import math
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from s2r.robots import get_robot

N_CONFIGS = 1000
POS_TOL = 1e-3          # m
ROT_TOL = 0.5           # deg


# ---------------------------------------------------------------------------- reference models
def _rx(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[1, 0, 0, 0], [0, c, -s, 0], [0, s, c, 0], [0, 0, 0, 1.0]])


def _ry(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0, s, 0], [0, 1, 0, 0], [-s, 0, c, 0], [0, 0, 0, 1.0]])


def _rz(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0, 0], [s, c, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1.0]])


def _t(x=0.0, y=0.0, z=0.0):
    T = np.eye(4)
    T[:3, 3] = (x, y, z)
    return T


def _craig(a, alpha, d, theta):
    return _rx(alpha) @ _t(x=a) @ _rz(theta) @ _t(z=d)


def panda_reference(q):
    # Franka Control Interface docs: (a, d, alpha) per joint, modified DH
    a = (0, 0, 0, 0.0825, -0.0825, 0, 0.088)
    d = (0.333, 0, 0.316, 0, 0.384, 0, 0)
    alpha = (0, -math.pi / 2, math.pi / 2, math.pi / 2, -math.pi / 2, math.pi / 2, math.pi / 2)
    T = np.eye(4)
    for i in range(7):
        T = T @ _craig(a[i], alpha[i], d[i], q[i])
    flange = T @ _t(z=0.107)
    tcp = flange @ _rz(-math.pi / 4) @ _t(z=0.1034)
    return {"panda_link8": flange, "tcp": tcp}


def piper_reference(q):
    # piper_sdk kinematics/piper_fk.py, dh_is_offset = 1 (mm, deg)
    a = (0, 0, 285.03, -21.98, 0, 0)
    alpha = (0, -90, 0, 90, -90, 90)
    d = (123, 0, 0, 250.75, 0, 91)
    offset = (0, -172.22, -102.78, 0, 0, 0)
    T = np.eye(4)
    for i in range(6):
        T = T @ _craig(a[i] / 1000, math.radians(alpha[i]), d[i] / 1000, q[i] + math.radians(offset[i]))
    tcp = T @ _rz(math.pi / 2) @ _t(z=0.1208)
    return {"link6": T, "tcp": tcp}


def widowx_reference(q):
    # wx250s.urdf.xacro: (origin xyz, axis) per joint, rpy = 0 everywhere
    table = (((0, 0, 0.072), "z"), ((0, 0, 0.03865), "y"), ((0.04975, 0, 0.25), "y"),
             ((0.175, 0, 0), "x"), ((0.075, 0, 0), "y"), ((0.065, 0, 0), "x"))
    rot = {"x": _rx, "y": _ry, "z": _rz}
    T = np.eye(4)
    for (xyz, axis), qi in zip(table, q):
        T = T @ _t(*xyz) @ rot[axis](qi)
    ee_arm = T @ _t(x=0.043)
    ee_gripper = ee_arm @ _t(x=0.023) @ _t(x=0.027575)   # gripper_bar (0) -> fingers -> ee_gripper
    return {"ee_arm_link": ee_arm, "ee_gripper_link": ee_gripper, "tcp": ee_gripper @ _ry(math.pi / 2)}


REFERENCES = {"panda": panda_reference, "piper": piper_reference, "widowx": widowx_reference}

# published joint limits (rad), independent of the URDFs
PUBLISHED_LIMITS = {
    "panda": [(-2.8973, 2.8973), (-1.7628, 1.7628), (-2.8973, 2.8973), (-3.0718, -0.0698),
              (-2.8973, 2.8973), (-0.0175, 3.7525), (-2.8973, 2.8973)],
    "piper": [(-2.6179, 2.6179), (0.0, 3.14), (-2.967, 0.0), (-1.745, 1.745), (-1.22, 1.22),
              (-2.0944, 2.0944)],
    "widowx": [(-math.pi, math.pi), (math.radians(-108), math.radians(114)),
               (math.radians(-123), math.radians(92)), (-math.pi, math.pi),
               (math.radians(-100), math.radians(123)), (-math.pi, math.pi)],
}
PUBLISHED_GRIPPER = {"panda": (0.0, 0.04), "piper": (0.0, 0.035), "widowx": (0.015, 0.037)}  # per finger


# ------------------------------------------------------------------------------------ helpers
def _urdf_joints(path):
    root = ET.parse(path).getroot()
    return [j for j in root.iter("joint") if j.get("type") in ("revolute", "prismatic")]


def _pose_err(T_a, T_b):
    dp = float(np.linalg.norm(T_a[:3, 3] - T_b[:3, 3]))
    R = T_a[:3, :3].T @ T_b[:3, :3]
    ang = math.degrees(math.acos(max(-1.0, min(1.0, (np.trace(R) - 1) / 2))))
    return dp, ang


def _configs(name, n, seed=0):
    spec = get_robot(name)
    joints = _urdf_joints(spec.urdf_path)
    lo = np.array([float(j.find("limit").get("lower")) for j in joints])
    hi = np.array([float(j.find("limit").get("upper")) for j in joints])
    rng = np.random.default_rng(seed)
    return rng.uniform(lo, hi, size=(n, len(joints)))


@pytest.fixture(scope="module", params=["panda", "piper", "widowx"])
def name(request):
    return request.param


def test_joint_limits_as_published(name):
    spec = get_robot(name)
    joints = _urdf_joints(spec.urdf_path)
    arm, fingers = joints[: spec.arm_dof], joints[spec.arm_dof:]
    for j, (lo, hi) in zip(arm, PUBLISHED_LIMITS[name]):
        lim = j.find("limit")
        assert float(lim.get("lower")) == pytest.approx(lo, abs=2e-4), j.get("name")
        assert float(lim.get("upper")) == pytest.approx(hi, abs=2e-4), j.get("name")
        assert float(lim.get("velocity")) > 0 and float(lim.get("effort")) > 0
    assert len(fingers) == 2
    for j in fingers:
        lim = j.find("limit")
        assert (float(lim.get("lower")), float(lim.get("upper"))) == pytest.approx(PUBLISHED_GRIPPER[name])


def test_pinocchio_fk_matches_published_model(name):
    """The model ManiSkill's IK uses (SAPIEN pinocchio, built from the URDF)."""
    from sapien.wrapper.pinocchio_model import PinocchioModel

    spec = get_robot(name)
    xml = open(spec.urdf_path).read()
    root = ET.fromstring(xml)
    links = [l.get("name") for l in root.iter("link")]
    pm = PinocchioModel(xml, [0, 0, -9.81])
    pm.set_joint_order([j.get("name") for j in _urdf_joints(spec.urdf_path)])
    pm.set_link_order(links)
    worst = (0.0, 0.0)
    for q in _configs(name, N_CONFIGS):
        ref = REFERENCES[name](q[: spec.arm_dof])
        pm.compute_forward_kinematics(q)
        for link, T_ref in ref.items():
            T = pm.get_link_pose(links.index(link)).to_transformation_matrix()
            dp, ang = _pose_err(T, T_ref)
            worst = (max(worst[0], dp), max(worst[1], ang))
    assert worst[0] <= POS_TOL and worst[1] <= ROT_TOL, worst


def test_physx_articulation_fk_matches_published_model(name):
    """The articulation SAPIEN/ManiSkill simulates (loaded by SAPIEN's URDF loader)."""
    import sapien

    spec = get_robot(name)
    scene = sapien.Scene()
    loader = scene.create_urdf_loader()
    loader.fix_root_link = True
    robot = loader.load(spec.urdf_path)
    links = {l.name: l for l in robot.get_links()}
    names = [j.get("name") for j in _urdf_joints(spec.urdf_path)]
    assert [j.name for j in robot.get_active_joints()] == names
    worst = (0.0, 0.0)
    for q in _configs(name, N_CONFIGS, seed=1):
        robot.set_qpos(q.astype(np.float32))
        for link, T_ref in REFERENCES[name](q[: spec.arm_dof]).items():
            T = links[link].entity_pose.to_transformation_matrix()
            dp, ang = _pose_err(T, T_ref)
            worst = (max(worst[0], dp), max(worst[1], ang))
    assert worst[0] <= POS_TOL and worst[1] <= ROT_TOL, worst


def test_piper_zero_pose_matches_sdk():
    """piper_sdk documents FK at zero: (56.128, 0, 213.266) mm, rpy (0, 85, 0) deg."""
    T = piper_reference(np.zeros(6))["link6"]
    np.testing.assert_allclose(T[:3, 3] * 1000, [56.128, 0, 213.266], atol=1e-3)
    R = T[:3, :3]
    pitch = math.degrees(math.asin(-R[2, 0]))
    assert pitch == pytest.approx(85.0, abs=1e-3)
