"""StackCube: grasp cube A, carry it above cube B, lower, release, back off."""
from __future__ import annotations

import numpy as np

from s2r.envs.experts import EXPERTS
from s2r.envs.experts.base import CLOSED, Phase, WaypointExpert


@EXPERTS.register("StackCube")
class StackCubeExpert(WaypointExpert):
    def phases(self) -> list[Phase]:
        h = self.half
        hold = lambda s: s["tcp_pos"] - s["cubeA_pos"]  # noqa: E731  (TCP offset while holding A)

        def over_b(s, clearance):
            return s["cubeB_pos"] + np.array([0, 0, 2 * h + clearance]) + hold(s)

        lift = lambda s: np.array([s["tcp_pos"][0], s["tcp_pos"][1], s["cubeB_pos"][2] + 2 * h + 0.04])  # noqa: E731

        def retreat(s):
            return np.array([s["tcp_pos"][0], s["tcp_pos"][1], s["cubeB_pos"][2] + 3 * h + self.hover()])

        return self.grasp_phases("cubeA_pos") + [
            Phase("lift", lift, CLOSED, tol=0.01, max_steps=20),
        ] + self.place_phases(over_b, retreat, carry=(0.02, 0.005), lower=(0.003, 0.003))
