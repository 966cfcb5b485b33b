"""Where a camera's render time goes: ``take_picture`` of one rig camera with the whole scene, without
the robot, with the robot alone and with nothing visible (mean over N pictures after 20 warm-up ones).

    python bench/render_breakdown.py [--robot panda] [--cameras front] [--size 128] [-n 300]

The difference between "nothing visible" and the rest is shading and rasterising work (per pixel
and per triangle), not a fixed per-picture cost.
"""
from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")


def mean_ms(fn, n: int) -> float:
    for _ in range(20):
        fn()
    t = time.perf_counter()
    for _ in range(n):
        fn()
    return (time.perf_counter() - t) / n * 1000


def main() -> int:
    import sapien
    import torch

    from s2r.envs import make_env

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--robot", default="panda")
    ap.add_argument("--cameras", default="front")
    ap.add_argument("--rand", default="L2")
    ap.add_argument("--size", type=int, default=128)
    ap.add_argument("-n", type=int, default=300)
    a = ap.parse_args()
    torch.set_num_threads(1)
    env = make_env("PickCube", a.robot, a.cameras, a.rand, image_size=(a.size, a.size))
    env.reset(seed=0)
    u = env.unwrapped
    cam = u.rig.cameras[0]
    rc = u._sensors[cam.name].camera._render_cameras[0]
    entities = u.scene.sub_scenes[0].entities
    bodies = [(e, e.find_component_by_type(sapien.render.RenderBodyComponent)) for e in entities]
    bodies = [(e, b) for e, b in bodies if b is not None]
    robot_names = {link.name for link in u.agent.robot.get_links()}
    robot = [b for e, b in bodies if e.name in robot_names]
    rest = [b for e, b in bodies if e.name not in robot_names]

    def picture() -> None:
        u.scene.update_render(update_sensors=True, update_human_render_cameras=False)
        rc.take_picture()

    def show(bs, on: bool) -> None:
        for b in bs:
            b.visibility = 1.0 if on else 0.0

    rows = [("whole scene", True, True), ("without the robot", False, True),
            ("robot alone", True, False), ("nothing visible", False, False)]
    print(f"{a.robot} {a.cameras}/{cam.name} {a.size}x{a.size} {a.rand}: {len(robot)} robot render bodies, "
          f"{len(rest)} others")
    for label, with_robot, with_rest in rows:
        show(robot, with_robot)
        show(rest, with_rest)
        print(f"  {label:18} {mean_ms(picture, a.n):6.2f} ms per take_picture")
    show(robot + rest, True)
    env.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
