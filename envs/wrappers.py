"""Gymnasium view of an s2r ManiSkill task: unbatched numpy observations and plain info."""
from __future__ import annotations

import contextlib
from typing import Any

import gymnasium as gym
import numpy as np
import torch


def unbatch(x: Any) -> Any:
    """Nested dict of batch-1 tensors -> nested dict of numpy arrays without the batch dim."""
    if isinstance(x, dict):
        return {k: unbatch(v) for k, v in x.items()}
    if isinstance(x, torch.Tensor):
        return x[0].numpy()
    return x


def _space_for(key: str, value: np.ndarray, n_instructions: int) -> gym.Space:
    if key == "instruction_id":
        return gym.spaces.Box(0, n_instructions - 1, shape=(), dtype=np.int64)
    if value.dtype == np.uint8:
        return gym.spaces.Box(0, 255, shape=value.shape, dtype=np.uint8)
    if key == "depth":
        return gym.spaces.Box(0.0, np.inf, shape=value.shape, dtype=np.float32)
    return gym.spaces.Box(-np.inf, np.inf, shape=value.shape, dtype=value.dtype)


def space_from_obs(obs: dict, n_instructions: int) -> gym.spaces.Dict:
    return gym.spaces.Dict({k: space_from_obs(v, n_instructions) if isinstance(v, dict)
                            else _space_for(k, v, n_instructions) for k, v in obs.items()})


def _scalar(v: Any) -> Any:
    if isinstance(v, torch.Tensor):
        v = v.reshape(-1)[0].item() if v.numel() else None
    if isinstance(v, np.generic):
        v = v.item()
    return v


class ExecuteChunk(gym.Wrapper):
    """One step executes ``k`` actions in order (the action is their concatenation, [k*A]), as a
    chunking policy commits to the first k actions of each chunk: reward is their sum, the
    observation and info are the last one's, and the chunk stops early when the episode ends.
    PPO fine-tunes a chunk policy through this the way it is executed (``eval.execute_steps``).
    Only the returned observation is rendered (``render_skipped``)."""

    def __init__(self, env: gym.Env, k: int) -> None:
        super().__init__(env)
        if int(k) < 1:
            raise ValueError(f"ExecuteChunk needs k >= 1 actions per step, got {k}")
        self.k = int(k)
        a = env.action_space
        self.action_space = gym.spaces.Box(np.tile(a.low, self.k), np.tile(a.high, self.k), dtype=a.dtype)

    def step(self, action):
        actions = np.asarray(action).reshape(self.k, -1)
        total, last = 0.0, len(actions) - 1
        for i, a in enumerate(actions):
            with render_skipped(self.env, skip=i < last):
                obs, reward, terminated, truncated, info = self.env.step(a)
            total += float(reward)
            if terminated or truncated:
                if i < last and hasattr(self.env, "observe"):
                    obs = self.env.observe()  # ended inside the chunk: its images were skipped
                break
        return obs, total, terminated, truncated, info


class SeedReplay(gym.Wrapper):
    """Chooses every unseeded reset's episode seed from this wrapper's own generator: a seed of
    ``pool`` with probability ``prob``, otherwise a fresh one; each chosen seed is played
    ``repeat`` times in a row. A seeded reset plays that seed once and reseeds the generator
    (TorchRL's ``set_seed`` resets with the seed, and the collector then resets again, so the
    groups that follow stay whole).

    * ``pool``: PPO collects from the seeds its imitation policy failed on as well as new ones: a
      97 % policy meets its failure states in ~3 of 100 fresh episodes, too few to learn from.
    * ``repeat``: episodes of one seed share the scene, the transfer draw and its per-step noise
      (all drawn from the seed), so they differ only by the policy's exploration noise and PPO
      can compare them (``ppo.group_size``, ``trainers.ppo.group_centered``).

    Every reset passes an explicit seed because ManiSkill reseeds its own stream from any seed
    given, so leaving the fresh ones to it would repeat the episodes that follow a replay."""

    def __init__(self, env: gym.Env, pool: list[int], prob: float, repeat: int = 1) -> None:
        super().__init__(env)
        if not 0.0 <= float(prob) <= 1.0:
            raise ValueError(f"SeedReplay prob must lie in [0, 1], got {prob}")
        if int(repeat) < 1:
            raise ValueError(f"SeedReplay repeat must be >= 1, got {repeat}")
        self.pool = [int(s) for s in pool]
        self.prob = float(prob)
        self.repeat = int(repeat)
        # seeded from the start: a collector's first reset comes before its set_seed, and that
        # episode's observation is what its first action sees, so a rerun must draw it the same
        self._rng = np.random.default_rng(0)
        self._seed: int | None = None
        self._played = 0

    def _next_seed(self) -> int:
        if self._seed is not None and self._played < self.repeat:
            return self._seed
        if self.pool and self._rng.random() < self.prob:
            return int(self._rng.choice(self.pool))
        return int(self._rng.integers(2**31))

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        if seed is not None:
            self._rng = np.random.default_rng(seed)
            self._seed, self._played = seed, self.repeat
        else:
            seed = self._next_seed()
            self._played = self._played + 1 if seed == self._seed and self._played < self.repeat else 1
            self._seed = seed
        return self.env.reset(seed=seed, options=options)


@contextlib.contextmanager
def render_skipped(env: gym.Env, skip: bool = True):
    """Inside, the s2r env under ``env`` does not render its cameras for new observations (they
    repeat the last rendered images; see ``S2RTabletopEnv.render_obs``). A no-op for other envs."""
    base = env.unwrapped
    if not skip or not hasattr(base, "render_obs"):
        yield
        return
    base.render_obs = False
    try:
        yield
    finally:
        base.render_obs = True


class S2RGymEnv(gym.Wrapper):
    """Unbatched numpy obs (docs/architecture.md); info has success, instruction, rand.

    ``terminate_on_success=False`` keeps an episode running after success (only ``fail`` ends it
    early), as ManiSkill's ``ignore_terminations``: PPO then learns to hold the goal state, which
    success_at_end measures."""

    def __init__(self, env: gym.Env, terminate_on_success: bool = True) -> None:
        super().__init__(env)
        self.terminate_on_success = terminate_on_success
        base = env.unwrapped
        self.task = base
        obs0 = unbatch(base._init_raw_obs)
        self.observation_space = space_from_obs(obs0, len(base.INSTRUCTIONS))
        self.action_space = base.single_action_space

    @property
    def instructions(self) -> tuple[str, ...]:
        return self.task.INSTRUCTIONS

    def _info(self, info: dict) -> dict:
        out = {k: _scalar(v) for k, v in info.items() if not isinstance(v, dict)}
        out["success"] = bool(out.get("success", False))
        out["instruction"] = self.task.instruction
        out["rand"] = dict(self.task.draw)
        return out

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        obs, info = self.env.reset(seed=seed, options=options)
        return unbatch(obs), self._info(info)

    def observe(self):
        """The current observation, rendered now (after steps whose render was skipped)."""
        return unbatch(self.task.get_obs())

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        info = self._info(info)
        terminated = bool(_scalar(terminated)) if self.terminate_on_success else bool(info.get("fail", False))
        return unbatch(obs), float(_scalar(reward)), terminated, bool(_scalar(truncated)), info
