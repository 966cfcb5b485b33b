"""s2r tasks (PickCube, PushCube, StackCube, PlaceCube) x robots x camera rigs x randomization levels.

``make_env`` returns an unbatched gymnasium env whose observation is the dict in
docs/architecture.md; ``make_torchrl_env`` (``s2r.envs.torchrl_env``) wraps it for TorchRL.
Importing this package is cheap; ManiSkill is imported on first use.
"""
from __future__ import annotations

from typing import TYPE_CHECKING, Any

from s2r.registry import Registry

# short name -> task class (registered with ManiSkill as "S2R-<name>-v1")
TASKS: Registry[Any] = Registry("task", populate="s2r.envs.all_tasks")

if TYPE_CHECKING:
    import gymnasium


def make_env(task: str, robot: str = "panda", cameras: str = "stereo", rand: str = "L0", *,
             image_size: tuple[int, int] = (128, 128), control_mode: str = "pd_ee_delta_pos",
             seed: int | None = None, transfer: Any = None, **kw: Any) -> "gymnasium.Env":
    from s2r.envs.make import make_env as _make

    return _make(task, robot, cameras, rand, image_size=image_size, control_mode=control_mode,
                 seed=seed, transfer=transfer, **kw)


def instructions(task: str) -> tuple[str, ...]:
    """The task's instruction paraphrases; ``obs["instruction_id"]`` indexes this tuple."""
    return TASKS.get(task).INSTRUCTIONS


def __getattr__(name: str):
    if name == "RIGS":
        from s2r.envs.cameras import RIGS

        return RIGS
    raise AttributeError(name)
