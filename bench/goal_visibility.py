"""How often the robot hides PickCube's goal sphere from the stereo rig's left camera at reset.

    python bench/goal_visibility.py [-n 40] [--robot panda] [--rand L2]
                                    [--eye 0.40,0,0.40 --target 0,0,0.12]   # try another placement

For each held-out seed (1,000,000+, the evaluation seeds) the first frame is rendered twice from
the left camera: as is, and with the robot's visuals hidden; the ratio of goal-sphere pixels
(segmentation) is how much of the goal the robot leaves visible. An image-only policy cannot
locate a goal it never sees, so the share of episodes under 30 % bounds its success.
"""
from __future__ import annotations

import argparse
import types
from dataclasses import replace

import numpy as np


def _vec(s: str) -> tuple[float, float, float]:
    v = tuple(float(x) for x in s.split(","))
    if len(v) != 3:
        raise SystemExit(f"expected x,y,z, got {s!r}")
    return v  # type: ignore[return-value]


def main() -> int:
    import sapien

    from s2r.envs import make_env

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("-n", type=int, default=40)
    ap.add_argument("--robot", default="panda")
    ap.add_argument("--rand", default="L2")
    ap.add_argument("--eye", type=_vec, default=None, help="camera eye in the workspace frame (default: the rig's)")
    ap.add_argument("--target", type=_vec, default=None, help="look-at point in the workspace frame")
    ap.add_argument("--json", default=None, help="also write the visible share per seed to this file")
    a = ap.parse_args()
    env = make_env("PickCube", a.robot, "stereo", a.rand, depth_noise=False)
    u = env.unwrapped
    if a.eye or a.target:
        orig = u._camera_matrix

        def moved(self, cam, draw):
            return orig(replace(cam, eye=a.eye or cam.eye, target=a.target or cam.target), draw)

        u._camera_matrix = types.MethodType(moved, u)
    goal_id = u.goal_site.entity.per_scene_id
    robot = [b for link in u.agent.robot.links for o in link._objs
             if (b := o.entity.find_component_by_type(sapien.render.RenderBodyComponent)) is not None]
    sensor = u._sensors["left"]
    rc = sensor.camera._render_cameras[0]

    def goal_pixels() -> int:
        u.scene.update_render(update_sensors=True, update_human_render_cameras=False)
        sensor.capture()
        return int((rc.get_picture("PositionSegmentation")[..., 3] == goal_id).sum())

    visible = []
    for i in range(a.n):
        env.reset(seed=1_000_000 + i)
        seen = goal_pixels()
        for b in robot:
            b.visibility = 0.0
        full = goal_pixels()
        for b in robot:
            b.visibility = 1.0
        visible.append(seen / full if full else 0.0)
    env.close()
    v = np.asarray(visible)
    if a.json:
        import json

        with open(a.json, "w") as f:
            json.dump({str(1_000_000 + i): float(x) for i, x in enumerate(visible)}, f, indent=1)
    cam = next(c for c in u.rig.cameras if c.name == "left")
    print(f"PickCube/{a.robot}/{a.rand}, left camera eye {a.eye or cam.eye} target {a.target or cam.target}, "
          f"{a.n} seeds: goal < 30 % visible at reset in {int((v < 0.3).sum())}/{a.n} episodes "
          f"({(v < 0.3).mean():.0%}); fully hidden in {int((v == 0).sum())}; mean visible share {v.mean():.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
