"""StackCube: put the red cube on top of the green cube (ManiSkill StackCube-v1 rules)."""
from __future__ import annotations

import math

import numpy as np
import torch

from mani_skill.utils.registration import register_env

from s2r.envs.base import S2RTabletopEnv
from s2r.schema import VectorLayout


@register_env("S2R-StackCube-v1", max_episode_steps=100)
class StackCubeEnv(S2RTabletopEnv):
    """Success (ManiSkill StackCube-v1): red cube A on green cube B — xy offset <= sqrt(2) half
    sizes + 5 mm and z offset within 5 mm of two half sizes — A static (linear speed <= 1 cm/s,
    angular <= 0.5 rad/s) and A not grasped. Dense reward (max 8): reach A + grasp A (x2), bring
    A above B (x2, when grasped), release and keep static (x2 + 1), 8 on success."""

    TASK = "StackCube"
    EPISODE_STEPS = 100
    MAX_REWARD = 8.0
    INSTRUCTIONS = (
        "stack the red cube on the green cube",
        "put the red block on top of the green block",
        "place the red cube onto the green one",
        "pick up the red cube and set it on the green cube",
        "build a tower: red cube on green cube",
    )
    GOAL_FIELD = None  # the goal is cube B, an object in view
    PRIVILEGED_LAYOUT = VectorLayout([("cubeA_pos", 3), ("cubeA_quat", 4), ("cubeB_pos", 3), ("cubeB_quat", 4),
                                      ("tcp_pos", 3), ("tcp_to_cubeA", 3), ("cubeA_to_cubeB", 3), ("is_grasped", 1)],
                                     kind="privileged")
    OBJECT_FIELDS = ("cubeA_pos", "cubeB_pos")
    A_RGB = (0.9, 0.1, 0.1)
    B_RGB = (0.1, 0.8, 0.1)

    def _load_objects(self) -> None:
        self.cubeA = self.build_cube("cubeA", self.cube_half, self.A_RGB)
        self.cubeB = self.build_cube("cubeB", self.cube_half, self.B_RGB)

    def _colored_objects(self):
        return [(self.cubeA, self.A_RGB), (self.cubeB, self.B_RGB)]

    def _physics_objects(self):
        return [self.cubeA, self.cubeB]

    def _place_objects(self, draw: dict) -> None:
        a = self.spawn_to_world(draw["object.xy"])
        b = self.spawn_to_world(draw["object2.xy"])
        min_sep = 2 * math.sqrt(2) * self.cube_half + 0.02
        d = b - a
        if np.linalg.norm(d) < min_sep:  # deterministic fix-up keeps the draw reproducible
            u = d / np.linalg.norm(d) if np.linalg.norm(d) > 1e-6 else self.ws_rot[:2, 1]
            b = a + u * min_sep
        self.place_actor(self.cubeA, a, self.cube_half, draw["object.yaw"])
        self.place_actor(self.cubeB, b, self.cube_half, draw["object2.yaw"])

    def evaluate(self):
        h = self.cube_half
        off = self.pose_of(self.cubeA).p - self.pose_of(self.cubeB).p
        xy_ok = torch.linalg.norm(off[:, :2], axis=1) <= math.sqrt(2) * h + 0.005
        z_ok = torch.abs(off[:, 2] - 2 * h) <= 0.005
        on = xy_ok & z_ok
        static = self.cubeA.is_static(lin_thresh=1e-2, ang_thresh=0.5)
        grasped = self.is_grasping(self.cubeA)
        return {"success": on & static & ~grasped, "is_cubeA_on_cubeB": on,
                "is_cubeA_static": static, "is_grasped": grasped}

    def goal_command(self) -> torch.Tensor:
        """Where cube A must go: on top of cube B (which the policy still locates itself)."""
        target = self.pose_of(self.cubeB).p.clone()
        target[:, 2] += 2 * self.cube_half
        return target

    def privileged_fields(self, info: dict) -> dict[str, torch.Tensor]:
        a, b, tcp = self.pose_of(self.cubeA), self.pose_of(self.cubeB), self.pose_of(self.agent.tcp).p
        return dict(cubeA_pos=a.p, cubeA_quat=a.q, cubeB_pos=b.p, cubeB_quat=b.q, tcp_pos=tcp,
                    tcp_to_cubeA=a.p - tcp, cubeA_to_cubeB=b.p - a.p, is_grasped=info["is_grasped"].float()[:, None])

    def compute_dense_reward(self, obs, action, info):
        h = self.cube_half
        tcp = self.pose_of(self.agent.tcp).p
        reward = 2 * (1 - torch.tanh(5 * torch.linalg.norm(self.pose_of(self.cubeA).p - tcp, axis=1)))
        grasped = info["is_grasped"].float()
        reward = reward + 2 * grasped
        target = self.pose_of(self.cubeB).p.clone()
        target[:, 2] += 2 * h
        place = 1 - torch.tanh(5 * torch.linalg.norm(target - self.pose_of(self.cubeA).p, axis=1))
        reward = reward + 2 * place * grasped
        on = info["is_cubeA_on_cubeB"].float()
        gripper_open = 1.0 - grasped
        static = 1 - torch.tanh(5 * torch.linalg.norm(self.arm_qvel(), axis=1))
        reward = torch.where(on.bool(), 6 + gripper_open + static * gripper_open, reward)
        reward[info["success"]] = self.MAX_REWARD
        return reward
