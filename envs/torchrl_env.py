"""TorchRL adapter: every task x robot x rig as a TorchRL ``EnvBase`` (GymWrapper-based).

ManiSkill reports ``num_envs = 1`` on ``unwrapped``, which makes ``GymWrapper`` expect a batch
of 1 against unbatched specs (pytorch/rl#2736). ``_HideNumEnvs`` makes ``unwrapped`` return the
unbatched s2r gymnasium env itself, so GymWrapper sees a plain single env. Observations keep
the nested layout (``("cameras", "front", "rgb")`` uint8, depth float metres, ``proprio``,
``privileged``, ``instruction_id``); ``success`` is read from the step info into the output.
"""
from __future__ import annotations

from typing import Any, Callable

import gymnasium as gym


def _info_reader(key: str, spec, value: Callable[[dict], Any]):
    """A TorchRL info reader writing ``value(info)`` under ``key`` (TorchRL imported lazily)."""
    from torchrl.data import Composite
    from torchrl.envs.gym_like import BaseInfoDictReader

    class _InfoReader(BaseInfoDictReader):
        def __call__(self, info_dict: dict, tensordict):
            tensordict.set(key, value(info_dict))
            return tensordict

        @property
        def info_spec(self):
            return Composite({key: spec})

    return _InfoReader()


def SuccessReader():
    """The s2r info's plain-bool ``success``."""
    import torch
    from torchrl.data import Categorical

    return _info_reader("success", Categorical(2, shape=(), dtype=torch.bool),
                        lambda info: torch.tensor(bool(info.get("success", False))))


def TransferDrawReader():
    """The episode's transfer draw (``transfer_vector`` of ``info["rand"]``) under
    ``transfer_draw``: privileged, for a critic; the actor never reads it."""
    import torch
    from torchrl.data import Unbounded

    from s2r.domain_rand.transfer import TRANSFER_DIM, transfer_vector

    return _info_reader("transfer_draw", Unbounded(shape=(TRANSFER_DIM,), dtype=torch.float32),
                        lambda info: torch.from_numpy(transfer_vector(info.get("rand", {}))))


def EpisodeSeedReader():
    """The episode's seed (``info["rand"]["seed"]``) under ``episode_seed``: PPO groups the
    episodes that replay one seed (``ppo.group_size``)."""
    import torch
    from torchrl.data import Unbounded

    return _info_reader("episode_seed", Unbounded(shape=(), dtype=torch.int64),
                        lambda info: torch.tensor(int(info.get("rand", {}).get("seed", -1))))


class _HideNumEnvs(gym.Wrapper):
    @property
    def unwrapped(self) -> gym.Env:  # what GymWrapper inspects for num_envs
        return self


def make_torchrl_env(task: str, robot: str = "panda", cameras: str = "stereo", rand: str = "L0", *,
                     image_size: tuple[int, int] = (128, 128), control_mode: str = "pd_ee_delta_pos",
                     seed: int | None = None, transfer: Any = None, step_count: bool = True,
                     execute_steps: int = 1, seed_pool: list[int] | None = None, replay_prob: float = 0.0,
                     transfer_draw: bool = False, seed_repeat: int = 1, **kw: Any):
    """A TorchRL env passing ``check_env_specs``; ``success`` (bool) is in every step output.
    ``execute_steps`` > 1: each step executes that many actions (``ExecuteChunk``), the action
    being their concatenation. ``seed_pool``: unseeded resets replay one of these episode seeds
    with probability ``replay_prob`` (``SeedReplay``); ``seed_repeat`` > 1: each episode seed is
    played that many times in a row and every output holds it under ``episode_seed``. ``transfer_draw``: every output also holds
    the episode's transfer draw (``TransferDrawReader``), for a privileged critic."""
    from torchrl.envs import GymWrapper, RewardSum, StepCounter, TransformedEnv

    from s2r.envs import make_env
    from s2r.envs.wrappers import ExecuteChunk, SeedReplay

    genv = make_env(task, robot, cameras, rand, image_size=image_size, control_mode=control_mode,
                    seed=None, transfer=transfer, **kw)
    if seed_pool or seed_repeat > 1:
        genv = SeedReplay(genv, seed_pool or [], replay_prob, seed_repeat)
    if execute_steps > 1:
        genv = ExecuteChunk(genv, execute_steps)
    env = GymWrapper(_HideNumEnvs(genv), device="cpu")
    env.set_info_dict_reader(SuccessReader())
    if transfer_draw:
        env.set_info_dict_reader(TransferDrawReader())
    if seed_repeat > 1:
        env.set_info_dict_reader(EpisodeSeedReader())
    if seed is not None:
        env.set_seed(seed)
    tenv = TransformedEnv(env, RewardSum())
    if step_count:
        tenv.append_transform(StepCounter())
    return tenv
