"""PlaceCube: pick the red cube and put it down inside the blue square marked on the table."""
from __future__ import annotations

import numpy as np
import torch

from mani_skill.utils.registration import register_env

from s2r.envs.base import S2RTabletopEnv
from s2r.schema import VectorLayout


@register_env("S2R-PlaceCube-v1", max_episode_steps=100)
class PlaceCubeEnv(S2RTabletopEnv):
    """Success: the cube's centre lies inside the blue square region (half side 2.5 cube half
    sizes, so the cube footprint overlaps it by at least half), the cube rests on the table
    (z within 5 mm of its half size), it is released (not grasped) and static (ManiSkill's
    PlaceSphere-v1 pattern with a planar region). Dense reward (max 5): reach + grasp + carry
    above the region (when grasped) + release inside it + static, 5 on success."""

    TASK = "PlaceCube"
    EPISODE_STEPS = 100
    MAX_REWARD = 5.0
    INSTRUCTIONS = (
        "place the red cube inside the blue square",
        "put the red block down in the blue region",
        "move the red cube into the blue box on the table",
        "pick up the red cube and drop it in the blue area",
        "set the red cube down on the blue square",
    )
    GOAL_FIELD = "region_pos"
    PRIVILEGED_LAYOUT = VectorLayout([("cube_pos", 3), ("cube_quat", 4), ("region_pos", 3), ("tcp_pos", 3),
                                      ("tcp_to_cube", 3), ("cube_to_region", 3), ("region_half", 1),
                                      ("is_grasped", 1)], kind="privileged")
    OBJECT_FIELDS = ("cube_pos", "region_pos")  # the target region is drawn on the table
    CUBE_RGB = (0.9, 0.1, 0.1)

    @property
    def region_half(self) -> float:
        return 2.5 * self.cube_half

    def _load_objects(self) -> None:
        self.cube = self.build_cube("cube", self.cube_half, self.CUBE_RGB)
        r = self.region_half
        self.region = self.build_marker("region", ("box", r, 0.001), 1.0, (0.1, 0.3, 0.9))
        self.goal_site = self.region

    def _colored_objects(self):
        return [(self.cube, self.CUBE_RGB)]

    def _physics_objects(self):
        return [self.cube]

    def _place_objects(self, draw: dict) -> None:
        cube = self.spawn_to_world(draw["object.xy"])
        goal = self.spawn_to_world(draw["goal.xy"])
        min_sep = self.region_half + 3 * self.cube_half
        d = goal - cube
        if np.linalg.norm(d) < min_sep:
            u = d / np.linalg.norm(d) if np.linalg.norm(d) > 1e-6 else self.ws_rot[:2, 1]
            goal = cube + u * min_sep
        self.place_actor(self.cube, cube, self.cube_half, draw["object.yaw"])
        self.region.set_position([goal[0], goal[1], 0.001])

    def evaluate(self):
        off = self.pose_of(self.cube).p - self.region.p
        inside = (off[:, 0].abs() <= self.region_half) & (off[:, 1].abs() <= self.region_half)
        on_table = (self.pose_of(self.cube).p[:, 2] - self.cube_half).abs() <= 0.005
        grasped = self.is_grasping(self.cube)
        static = self.cube.is_static(lin_thresh=1e-2, ang_thresh=0.5)
        placed = inside & on_table
        return {"success": placed & ~grasped & static, "is_obj_placed": placed,
                "is_grasped": grasped, "is_obj_static": static}

    def privileged_fields(self, info: dict) -> dict[str, torch.Tensor]:
        cube, region, tcp = self.pose_of(self.cube), self.region.p, self.pose_of(self.agent.tcp).p
        return dict(cube_pos=cube.p, cube_quat=cube.q, region_pos=region, tcp_pos=tcp, tcp_to_cube=cube.p - tcp,
                    cube_to_region=region - cube.p, region_half=torch.full((1, 1), self.region_half),
                    is_grasped=info["is_grasped"].float()[:, None])

    def compute_dense_reward(self, obs, action, info):
        tcp = self.pose_of(self.agent.tcp).p
        reward = 1 - torch.tanh(5 * torch.linalg.norm(self.pose_of(self.cube).p - tcp, axis=1))
        grasped = info["is_grasped"].float()
        reward = reward + grasped
        above = self.region.p.clone()
        above[:, 2] = self.cube_half + 0.03
        carry = 1 - torch.tanh(5 * torch.linalg.norm(above - self.pose_of(self.cube).p, axis=1))
        reward = reward + carry * grasped
        placed = info["is_obj_placed"].float()
        static = 1 - torch.tanh(5 * torch.linalg.norm(self.arm_qvel(), axis=1))
        reward = torch.where(placed.bool(), 3 + (1 - grasped) + static * (1 - grasped), reward)
        reward[info["success"]] = self.MAX_REWARD
        return reward
