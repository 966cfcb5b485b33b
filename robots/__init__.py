"""Robot descriptions (URDF + meshes owned by s2r) registered as ManiSkill agents."""
from s2r.robots.spec import ROBOTS, RobotSpec, get_robot

__all__ = ["ROBOTS", "RobotSpec", "get_robot"]
