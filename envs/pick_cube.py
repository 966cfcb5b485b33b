"""PickCube: grasp the red cube and bring it to the green goal point (ManiSkill PickCube-v1 rules)."""
from __future__ import annotations

import torch

from mani_skill.utils.registration import register_env

from s2r.envs.base import S2RTabletopEnv
from s2r.schema import VectorLayout


@register_env("S2R-PickCube-v1", max_episode_steps=100)
class PickCubeEnv(S2RTabletopEnv):
    """Success: ||goal - cube|| <= 0.025 m and the arm is static (|qvel| <= 0.2 rad/s), as in
    ManiSkill PickCube-v1. The goal sphere is visible to the cameras (an image policy must see
    it). Dense reward (max 5): reach + grasped + place*grasped + static*placed, 5 on success."""

    TASK = "PickCube"
    EPISODE_STEPS = 100
    MAX_REWARD = 5.0
    GOAL_THRESH = 0.025
    # Visible goal: 2 cm radius (~10 px at 128x128, as large as the cube) so an image policy
    # can find it; a 1.2 cm sphere was ~5 px and a stereo policy located it only to ~8 cm.
    GOAL_RADIUS = 0.02
    MAX_GOAL_HEIGHT = 0.25  # m above the cube's rest height, scaled by the workspace scale
    INSTRUCTIONS = (
        "pick up the red cube and move it to the green target",
        "grasp the red cube and bring it to the green ball",
        "lift the red block to the green marker",
        "move the red cube to the goal shown by the green sphere",
        "take the red cube and hold it at the green target",
    )
    PRIVILEGED_LAYOUT = VectorLayout([("cube_pos", 3), ("cube_quat", 4), ("goal_pos", 3), ("tcp_pos", 3),
                                      ("tcp_to_cube", 3), ("cube_to_goal", 3), ("is_grasped", 1)], kind="privileged")
    OBJECT_FIELDS = ("cube_pos", "goal_pos")  # the goal sphere is in view
    CUBE_RGB = (0.9, 0.1, 0.1)

    def _load_objects(self) -> None:
        self.cube = self.build_cube("cube", self.cube_half, self.CUBE_RGB)
        self.goal_site = self.build_marker("goal_site", "sphere", self.GOAL_RADIUS, (0.1, 0.85, 0.1))

    def _colored_objects(self):
        return [(self.cube, self.CUBE_RGB)]

    def _physics_objects(self):
        return [self.cube]

    def _place_objects(self, draw: dict) -> None:
        self.place_actor(self.cube, self.spawn_to_world(draw["object.xy"]), self.cube_half, draw["object.yaw"])
        z = self.cube_half + float(draw["goal.height"]) * self.MAX_GOAL_HEIGHT * min(self.ws_scale, 1.0)
        # keep the goal where the gripper can still point down (PIPER's wrist stops it at ~0.1 m)
        z = min(z, max(self.robot_spec.max_tcp_z - 0.01, 2 * self.cube_half))
        self.goal_site.set_position([*self.spawn_to_world(draw["goal.xy"]), z])

    def evaluate(self):
        placed = torch.linalg.norm(self.goal_site.p - self.pose_of(self.cube).p, axis=1) <= self.GOAL_THRESH
        static = torch.max(torch.abs(self.arm_qvel()), 1)[0] <= 0.2
        return {"success": placed & static, "is_obj_placed": placed, "is_robot_static": static,
                "is_grasped": self.is_grasping(self.cube)}

    def privileged_fields(self, info: dict) -> dict[str, torch.Tensor]:
        cube, goal, tcp = self.pose_of(self.cube), self.goal_site.p, self.pose_of(self.agent.tcp).p
        return dict(cube_pos=cube.p, cube_quat=cube.q, goal_pos=goal, tcp_pos=tcp, tcp_to_cube=cube.p - tcp,
                    cube_to_goal=goal - cube.p, is_grasped=info["is_grasped"].float()[:, None])

    def compute_dense_reward(self, obs, action, info):
        tcp_to_obj = torch.linalg.norm(self.pose_of(self.cube).p - self.pose_of(self.agent.tcp).p, axis=1)
        reward = 1 - torch.tanh(5 * tcp_to_obj)
        grasped = info["is_grasped"].float()
        reward = reward + grasped
        obj_to_goal = torch.linalg.norm(self.goal_site.p - self.pose_of(self.cube).p, axis=1)
        reward = reward + (1 - torch.tanh(5 * obj_to_goal)) * grasped
        static = 1 - torch.tanh(5 * torch.linalg.norm(self.arm_qvel(), axis=1))
        reward = reward + static * info["is_obj_placed"].float()
        reward[info["success"]] = self.MAX_REWARD
        return reward
