"""The scene the doctor renders: ManiSkill's own PickCube-v1 with one 128x128 RGB camera.

Kept in its own module so the probe child process imports only what it needs.
"""
from __future__ import annotations

import time


def render_probe(width: int = 128, height: int = 128, frames: int = 5) -> dict:
    import gymnasium as gym
    import mani_skill.envs  # noqa: F401  (registers ManiSkill tasks)

    env = gym.make("PickCube-v1", obs_mode="rgb", render_backend="cpu",
                   sensor_configs=dict(width=width, height=height))
    env.reset(seed=0)
    scene = env.unwrapped.scene
    cam = next(iter(env.unwrapped._sensors.values()))
    times = []
    for _ in range(frames):
        t = time.perf_counter()
        scene.update_render()
        cam.capture()
        cam.get_obs(rgb=True, depth=False, segmentation=False, position=False)
        times.append((time.perf_counter() - t) * 1000)
    tris = count_visual_triangles(scene)
    env.close()
    times.sort()
    return {"ms_per_frame": times[len(times) // 2], "triangles": tris}


def count_visual_triangles(ms_scene) -> int:
    """Triangles of every render shape in the (first) sub-scene."""
    import sapien

    total = 0
    for entity in ms_scene.sub_scenes[0].entities:
        for comp in entity.components:
            if isinstance(comp, sapien.render.RenderBodyComponent):
                for shape in comp.render_shapes:
                    for part in getattr(shape, "parts", []):
                        total += len(part.get_triangles())
    return total
