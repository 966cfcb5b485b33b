"""A minimal ManiSkill scene for checking a robot: ground plane as the table top (z=0), the robot
at its ``RobotSpec.base_xyz`` in the rest pose, one cube sized for its gripper and one 128x128
camera. Used by the robot tests and ``bench/render_robots.py``; tasks live in ``s2r.envs``.

    env = gym.make("S2RRobotSandbox-v0", robot_uids="s2r_panda", control_mode="pd_ee_delta_pos")
"""
from __future__ import annotations

import numpy as np
import sapien
import torch

from mani_skill.envs.sapien_env import BaseEnv
from mani_skill.sensors.camera import CameraConfig
from mani_skill.utils import sapien_utils
from mani_skill.utils.building import actors
from mani_skill.utils.registration import register_env
from mani_skill.utils.structs.pose import Pose

import s2r.robots.all  # noqa: F401  (registers the s2r agents)
from s2r.robots.spec import ROBOTS

ENV_ID = "S2RRobotSandbox-v0"


def spec_for_uid(uid: str):
    for _, spec in ROBOTS.items():
        if spec.agent_uid == uid:
            return spec
    return None


@register_env(ENV_ID, max_episode_steps=200)
class RobotSandboxEnv(BaseEnv):
    SUPPORTED_ROBOTS = [s.agent_uid for _, s in ROBOTS.items()] + ["panda"]
    SUPPORTED_REWARD_MODES = ("none", "sparse")

    def __init__(self, *args, robot_uids="s2r_panda", cube_xy=None, with_cube=True, with_table=True,
                 camera_eye=(0.35, 0.45, 0.45), camera_target=(-0.2, 0.0, 0.15), **kwargs):
        self.robot_spec = spec_for_uid(robot_uids)
        if self.robot_spec is None:  # ManiSkill's stock Panda, for the render bench
            self.robot_spec = ROBOTS.get("panda")
        self.cube_xy = self.robot_spec.spawn_center_xy if cube_xy is None else tuple(cube_xy)
        self.with_cube = with_cube
        self.with_table = with_table  # False: the arm in free space (system identification)
        self.camera_eye, self.camera_target = camera_eye, camera_target
        kwargs.setdefault("reward_mode", "none")
        super().__init__(*args, robot_uids=robot_uids, **kwargs)

    @property
    def _default_sensor_configs(self):
        pose = sapien_utils.look_at(eye=list(self.camera_eye), target=list(self.camera_target))
        return [CameraConfig("base_camera", pose, 128, 128, np.pi / 2, 0.01, 100)]

    @property
    def _default_human_render_camera_configs(self):
        pose = sapien_utils.look_at(eye=list(self.camera_eye), target=list(self.camera_target))
        return CameraConfig("render_camera", pose, 384, 384, 1.0, 0.01, 100)

    def _load_agent(self, options: dict):
        super()._load_agent(options, sapien.Pose(p=list(self.robot_spec.base_xyz)))

    def _load_lighting(self, options: dict):
        self.scene.set_ambient_light([0.4, 0.4, 0.4])
        self.scene.add_directional_light([0.3, 0.3, -1.0], [0.8, 0.8, 0.8], shadow=False)

    def _load_scene(self, options: dict):
        if self.with_table:
            self.ground = actors.build_box(
                self.scene, half_sizes=[1.0, 1.0, 0.01], color=[0.55, 0.45, 0.35, 1],
                name="table_top", body_type="static", initial_pose=sapien.Pose(p=[0, 0, -0.01]))
        if self.with_cube:
            h = self.robot_spec.cube_half_size
            self.cube = actors.build_cube(self.scene, half_size=h, color=[1, 0, 0, 1], name="cube",
                                          initial_pose=sapien.Pose(p=[*self.cube_xy, h]))

    def _initialize_episode(self, env_idx: torch.Tensor, options: dict):
        with torch.device(self.device):
            qpos = torch.as_tensor(self.robot_spec.rest_qpos, dtype=torch.float32)
            if self.agent.robot.max_dof != len(qpos):  # stock panda
                qpos = torch.as_tensor(self.agent.keyframes["rest"].qpos, dtype=torch.float32)
            self.agent.reset(qpos.expand(len(env_idx), -1))
            self.agent.robot.set_pose(sapien.Pose(p=list(self.robot_spec.base_xyz)))
            if self.with_cube:
                h = self.robot_spec.cube_half_size
                p = torch.tensor([[*self.cube_xy, h]]).expand(len(env_idx), -1)
                self.cube.set_pose(Pose.create_from_pq(p, torch.tensor([[1.0, 0, 0, 0]]).expand(len(env_idx), -1)))

    def evaluate(self):
        return {}

    def _get_obs_extra(self, info: dict):
        return dict(tcp_pose=self.agent.tcp.pose.raw_pose)
