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


def proprio_layout(n_joints: int) -> list[tuple[str, int]]:
    """Order and sizes of ``obs["proprio"]`` (``S2RTabletopEnv.proprio`` concatenates them):
    joint positions and velocities (arm + gripper joints, rad / m), the TCP position in the
    robot base frame (m), the gripper opening (sum of |finger joint|), then the task command:
    ``goal_pos``, where the task wants the object, in the robot base frame (m). The command is
    what a real arm is told, as ManiSkill's PickCube-v1 passes ``goal_pos`` in every obs mode
    (each task's ``goal_command`` says what it is; docs/envs.md)."""
    return [("joint_pos", n_joints), ("joint_vel", n_joints), ("tcp_pos", 3), ("gripper_opening", 1),
            ("goal_pos", 3)]


def proprio_layout_for(proprio_dim: int) -> list[tuple[str, int]]:
    """The layout of a proprio vector of ``proprio_dim`` values (the joint count follows)."""
    from s2r.errors import S2RError

    n, rest = divmod(proprio_dim - 7, 2)
    if n < 1 or rest:
        raise S2RError(f"A proprio vector of {proprio_dim} values does not fit s2r's layout "
                       "(2 x joints + 3 TCP + 1 opening + 3 goal); was it recorded by another version?")
    return proprio_layout(n)


def _field_offsets(layout: list[tuple[str, int]]):
    """(field, index of its first value) for each field of a flat vector with ``layout``."""
    off = 0
    for field, size in layout:
        yield field, off
        off += size


def layout_offset(layout: list[tuple[str, int]], name: str) -> int:
    """Index of field ``name``'s first value in a flat vector with ``layout``."""
    for field, off in _field_offsets(layout):
        if field == name:
            return off
    raise KeyError(f"{name!r} is not in the layout {[f for f, _ in layout]}")


def layout_field_at(layout: list[tuple[str, int]], offset: int) -> str:
    """Name of the field whose first value sits at ``offset`` (``"cube_pos"`` at 0 for PickCube)."""
    for field, off in _field_offsets(layout):
        if off == offset:
            return field
    raise KeyError(f"no field of the layout {[f for f, _ in layout]} starts at offset {offset}")


def instructions(task: str) -> tuple[str, ...]:
    """The task's instruction paraphrases; ``obs["instruction_id"]`` indexes this tuple."""
    return TASKS.get(task).INSTRUCTIONS


def __getattr__(name: str):
    if name == "RIGS":
        from s2r.envs.cameras import RIGS

        return RIGS
    raise AttributeError(name)
