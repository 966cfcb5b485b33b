"""Published kinematic and limit parameters of the s2r robots (pure data, no simulator imports).

Sources (see ``../shared/reference/robots.md`` and ``docs/robots.md``):

* PIPER: AgileX ``piper_sdk`` ``kinematics/piper_fk.py`` modified-DH table with the firmware
  >= S-V1.6-3 offsets (``dh_is_offset=1``); joint limits from ``piper_param_manager.py``;
  gripper 0-70 mm; masses/inertials from piper_ros ``piper_description.urdf`` (current-firmware
  variant).
* WidowX 250s: Interbotix ``interbotix_xsarm_descriptions/urdf/wx250s.urdf.xacro`` (joint table,
  limits, efforts, velocities, masses, inertials).
* Panda: Franka's published (modified) DH parameters and joint limits; the URDF limits come from
  ManiSkill's bundled ``panda_v2.urdf``.
"""
from __future__ import annotations

import math

DEG = math.pi / 180.0

# --------------------------------------------------------------------------------------------- #
# AgileX PIPER
# --------------------------------------------------------------------------------------------- #
# rows: (a_{i-1} m, alpha_{i-1} rad, d_i m, theta_offset_i rad)   [modified / Craig DH]
PIPER_MDH = (
    (0.0, 0.0, 0.123, 0.0),
    (0.0, -math.pi / 2, 0.0, -172.22 * DEG),
    (0.28503, 0.0, 0.0, -102.78 * DEG),
    (-0.02198, math.pi / 2, 0.25075, 0.0),
    (0.0, -math.pi / 2, 0.0, 0.0),
    (0.0, math.pi / 2, 0.091, 0.0),
)
PIPER_JOINTS = ("joint1", "joint2", "joint3", "joint4", "joint5", "joint6")
PIPER_LOWER = (-2.6179, 0.0, -2.967, -1.745, -1.22, -2.0944)     # piper_param_manager.py
PIPER_UPPER = (2.6179, 3.14, 0.0, 1.745, 1.22, 2.0944)
PIPER_VELOCITY = (5.0, 5.0, 5.0, 5.0, 5.0, 3.0)                   # rad/s, piper_description.urdf
PIPER_EFFORT = (100.0,) * 6                                       # N m, piper_description.urdf
PIPER_GRIPPER_MAX = 0.070      # m total opening (SDK GripperCtrl range 0..70 mm); 35 mm per finger
PIPER_GRIPPER_EFFORT_MAX = 5.0  # N m (GripperCtrl effort 0..5000 in 0.001 N m)
# flange (link6) -> gripper_base: fixed Rz(+90 deg) (piper_description.urdf); fingers slide at
# z = 0.1358 m; our TCP sits at the finger-pad centre, 15 mm back from the finger frames.
PIPER_GRIPPER_BASE_YAW = math.pi / 2
PIPER_FINGER_Z = 0.1358
PIPER_TCP_Z = 0.1208
PIPER_REACH = 0.626            # m (AgileX spec, [U] third-party guide)

# --------------------------------------------------------------------------------------------- #
# Interbotix WidowX 250s (wx250s.urdf.xacro). Joint frames are all axis-aligned (rpy = 0).
# --------------------------------------------------------------------------------------------- #
# (joint, parent xyz offset m, axis, lower, upper, effort N m, velocity rad/s)
WX250S_JOINTS = (
    ("waist", (0.0, 0.0, 0.072), (0, 0, 1), -math.pi + 1e-5, math.pi - 1e-5, 10.0, math.pi),
    ("shoulder", (0.0, 0.0, 0.03865), (0, 1, 0), -108 * DEG, 114 * DEG, 20.0, math.pi),
    ("elbow", (0.04975, 0.0, 0.25), (0, 1, 0), -123 * DEG, 92 * DEG, 15.0, math.pi),
    ("forearm_roll", (0.175, 0.0, 0.0), (1, 0, 0), -math.pi + 1e-5, math.pi - 1e-5, 2.0, math.pi),
    ("wrist_angle", (0.075, 0.0, 0.0), (0, 1, 0), -100 * DEG, 123 * DEG, 5.0, math.pi),
    ("wrist_rotate", (0.065, 0.0, 0.0), (1, 0, 0), -math.pi + 1e-5, math.pi - 1e-5, 1.0, math.pi),
)
WX250S_EE_ARM = 0.043          # gripper_link -> ee_arm_link (x)
WX250S_FINGERS = 0.023         # gripper_bar_link (= ee_arm_link) -> fingers_link (x)
WX250S_EE_GRIPPER = 0.027575   # fingers_link -> ee_gripper_link (x)
WX250S_FINGER_LOWER = 0.015    # m, left_finger joint (right mimics with -1)
WX250S_FINGER_UPPER = 0.037
WX250S_FINGER_EFFORT = 5.0
WX250S_FINGER_VELOCITY = 1.0
WX250S_REACH = 0.650

# --------------------------------------------------------------------------------------------- #
# Franka Panda
# --------------------------------------------------------------------------------------------- #
# Franka's modified DH (a_{i-1}, d_i, alpha_{i-1}); flange d = 0.107; hand Rz(-pi/4); TCP +0.1034
PANDA_MDH = (
    (0.0, 0.333, 0.0),
    (0.0, 0.0, -math.pi / 2),
    (0.0, 0.316, math.pi / 2),
    (0.0825, 0.0, math.pi / 2),
    (-0.0825, 0.384, -math.pi / 2),
    (0.0, 0.0, math.pi / 2),
    (0.088, 0.0, math.pi / 2),
)
PANDA_FLANGE_D = 0.107
PANDA_TCP_D = 0.1034
PANDA_JOINTS = tuple(f"panda_joint{i}" for i in range(1, 8))
PANDA_LOWER = (-2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973)
PANDA_UPPER = (2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973)
PANDA_VELOCITY = (2.175, 2.175, 2.175, 2.175, 2.61, 2.61, 2.61)
PANDA_EFFORT = (87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0)
PANDA_GRIPPER_MAX = 0.08       # m total opening (0.04 per finger)
PANDA_REACH = 0.855
