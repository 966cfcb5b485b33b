"""PushCube: closed fingers behind the cube on the target->cube line, then push through the
cube's centre toward the target. Pushing off-centre turns the cube away (a narrow gripper
like PIPER's loses it), so the approach is aligned with the line through the cube and the target,
and the push runs slowly along that line."""
from __future__ import annotations

import numpy as np

from s2r.envs.experts import EXPERTS
from s2r.envs.experts.base import CLOSED, Phase, WaypointExpert

FINGER_CLEARANCE = 0.012  # m between the TCP and the cube face while pushing


def _unit_xy(v: np.ndarray) -> np.ndarray:
    u = np.array([v[0], v[1], 0.0])
    n = np.linalg.norm(u)
    return u / n if n > 1e-6 else np.array([1.0, 0.0, 0.0])


@EXPERTS.register("PushCube")
class PushCubeExpert(WaypointExpert):
    def push_height(self) -> float:
        return max(0.8 * self.half, 0.01)  # fingertips low on the cube, clear of the table

    def phases(self) -> list[Phase]:
        back = self.half + FINGER_CLEARANCE

        def line(s) -> np.ndarray:
            # direction of the push, fixed from the cube's pose before it is touched
            if self._line is None or self._i < 2:
                self._line = _unit_xy(s["goal_pos"] - s["cube_pos"])
            return self._line

        def behind(s, z):
            p = s["cube_pos"] - line(s) * (back + 0.01)
            return np.array([p[0], p[1], z])

        def through(s):
            # aim a little past the target; the phase ends on arrival, not at this waypoint
            p = s["goal_pos"] - line(s) * (back - self.half)
            return np.array([p[0], p[1], self.push_height()])

        def arrived(s) -> bool:
            to_goal = (s["goal_pos"] - s["cube_pos"])[:2]
            # inside 2/3 of the success radius (3 half sizes), or level with the target already
            return np.linalg.norm(to_goal) < 2 * self.half or float(to_goal @ line(s)[:2]) < 0

        stay = lambda s: s["tcp_pos"]  # noqa: E731
        self._line = None
        return [
            Phase("above", lambda s: behind(s, self.half * 2 + self.hover()), CLOSED, tol=0.01, max_steps=40),
            Phase("lower", lambda s: behind(s, self.push_height()), CLOSED, tol=0.005, max_steps=25),
            Phase("push", through, CLOSED, tol=0.0, max_steps=60, until=arrived, speed=0.01,
                  stall_ends=False),
            Phase("hold", stay, CLOSED, tol=0.0, max_steps=10**6),
        ]
