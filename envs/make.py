"""``make_env``: validate names first (fast, clear errors), then build the ManiSkill env."""
from __future__ import annotations

from typing import Any

import gymnasium as gym

from s2r.errors import S2RError, unknown_name

CONTROL_MODES = ("pd_joint_pos", "pd_joint_delta_pos", "pd_ee_delta_pos", "pd_ee_delta_pose")


def validate(task: str, robot: str, cameras: str, rand: str, control_mode: str) -> None:
    """Raise S2RError for any unknown name before anything heavy is built."""
    from s2r.domain_rand import LEVELS
    from s2r.envs import TASKS
    from s2r.envs.cameras import RIGS
    from s2r.robots import ROBOTS

    for reg, name in ((TASKS, task), (ROBOTS, robot), (RIGS, cameras), (LEVELS, rand)):
        reg.get(name)
    if control_mode not in CONTROL_MODES:
        raise unknown_name("control mode", control_mode, CONTROL_MODES)


def make_env(task: str, robot: str = "panda", cameras: str = "stereo", rand: str = "L0", *,
             image_size: tuple[int, int] = (128, 128), control_mode: str = "pd_ee_delta_pos",
             seed: int | None = None, transfer: Any = None, obs_mode: str = "rgb+depth",
             reward_mode: str = "normalized_dense", max_episode_steps: int | None = None,
             terminate_on_success: bool = True, **kw: Any) -> gym.Env:
    validate(task, robot, cameras, rand, control_mode)
    if obs_mode not in ("rgb+depth", "state_dict"):
        raise S2RError(f"Unknown obs_mode {obs_mode!r}. Accepted values: rgb+depth (cameras), "
                       "state_dict (proprio + privileged only, no rendering).")
    from s2r.envs import TASKS
    from s2r.envs.wrappers import S2RGymEnv

    cls = TASKS.get(task)
    env = gym.make(f"S2R-{task}-v1", robot=robot, cameras=cameras, rand=rand,
                   image_size=tuple(image_size), transfer=transfer, obs_mode=obs_mode,
                   control_mode=control_mode, reward_mode=reward_mode,
                   sim_backend="physx_cpu", render_backend="cpu",
                   max_episode_steps=max_episode_steps or cls.EPISODE_STEPS, **kw)
    env = S2RGymEnv(env, terminate_on_success=terminate_on_success)
    if seed is not None:
        env.reset(seed=seed)
    return env
