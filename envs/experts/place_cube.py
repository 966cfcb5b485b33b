"""PlaceCube: grasp the cube, carry it over the region, set it down, release, back off."""
from __future__ import annotations

import numpy as np

from s2r.envs.experts import EXPERTS
from s2r.envs.experts.base import CLOSED, Phase, WaypointExpert


@EXPERTS.register("PlaceCube")
class PlaceCubeExpert(WaypointExpert):
    def phases(self) -> list[Phase]:
        h = self.half
        hold = lambda s: s["tcp_pos"] - s["cube_pos"]  # noqa: E731

        def over_region(s, clearance):
            r = s["region_pos"]
            return np.array([r[0], r[1], h + clearance]) + hold(s)

        lift = lambda s: np.array([s["tcp_pos"][0], s["tcp_pos"][1], h + 0.05])  # noqa: E731

        def retreat(s):
            return np.array([s["tcp_pos"][0], s["tcp_pos"][1], 2 * h + self.hover()])

        return self.grasp_phases() + [
            Phase("lift", lift, CLOSED, tol=0.01, max_steps=20),
        ] + self.place_phases(over_region, retreat, carry=(0.03, 0.006), lower=(0.002, 0.003))
