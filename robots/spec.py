"""What a task, an expert, a trainer or an exporter needs to know about a robot."""
from __future__ import annotations

from dataclasses import dataclass, field

from s2r.registry import Registry


@dataclass(frozen=True)
class RobotSpec:
    name: str                      # CLI name: panda | piper | widowx
    agent_uid: str                 # ManiSkill agent uid (registered with @register_agent)
    arm_dof: int
    gripper_stroke: float          # m, total finger opening
    cube_half_size: float          # m, cube sized for this gripper
    reach: float                   # m, published reach
    base_xyz: tuple[float, float, float]       # robot base in the task world (table top at z=0)
    spawn_center_xy: tuple[float, float]       # object spawn box centre (world frame)
    spawn_half_extent_xy: tuple[float, float]  # object spawn box half size
    rest_qpos: tuple[float, ...]   # arm joints then gripper joints
    param_source: str              # where kinematics/limits come from
    tcp_link: str = "tcp"
    notes: dict[str, str] = field(default_factory=dict)
    visual_triangles: int = 0      # total triangles of the shipped visual meshes
    flange_link: str = ""          # URDF link of the arm's tool flange (before the gripper)
    urdf_path: str = ""            # the shipped URDF
    workspace: str = ""            # reachable workspace above the table (text, see docs/robots.md)
    max_tcp_z: float = 0.30        # m: highest tcp (table z=0) reachable pointing down over the whole
                                   # spawn box; cap carry/goal heights with it (PIPER: 0.10)


ROBOTS: Registry[RobotSpec] = Registry("robot", populate="s2r.robots.all")


def get_robot(name: str) -> RobotSpec:
    return ROBOTS.get(name)
