"""PickCube: grasp the cube, carry it to the goal point, hold still there."""
from __future__ import annotations

import numpy as np

from s2r.envs.experts import EXPERTS
from s2r.envs.experts.base import CLOSED, Phase, WaypointExpert


@EXPERTS.register("PickCube")
class PickCubeExpert(WaypointExpert):
    def phases(self) -> list[Phase]:
        # lift straight up first so the cube clears the table before moving sideways
        lift = lambda s: np.array([s["tcp_pos"][0], s["tcp_pos"][1], max(s["goal_pos"][2], s["tcp_pos"][2])])  # noqa: E731
        # the TCP sits a little above the cube centre while holding it
        to_goal = lambda s: s["goal_pos"] + (s["tcp_pos"] - s["cube_pos"])  # noqa: E731
        return self.grasp_phases() + [
            Phase("lift", lift, CLOSED, tol=0.01, max_steps=15, until=lambda s: s["cube_pos"][2] > 2.5 * self.half),
            Phase("carry", to_goal, CLOSED, tol=0.004, max_steps=40),
            Phase("hold", to_goal, CLOSED, tol=0.0, max_steps=10**6),
        ]
