"""Franka Emika Panda (7-DoF + parallel gripper) as the ManiSkill agent ``s2r_panda``.

Kinematics, limits, inertials and collision geometry are ManiSkill's bundled ``panda_v2.urdf``
(Franka's ``franka_description``); the visual meshes are ours, decimated ~40x (arm links) / ~20x (hand, fingers)
(``robots/build_assets.py``), so a 128x128 CPU frame costs a few ms instead of 60-110 ms.
"""
from __future__ import annotations

import numpy as np

from mani_skill.agents.registration import register_agent

from s2r.robots.common import ASSETS, S2RAgent, asset_info
from s2r.robots.spec import ROBOTS, RobotSpec

URDF = ASSETS / "panda" / "s2r_panda.urdf"

# ready pose: tcp ~0.18 m above the table top, pointing down, gripper open
REST_QPOS = (0.0, np.pi / 8, 0.0, -np.pi * 5 / 8, 0.0, np.pi * 3 / 4, np.pi / 4, 0.04, 0.04)


@register_agent()
class S2RPanda(S2RAgent):
    uid = "s2r_panda"
    robot_name = "panda"
    urdf_path = str(URDF)
    arm_joint_names = [f"panda_joint{i}" for i in range(1, 8)]
    gripper_joint_names = ["panda_finger_joint1", "panda_finger_joint2"]
    finger_link_names = ["panda_leftfinger", "panda_rightfinger"]
    gripper_open = 0.04
    rest_qpos = REST_QPOS
    # stiff PD so a position step is ~90% tracked within one 20 Hz control step (ManiSkill's stock
    # 1e3/1e2 tracks ~40%); force limits are Franka's published joint torques
    arm_stiffness = 1e4
    arm_damping = 2e2
    arm_force_limit = (87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0)


SPEC = ROBOTS.register("panda")(RobotSpec(
    name="panda",
    agent_uid=S2RPanda.uid,
    arm_dof=7,
    gripper_stroke=0.08,
    cube_half_size=0.02,
    reach=0.855,
    base_xyz=(-0.615, 0.0, 0.0),
    spawn_center_xy=(0.0, 0.0),
    spawn_half_extent_xy=(0.1, 0.1),
    rest_qpos=REST_QPOS,
    param_source="Franka DH (docs) via ManiSkill panda_v2.urdf: limits, inertials, collision; "
                 "own decimated visuals",
    visual_triangles=int(asset_info("panda").get("visual_triangles", 0)),
    flange_link="panda_link8",
    urdf_path=str(URDF),
    workspace="top-down over the spawn box up to tcp z 0.40 m; 0.15-0.77 m from the base at table height (docs/robots.md)",
    max_tcp_z=0.40,
))
