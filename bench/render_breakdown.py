"""Where a camera's render time goes: ``take_picture`` of one rig camera with the whole scene, without
the robot, with the robot alone and with nothing visible (mean over N pictures after 20 warm-up ones).

    python bench/render_breakdown.py [--robot panda] [--cameras front] [--size 128] [-n 300]
    python bench/render_breakdown.py --draw-cost     # also: cost per draw call and per triangle

The difference between "nothing visible" and the rest is shading and rasterising work (per pixel
and per triangle), not a fixed per-picture cost. ``--draw-cost`` hides everything and adds probes in
front of the camera: 23 small boxes (23 draw calls, 276 triangles) and one 20,480-triangle sphere,
and checks that back faces are culled (a quad drawn with the other winding leaves the image alone).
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
    ap.add_argument("--draw-cost", action="store_true", help="also measure per-draw and per-triangle cost")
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
    if a.draw_cost:
        show(robot + rest, False)
        draw_cost(u.scene.sub_scenes[0], picture, rc, a.n)
    show(robot + rest, True)
    env.close()
    return 0


def _probe(sub, shapes: list, positions: list) -> list:
    """Entities with one render body each (``shapes[i]`` at ``positions[i]``), added to the scene."""
    import sapien

    ents = []
    for shape, pos in zip(shapes, positions):
        comp = sapien.render.RenderBodyComponent()
        comp.attach(shape)
        e = sapien.Entity()
        e.add_component(comp)
        e.set_pose(sapien.Pose(pos))
        sub.add_entity(e)
        ents.append(e)
    return ents


def _mesh(vertices, faces, normals, material):
    import numpy as np
    import sapien

    v = np.asarray(vertices, np.float32)
    return sapien.render.RenderShapeTriangleMesh(v, np.asarray(faces, np.uint32), np.asarray(normals, np.float32),
                                                 np.zeros((len(v), 2), np.float32), material)


def draw_cost(sub, picture, rc, n: int) -> None:
    import numpy as np
    import sapien
    import trimesh

    mat = sapien.render.RenderMaterial(base_color=[0.8, 0.2, 0.2, 1.0])
    base = mean_ms(picture, n)
    boxes = _probe(sub, [sapien.render.RenderShapeBox([0.012] * 3, mat) for _ in range(23)],
                   [[0.04 * (i % 5) - 0.1, 0.04 * (i // 5) - 0.1, 0.1] for i in range(23)])
    t_boxes = mean_ms(picture, n)
    for e in boxes:
        sub.remove_entity(e)
    sph = trimesh.creation.icosphere(subdivisions=5, radius=0.06)
    ball = _probe(sub, [_mesh(sph.vertices, sph.faces, sph.vertex_normals, mat)], [[0.0, 0.0, 0.1]])
    t_ball = mean_ms(picture, n)
    sub.remove_entity(ball[0])
    print(f"  probes (everything else hidden): empty {base:.2f} ms; + 23 boxes {t_boxes:.2f} ms "
          f"({(t_boxes - base) / 23 * 1000:.0f} us per draw call); + one {len(sph.faces)}-triangle sphere "
          f"{t_ball:.2f} ms ({(t_ball - base) / len(sph.faces) * 1e6:.0f} ns per triangle)")

    def colour() -> np.ndarray:
        picture()
        return rc.get_picture("Color")[..., :3].astype(np.int32)

    ref = colour()
    quad = np.array([[-0.3, -0.3, 0.3], [0.3, -0.3, 0.3], [0.3, 0.3, 0.3], [-0.3, 0.3, 0.3]])
    changed = {}
    for name, faces, nz in (("facing the camera", [[0, 1, 2], [0, 2, 3]], 1.0),
                            ("the other winding", [[2, 1, 0], [3, 2, 0]], -1.0)):
        e = _probe(sub, [_mesh(quad, faces, np.tile([0, 0, nz], (4, 1)), mat)], [[0.0, 0.0, 0.0]])[0]
        changed[name] = int((np.abs(colour() - ref).sum(-1) > 30).sum())
        sub.remove_entity(e)
    print(f"  back-face culling: a table-sized quad {changed['facing the camera']} pixels changed, with the "
          f"other winding {changed['the other winding']} (0 = culled)")


if __name__ == "__main__":
    raise SystemExit(main())
