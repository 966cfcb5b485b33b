"""Waypoint-following expert shared by the per-task experts."""
from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Callable

import numpy as np

from s2r.schema import VectorLayout

OPEN, CLOSED = 1.0, -1.0
STALL_STEPS, STALL_DIST = 3, 0.001  # no more than 1 mm of TCP motion in 3 steps = stalled
TIP_CLEARANCE = 0.004  # m kept between the fingertips and the table (grasping low, pushing)
_TIP_DROP: dict[str, float] = {}  # robot -> how far its fingertips reach below the TCP pointing down


def fingertip_drop(env) -> float:
    """How far the fingers reach beyond the TCP along the tool axis (TCP +z points out of the
    hand), from the finger links' collision geometry; pointing down, that is how far below the
    TCP the fingertips are, whatever pose the arm is in."""
    from mani_skill.utils.geometry.trimesh_utils import get_component_mesh

    agent = env.unwrapped.agent
    world_to_tcp = agent.tcp.pose.sp.inv().to_transformation_matrix()
    reach = 0.0
    for link in (agent.finger1_link, agent.finger2_link):
        body = link._objs[0]
        # in the body's frame, then by entity_pose (ManiSkill's to_world_frame reads the deprecated .pose)
        body_to_tcp = world_to_tcp @ body.entity_pose.to_transformation_matrix()
        mesh = get_component_mesh(body, to_world_frame=False)
        reach = max(reach, float(mesh.apply_transform(body_to_tcp).vertices[:, 2].max()))
    return reach


@dataclass
class Phase:
    """Move the TCP to ``target(state)`` with the gripper at ``grip``; the phase ends when
    the TCP is within ``tol`` (m) and at least ``min_steps`` steps were spent in it, or after
    ``max_steps`` (so a phase never blocks the episode)."""

    name: str
    target: Callable[[dict], np.ndarray]
    grip: float
    tol: float = 0.006
    min_steps: int = 0
    max_steps: int = 40
    until: Callable[[dict], bool] | None = None  # extra exit condition
    speed: float | None = None  # m per step cap for this phase (default: the expert's max_speed)
    stall_ends: bool = True     # an unreachable waypoint (joint limits) ends the phase once the
    # TCP has stopped moving, instead of idling until max_steps


class WaypointExpert(ABC):
    """Subclasses define ``phases(spec) -> list[Phase]``."""

    gain = 1.0  # fraction of the remaining error commanded per step (the PD tracks ~90% per step)
    max_speed = 0.015  # m per 20 Hz step (0.3 m/s): well inside every arm's limits, and demos
    # long enough (~40-60 steps) for chunked imitation to see each phase

    def __init__(self, robot: str) -> None:
        from s2r.robots import get_robot

        self.spec = get_robot(robot)
        self.layout: VectorLayout | None = None  # the task's privileged layout, read at reset
        self.step_bound = np.full(3, 0.02)

    # ------------------------------------------------------------------ episode
    def reset(self, env, obs: dict, info: dict) -> None:
        base = env.unwrapped
        self.layout = base.observation_layouts()["privileged"]
        self.step_bound = np.minimum(np.asarray(env.action_space.high[:3], float), self.max_speed)
        self.half = float(self.spec.cube_half_size)
        if self.spec.name not in _TIP_DROP:
            _TIP_DROP[self.spec.name] = fingertip_drop(env)
        self.tip_drop = _TIP_DROP[self.spec.name]
        self._phases = self.phases()
        self._i, self._n = 0, 0
        self._trail: list[np.ndarray] = []

    def unpack(self, obs: dict) -> dict:
        """The privileged state by field name (one-value fields as floats)."""
        v = np.asarray(obs["privileged"], float)
        self.layout.check(v.shape[-1], where="expert")
        return {name: x if x.shape[-1] > 1 else float(x[0]) for name, x in self.layout.split(v).items()}

    def done(self) -> bool:
        return self._i >= len(self._phases) - 1

    def act(self, obs: dict) -> np.ndarray:
        s = self.unpack(obs)
        self._trail = (self._trail + [s["tcp_pos"].copy()])[-STALL_STEPS - 1:]
        phase = self._advance(s)
        err = phase.target(s) - s["tcp_pos"]
        bound = self.step_bound if phase.speed is None else np.minimum(self.step_bound, phase.speed)
        delta = np.clip(self.gain * err, -bound, bound)
        return np.concatenate([delta, [phase.grip]]).astype(np.float32)

    def _stalled(self) -> bool:
        return (self._n > STALL_STEPS and len(self._trail) > STALL_STEPS
                and np.linalg.norm(self._trail[-1] - self._trail[0]) < STALL_DIST)

    def _advance(self, s: dict) -> Phase:
        while True:
            phase = self._phases[self._i]
            self._n += 1
            reached = np.linalg.norm(phase.target(s) - s["tcp_pos"]) < phase.tol
            if phase.until is not None:
                reached = reached or phase.until(s)
            if phase.stall_ends and phase.tol > 0:
                reached = reached or self._stalled()
            last = self._i == len(self._phases) - 1
            if last or not ((reached and self._n > phase.min_steps) or self._n > phase.max_steps):
                return phase
            self._i, self._n = self._i + 1, 0

    @abstractmethod
    def phases(self) -> list[Phase]:
        """The task's waypoint chain."""

    # ------------------------------------------------------------------ shared phase builders
    def hover(self) -> float:
        return max(0.06, 3 * self.half)

    def grasp_phases(self, obj: str = "cube_pos") -> list[Phase]:
        """Above the object, down around it, close."""
        h = self.hover()
        above = lambda s: s[obj] + np.array([0, 0, h])  # noqa: E731
        # a little below the object's centre, but with the fingertips above the table: PIPER's
        # reach 2 cm past its TCP, so the lower target was out of reach and the phase ended only
        # when the arm stalled, a cue from the past that imitation cannot see in one observation
        floor = self.tip_drop + TIP_CLEARANCE
        at = lambda s: s[obj] + np.array([0, 0, max(-0.25 * self.half, floor - s[obj][2])])  # noqa: E731
        return [
            Phase("approach", above, OPEN, tol=0.01, max_steps=40),
            Phase("descend", at, OPEN, tol=0.005, max_steps=25),
            Phase("close", at, CLOSED, min_steps=4, max_steps=8, tol=1.0),
        ]

    @staticmethod
    def place_phases(over: Callable[[dict, float], np.ndarray], retreat: Callable[[dict], np.ndarray],
                     carry: tuple[float, float], lower: tuple[float, float]) -> list[Phase]:
        """Carry the held object to ``over(s, clearance)``, lower it, release, back off.
        ``carry``/``lower`` are (clearance, tolerance) in metres."""
        return [
            Phase("carry", lambda s: over(s, carry[0]), CLOSED, tol=carry[1], max_steps=50),
            Phase("lower", lambda s: over(s, lower[0]), CLOSED, tol=lower[1], max_steps=20),
            Phase("release", lambda s: s["tcp_pos"], OPEN, tol=1.0, min_steps=3, max_steps=6),
            Phase("retreat", retreat, OPEN, tol=0.01, max_steps=20),
            Phase("hold", retreat, OPEN, tol=0.0, max_steps=10**6),
        ]
