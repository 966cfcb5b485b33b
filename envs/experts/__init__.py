"""Scripted experts, one per task, that work for every robot.

An expert reads privileged simulator state (the ``privileged`` observation, unpacked by the
task's ``PRIVILEGED_LAYOUT``) and drives the same ``pd_ee_delta_pos`` control the policies use:
``[dx, dy, dz, gripper]`` in metres per control step, gripper +1 open / -1 closed. It is a chain
of waypoint phases; every step moves toward the current waypoint at up to the controller's step
bound, so motions are smooth and there are no long pauses where the action would be ambiguous.

    expert = make_expert("PickCube", "panda")
    expert.reset(env, obs, info); action = expert.act(obs)
"""
from __future__ import annotations

from s2r.errors import unknown_name
from s2r.registry import Registry

EXPERTS: Registry[type] = Registry("expert", populate="s2r.envs.experts.all")


def make_expert(task: str, robot: str):
    from s2r.envs import TASKS

    TASKS.get(task)  # unknown task -> the task error, which lists the tasks
    if task not in EXPERTS:
        raise unknown_name("expert", task, EXPERTS.names())
    return EXPERTS.get(task)(robot)
