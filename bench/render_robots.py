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
                if type(comp).__name__ == "RenderBodyComponent" and comp.is_enabled:
                    for shape in comp.render_shapes:
                        for part in shape.parts:
                            n += len(part.get_triangles())
    return n


class Probe:
    """One robot alone in the sandbox scene with its 128x128 camera."""

    def __init__(self, uid: str, hide_robot: bool = False):
        import gymnasium as gym
        import s2r.robots.sandbox  # noqa: F401

        self.env = gym.make("S2RRobotSandbox-v0", robot_uids=uid, obs_mode="rgb", with_cube=False,
                            render_backend="cpu", sim_backend="physx_cpu")
        self.env.reset(seed=0)
        self.u = self.env.unwrapped
        if hide_robot:  # the same scene without the robot's visuals: the per-frame floor
            for link in self.u.agent.robot.links:
                for obj in link._objs:
                    for comp in obj.entity.components:
                        if type(comp).__name__ == "RenderBodyComponent":
                            comp.disable()
        self.cam = self.u.scene.sensors["base_camera"].camera
        self.triangles = visual_triangles(self.env)
        self.times: list[float] = []
        self.cpu: list[float] = []

    def frame(self, record: bool = True) -> None:
        import numpy as np

        t, c = time.perf_counter(), time.process_time()
        self.u.scene.update_render()
        self.cam.take_picture()
        rgb = self.cam.get_picture("Color")
        dt, dc = time.perf_counter() - t, time.process_time() - c
        assert np.asarray(rgb).shape[-3:-1] == (128, 128), np.asarray(rgb).shape
        if record:
            self.times.append(dt)
            self.cpu.append(dc)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", type=int, default=50)
    ap.add_argument("--robots", nargs="*", default=None, help="s2r robot names (default: all)")
    args = ap.parse_args(argv)
    from s2r.robots import ROBOTS

    names = args.robots or ROBOTS.names()
    rows = [("panda (ManiSkill stock)", "panda")] + [(f"{n} (s2r)", ROBOTS.get(n).agent_uid) for n in names]
    rows.append(("no robot (scene floor)", "floor"))
    import numpy as np

    probes = [Probe(uid) if uid != "floor" else Probe(ROBOTS.get(names[0]).agent_uid, hide_robot=True)
              for _, uid in rows]
    for p in probes:                      # warm-up
        for _ in range(10):
            p.frame(record=False)
    # interleaved, so that load from other processes hits every robot alike
    for _ in range(args.frames):
        for p in probes:
            p.frame()
    results = [(label, uid, 1000.0 * float(np.median(p.times)), 1000.0 * float(np.median(p.cpu)), p.triangles)
               for (label, uid), p in zip(rows, probes)]
    base, base_cpu = results[0][2], results[0][3]
    floor = results[-1][2]
    import sapien

    dev = sapien.render.get_device_summary().strip().splitlines()
    print(f"128x128 RGB frame (update_render + take_picture + get_picture), CPU renderer, median of "
          f"{args.frames} interleaved frames, {os.cpu_count()} CPUs")
    print("render device:", dev[0].replace("GPU: ", "") if dev else "?")
    try:
        load = " (load average %.1f)" % os.getloadavg()[0]
    except OSError:
        load = ""
    print(f"wall = elapsed ms per frame{load}; cpu = process CPU ms per frame, all renderer threads "
          "(robust to other load on the machine)")
    print("robot ms = wall ms minus the same scene without a robot: the render cost the robot adds")
    print(f"{'robot':26s} {'agent uid':16s} {'triangles':>10s} {'wall ms':>8s} {'speed-up':>9s} "
          f"{'cpu ms':>8s} {'speed-up':>9s} {'robot ms':>9s} {'speed-up':>9s}")
    for label, uid, ms, cpu, tris in results:
        if uid == "floor":
            print(f"{label:26s} {uid:16s} {tris:10d} {ms:8.2f} {'':9s} {cpu:8.2f}")
            continue
        rob = max(ms - floor, 1e-3)
        print(f"{label:26s} {uid:16s} {tris:10d} {ms:8.2f} {base / ms:8.1f}x {cpu:8.2f} {base_cpu / cpu:8.1f}x "
              f"{rob:9.2f} {(base - floor) / rob:8.1f}x")
    return 0


if __name__ == "__main__":
    sys.exit(main())
