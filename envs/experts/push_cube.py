"""PushCube: closed fingers behind the cube, then push it along the push direction onto the target."""
from __future__ import annotations

import numpy as np

from s2r.envs.experts import EXPERTS
from s2r.envs.experts.base import CLOSED, Phase, WaypointExpert

FINGER_CLEARANCE = 0.012  # m between the TCP and the cube face while pushing


@EXPERTS.register("PushCube")
class PushCubeExpert(WaypointExpert):
    def push_height(self) -> float:
        return max(0.8 * self.half, 0.01)  # fingertips low on the cube, clear of the table

    def phases(self) -> list[Phase]:
        back = self.half + FINGER_CLEARANCE + 0.01

        def behind(s, z):
            p = s["cube_pos"] - s["push_dir"] * back
            return np.array([p[0], p[1], z])

        def through(s):
            p = s["goal_pos"] - s["push_dir"] * (self.half + FINGER_CLEARANCE)
            return np.array([p[0], p[1], self.push_height()])

        return [
            Phase("above", lambda s: behind(s, self.half * 2 + self.hover()), CLOSED, tol=0.01, max_steps=40),
            Phase("lower", lambda s: behind(s, self.push_height()), CLOSED, tol=0.005, max_steps=25),
            Phase("push", through, CLOSED, tol=0.004, max_steps=60),
            Phase("hold", through, CLOSED, tol=0.0, max_steps=10**6),
        ]
