"""Importing this module registers every task in ``s2r.envs.TASKS`` and with ManiSkill."""
from s2r.envs import TASKS
from s2r.envs.pick_cube import PickCubeEnv

TASKS.register("PickCube")(PickCubeEnv)
from s2r.envs.place_cube import PlaceCubeEnv
from s2r.envs.push_cube import PushCubeEnv
from s2r.envs.stack_cube import StackCubeEnv

TASKS.register("PushCube")(PushCubeEnv)
TASKS.register("StackCube")(StackCubeEnv)
TASKS.register("PlaceCube")(PlaceCubeEnv)
