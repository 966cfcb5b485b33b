"""Render cost per robot: ms per 128x128 RGB frame (CPU renderer) for each s2r robot against
ManiSkill's stock Panda, in one run.

    python bench/render_robots.py [--frames 50] [--robots panda piper widowx]

Each robot stands alone in the sandbox scene (table-top plane, one camera looking at the robot,
no cube); the time is ``scene.update_render() + camera capture + get_picture("Color")``, the work
an RGB observation costs, averaged after warm-up frames. Triangles are the robot's visual meshes.
"""
from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def visual_triangles(env) -> int:
    n = 0
    for link in env.unwrapped.agent.robot.links:
        for obj in link._objs:
            entity = obj.entity
            for comp in entity.components:
                if type(comp).__name__ == "RenderBodyComponent":
                    for shape in comp.render_shapes:
                        for part in shape.parts:
                            n += len(part.get_triangles())
    return n


def time_robot(uid: str, frames: int, warmup: int = 5) -> tuple[float, int]:
    import gymnasium as gym
    import numpy as np
    import s2r.robots.sandbox  # noqa: F401

    env = gym.make("S2RRobotSandbox-v0", robot_uids=uid, obs_mode="rgb", with_cube=False,
                   render_backend="cpu", sim_backend="physx_cpu")
    env.reset(seed=0)
    u = env.unwrapped
    cam = u.scene.sensors["base_camera"]
    tris = visual_triangles(env)
    times = []
    for i in range(warmup + frames):
        t = time.perf_counter()
        u.scene.update_render()
        cam.camera.take_picture()
        rgb = cam.camera.get_picture("Color")
        times.append(time.perf_counter() - t)
    assert np.asarray(rgb).shape[-3:-1] == (128, 128)
    env.close()
    times = sorted(times[warmup:])
    return 1000.0 * float(np.median(times)), tris


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", type=int, default=50)
    ap.add_argument("--robots", nargs="*", default=None, help="s2r robot names (default: all)")
    args = ap.parse_args(argv)
    from s2r.robots import ROBOTS

    names = args.robots or ROBOTS.names()
    rows = [("panda (ManiSkill stock)", "panda")] + [(f"{n} (s2r)", ROBOTS.get(n).agent_uid) for n in names]
    results = []
    for label, uid in rows:
        ms, tris = time_robot(uid, args.frames)
        results.append((label, uid, ms, tris))
    base = results[0][2]
    print(f"128x128 RGB frame, CPU renderer, median of {args.frames} frames (VK device: "
          f"{os.environ.get('VK_ICD_FILENAMES', 'default')})")
    print(f"{'robot':26s} {'agent uid':16s} {'ms/frame':>9s} {'triangles':>10s} {'speed-up':>9s}")
    for label, uid, ms, tris in results:
        print(f"{label:26s} {uid:16s} {ms:9.2f} {tris:10d} {base / ms:8.1f}x")
    return 0


if __name__ == "__main__":
    sys.exit(main())
