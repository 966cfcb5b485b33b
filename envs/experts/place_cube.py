"""PlaceCube: grasp the cube, carry it over the region, set it down, release, back off."""
from __future__ import annotations

import numpy as np

from s2r.envs.experts import EXPERTS
from s2r.envs.experts.base import CLOSED, OPEN, Phase, WaypointExpert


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
            Phase("carry", lambda s: over_region(s, 0.03), CLOSED, tol=0.006, max_steps=50),
            Phase("lower", lambda s: over_region(s, 0.002), CLOSED, tol=0.003, max_steps=20),
            Phase("release", lambda s: s["tcp_pos"], OPEN, tol=1.0, min_steps=3, max_steps=6),
            Phase("retreat", retreat, OPEN, tol=0.01, max_steps=20),
            Phase("hold", retreat, OPEN, tol=0.0, max_steps=10**6),
        ]
