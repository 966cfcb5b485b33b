"""PushCube: closed fingers behind the cube on the cube->target line, lowered until the fingertips
just clear the table, then a straight push along that line, each step shortened along its own
direction, until the cube is inside the target. A cube that slides off the line (or out from in
front of the fingers) gets a fresh approach: lift, move behind it on the new cube->target line,
lower, push (up to ATTEMPTS approaches; noise-free episodes need one).

Why the fingertips and not the TCP: PIPER's TCP (finger-pad centre) sits ~2 cm above its
fingertips, so a TCP height taken from the cube size (0.8 half sizes) drove its fingers into the
table; the table dragged on them and the IK traded the TCP's xy for the unreachable height. Why
the step is shortened as a vector: the base expert clips each axis on its own, so a long push
with a small sideways component started at 45 deg, the fingers left the line and pushed the cube
off-centre, and it turned and slid off the narrow fingers (PIPER lost 6 cubes in 20). Re-aiming
the push from the cube's current position every step was tried and is worse: the fingers' own
sideways motion drags the cube along by friction, which re-aims them further the same way."""
from __future__ import annotations

import numpy as np

from s2r.envs.experts import EXPERTS
from s2r.envs.experts.base import CLOSED, TIP_CLEARANCE, Phase, WaypointExpert

FINGER_CLEARANCE = 0.012  # m between the TCP and the cube face while pushing
PUSH_SPEED = 0.01         # m per step along the push
LOST_OFFSET = 0.6         # cube centre this many half sizes off the push line: re-approach
ATTEMPTS = 4              # approaches per episode


def _unit_xy(v: np.ndarray) -> np.ndarray:
    u = np.array([v[0], v[1], 0.0])
    n = np.linalg.norm(u)
    return u / n if n > 1e-6 else np.array([1.0, 0.0, 0.0])


def _capped(v: np.ndarray, speed: float) -> np.ndarray:
    """``v`` shortened to at most ``speed`` along its own direction (the base expert clips each
    axis on its own, which bends a long diagonal move toward 45 deg)."""
    n = float(np.linalg.norm(v))
    return v if n <= speed else v * (speed / n)


@EXPERTS.register("PushCube")
class PushCubeExpert(WaypointExpert):
    def clear_height(self) -> float:
        return 2 * self.half + self.tip_drop + 0.01  # fingertips 1 cm over the cube's top

    def push_height(self) -> float:
        # fingertips just above the table: the closed fingers then cover the cube's face from its
        # bottom edge up, and the push passes below the cube's centre of mass rather than above it
        return max(self.tip_drop + TIP_CLEARANCE, 0.8 * self.half, 0.01)

    def phases(self) -> list[Phase]:
        back = self.half + FINGER_CLEARANCE

        def line(s) -> np.ndarray:
            # the push direction, re-fixed from the cube's pose while the fingers are not pushing
            if self._line is None or self._phases[self._i].name != "push":
                self._line = _unit_xy(s["goal_pos"] - s["cube_pos"])
            return self._line

        def behind(s, z):
            p = s["cube_pos"] - line(s) * (back + 0.01)
            return np.array([p[0], p[1], z])

        def lift(s):
            # straight up before a new approach, so the move back cannot sweep through the cube
            return np.array([*s["tcp_pos"][:2], max(s["tcp_pos"][2], self.clear_height())])

        def push(s):
            # along the line (it runs through the target) to just past the target's centre, and
            # back onto it if the fingers are off it (the lowering ends within 5 mm of it); each
            # step is shortened along its own direction
            d = line(s)
            ahead = float((s["tcp_pos"] - s["goal_pos"])[:2] @ d[:2])  # < 0 behind the target
            remaining = max(-(back - self.half) - ahead, 0.0)
            step = s["goal_pos"] + d * (ahead + min(PUSH_SPEED, remaining)) - s["tcp_pos"]
            step[2] = self.push_height() - s["tcp_pos"][2]
            return s["tcp_pos"] + _capped(step, PUSH_SPEED)

        def arrived(s) -> bool:
            to_goal = (s["goal_pos"] - s["cube_pos"])[:2]
            # inside 2/3 of the success radius (3 half sizes), or level with the target already
            return np.linalg.norm(to_goal) < 2 * self.half or float(to_goal @ line(s)[:2]) < 0

        def lost(s) -> bool:
            # the cube slid sideways off the push line, where it turns and slips off narrow
            # fingers (measured on the cube, not the fingers, so that action noise on the fingers
            # does not trigger it), or the fingers got past it: back off and approach it afresh
            d = line(s)[:2]
            off = (s["cube_pos"] - s["goal_pos"])[:2]
            passed = float((s["cube_pos"] - s["tcp_pos"])[:2] @ d) < 0
            return abs(off[0] * d[1] - off[1] * d[0]) > LOST_OFFSET * self.half or passed

        def attempt(k: int) -> list[Phase]:
            # the first approach comes down from the ready pose; a new one from just over the cube
            above = self.half * 2 + self.hover() if k == 0 else self.clear_height()
            return [
                Phase("lift", lift, CLOSED, tol=0.005, max_steps=10, until=arrived),
                Phase("above", lambda s: behind(s, above), CLOSED, tol=0.01, max_steps=40, until=arrived),
                Phase("lower", lambda s: behind(s, self.push_height()), CLOSED, tol=0.005, max_steps=25,
                      until=arrived),
                Phase("push", push, CLOSED, tol=0.0, max_steps=60,
                      until=lambda s: arrived(s) or lost(s), stall_ends=False),
            ]

        self._line = None
        hold = Phase("hold", lambda s: s["tcp_pos"], CLOSED, tol=0.0, max_steps=10**6)
        return [p for k in range(ATTEMPTS) for p in attempt(k)] + [hold]
