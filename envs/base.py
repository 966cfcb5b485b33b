"""Shared tabletop task: robot placement from its RobotSpec, low-poly scene, camera rig,
per-episode randomization (levels L0-L3 + transfer noise) and the s2r observation dict.

Subclasses (one file per task) add objects (`_load_objects`), place them
(`_place_objects`), and define `evaluate`, `compute_dense_reward`, `privileged_fields` (named by
their `PRIVILEGED_LAYOUT`; `OBJECT_FIELDS` says which are objects' positions) and
`INSTRUCTIONS`. Nothing per episode calls `reconfigure`: colours, textures, PBR values,
distractors, camera poses/intrinsics and lights are updated in place.
"""
from __future__ import annotations

import math
from typing import Any, ClassVar

import cv2
import numpy as np
import sapien
import torch

from mani_skill.envs.sapien_env import BaseEnv
from mani_skill.sensors.camera import CameraConfig
from mani_skill.utils.structs.pose import Pose

from s2r import rotations
from s2r.domain_rand import get_level, sample_draw
from s2r.domain_rand.transfer import TransferConfig, TransferState, parse_transfer
from s2r.envs import TOLD_PROPRIO_FIELDS, proprio_layout
from s2r.envs import scene as S
from s2r.envs.shaders import SHADERS, prepare_picture_formats, shader_config
from s2r.envs.cameras import (RIGS, CamSpec, StructuredLightNoise, look_at_matrix, optical_to_sapien, sgbm_depth,
                              workspace_frame)
from s2r import image_fit
from s2r.envs.textures import PhotoSet, is_extra_texture, set_extra_surface
from s2r.domain_rand.robustness import get_condition
from s2r.errors import unknown_name
from s2r.robots import get_robot
from s2r.schema import VectorLayout

TABLE_HEIGHT = 0.75  # m, floor is at z = -TABLE_HEIGHT
N_LIGHTS = 3


def _rotation_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The smallest rotation taking unit vector ``a`` to unit vector ``b``."""
    axis = np.cross(a, b)
    angle = math.atan2(float(np.linalg.norm(axis)), float(np.dot(a, b)))
    n = np.linalg.norm(axis)
    return np.eye(3) if n < 1e-12 else rotations.rotvec_to_matrix(axis / n * angle)


class Marker:
    """A visual-only entity with a world position readable as a batch-1 tensor."""

    def __init__(self, entity: sapien.Entity, material: sapien.render.RenderMaterial) -> None:
        self.entity, self.material = entity, material
        self._p = torch.zeros((1, 3))

    def set_position(self, xyz) -> None:
        self._p = torch.tensor([[float(v) for v in xyz]], dtype=torch.float32)
        self.entity.set_pose(sapien.Pose(self._p[0].tolist()))

    @property
    def p(self) -> torch.Tensor:
        return self._p


class S2RTabletopEnv(BaseEnv):
    TASK: ClassVar[str] = ""
    INSTRUCTIONS: ClassVar[tuple[str, ...]] = ()
    EPISODE_STEPS: ClassVar[int] = 100
    # The task's privileged vector (``privileged`` assembles it from this layout) and which of its
    # fields are world positions [3] of objects in view (what an image policy can estimate).
    PRIVILEGED_LAYOUT: ClassVar[VectorLayout] = VectorLayout((), kind="privileged")
    OBJECT_FIELDS: ClassVar[tuple[str, ...]] = ()
    GOAL_FIELD: ClassVar[str | None] = "goal_pos"  # privileged field that goal_command duplicates
    SUPPORTED_REWARD_MODES = ("normalized_dense", "dense", "sparse", "none")
    MAX_REWARD: ClassVar[float] = 1.0

    def __init__(self, *args, robot: str = "panda", cameras: str = "front", rand: str = "L0",
                 image_size: tuple[int, int] = (128, 128), transfer: Any = None,
                 stereo_baseline: float | None = None, stereo_depth: str = "none", depth_noise: bool = True,
                 shader: str = "fast", fit_images: bool = True, condition: str | None = None,
                 backgrounds: str | None = None, **kwargs):
        self.robot_spec = get_robot(robot)
        self.proprio_layout = proprio_layout(len(self.robot_spec.rest_qpos))
        self.rig = RIGS.get(cameras)
        self.level = get_level(rand)
        # image_size: the observation's (policy's) H, W; each camera renders at its own size (the rig
        # file's width x height, else image_size) and s2r.image_fit crops/resizes it with K exact
        # unless fit_images is False (observations at the cameras' resolution: `s2r record`)
        self.image_hw = (int(image_size[0]), int(image_size[1]))
        self.camera_hw = {c.name: c.render_hw(self.image_hw) for c in self.rig.cameras}
        self.fit_images = bool(fit_images)
        self.native_intrinsics: dict[str, np.ndarray] = {}
        self.transfer_cfg: TransferConfig = parse_transfer(transfer)
        pair_baseline = self.rig.pairs[0].baseline if self.rig.pairs else 0.06
        self.stereo_baseline = float(pair_baseline if stereo_baseline is None else stereo_baseline)
        self.condition = get_condition(condition) if condition else None
        self.photos = PhotoSet(backgrounds) if backgrounds else None
        if stereo_depth not in ("none", "sgbm", "sim"):
            raise unknown_name("stereo depth mode", stereo_depth, ["none", "sgbm", "sim"])
        self.stereo_depth = stereo_depth
        if shader not in SHADERS:
            raise unknown_name("shader", shader, SHADERS)
        # "fast" (s2r's one-pass pack) and "minimal" shade with lights, base colour and a
        # roughness/metallic highlight; "default" (PBR, ~2x slower than minimal): envs/shaders
        self.shader = shader
        self._packed_depth = "PositionSegmentation" in shader_config(shader).texture_names
        self.depth_noise = StructuredLightNoise() if depth_noise else None
        origin, rot, scale = workspace_frame(self.robot_spec.base_xyz, self.robot_spec.spawn_center_xy,
                                               self.robot_spec.reach)
        self.ws_origin, self.ws_rot, self.ws_scale = origin, rot, scale
        self.draw: dict[str, Any] = {}
        self._state_cache: dict[Any, Any] = {}
        self.instruction_index = 0
        self._transfer = TransferState(self.transfer_cfg)
        # A chunk executor reads the images only where it decides: with render_obs False the next
        # observations carry the last rendered cameras (proprio, privileged and info stay fresh),
        # which saves the rig's render on the k-1 steps inside a committed chunk (render_skipped).
        self.render_obs = True
        self._last_cameras: dict[str, dict[str, torch.Tensor]] | None = None
        # begin_render submits a step's pictures right after its physics; until render_rig reads
        # them, the step computes success and its reward (kept for get_reward) on this thread
        self._render_pending = False
        self._early_reward: torch.Tensor | None = None
        self._step_action_taken = None
        kwargs.setdefault("enhanced_determinism", True)  # every reset gets a fresh episode seed
        super().__init__(*args, robot_uids=self.robot_spec.agent_uid, **kwargs)

    def set_level(self, rand: str) -> None:
        """Switch the randomization level; takes effect at the next reset (no rebuild)."""
        self.level = get_level(rand)

    def set_transfer(self, transfer: Any) -> None:
        """Switch transfer randomization groups; takes effect at the next reset."""
        self.transfer_cfg = parse_transfer(transfer)
        self._transfer = TransferState(self.transfer_cfg)

    # ------------------------------------------------------------------ geometry helpers
    @property
    def cube_half(self) -> float:
        return float(self.robot_spec.cube_half_size)

    def spawn_to_world(self, uv) -> np.ndarray:
        """Spawn-box units (-1..1) -> world xy."""
        c = np.asarray(self.robot_spec.spawn_center_xy, float)
        h = np.asarray(self.robot_spec.spawn_half_extent_xy, float)
        return c + np.asarray(uv, float) * h

    def ws_to_world(self, p) -> np.ndarray:
        return self.ws_origin + self.ws_rot @ (np.asarray(p, float) * self.ws_scale)

    # ------------------------------------------------------------------ loading
    def _load_agent(self, options: dict):
        super()._load_agent(options, sapien.Pose(p=list(self.robot_spec.base_xyz)))

    def _load_scene(self, options: dict):
        self._build_room()
        self._load_objects()
        self._object_materials = [(a, S.render_materials(a._objs[0]), rgb) for a, rgb in self._colored_objects()]
        self._build_distractors()
        self._joint_drive0 = [(j, float(j._objs[0].stiffness), float(j._objs[0].damping),
                               float(j._objs[0].force_limit)) for j in self.agent.robot.active_joints]

    def _build_room(self) -> None:
        base = np.asarray(self.robot_spec.base_xyz, float)
        c = self.ws_origin
        x0, x1 = min(base[0], c[0]) - 0.35, max(base[0], c[0]) + 0.45 * max(self.ws_scale, 0.6) + 0.25
        hy = 0.7
        self.table = self._static_box("table", [(x1 - x0) / 2, hy, 0.02], [(x0 + x1) / 2, c[1], -0.02], collision=True)
        self.floor = self._static_box("floor", [3.0, 3.0, 0.01], [c[0], c[1], -TABLE_HEIGHT - 0.01], collision=False)
        # background walls behind the robot and on the far side (what front and side cameras see)
        back = self.ws_to_world((-1.6, 0.0, 0.0))
        side = self.ws_to_world((0.0, 1.6, 0.0))
        yaw = rotations.matrix_to_yaw(self.ws_rot)
        self.wall_back = self._static_box("wall_back", [0.02, 2.5, 1.2], [back[0], back[1], 0.2], collision=False, yaw=yaw)
        self.wall_side = self._static_box("wall_side", [2.5, 0.02, 1.2], [side[0], side[1], 0.2], collision=False, yaw=yaw)
        self._surfaces = {
            "table": S.render_materials(self.table._objs[0]),
            "floor": S.render_materials(self.floor._objs[0]),
            "background": S.render_materials(self.wall_back._objs[0]) + S.render_materials(self.wall_side._objs[0]),
        }

    def _static_box(self, name: str, half, pos, collision: bool, yaw: float = 0.0):
        b = self.scene.create_actor_builder()
        mat = sapien.render.RenderMaterial(base_color=[0.6, 0.6, 0.6, 1.0], roughness=0.7)
        b.add_box_visual(half_size=half, material=mat)
        if collision:
            b.add_box_collision(half_size=half)
        q = rotations.yaw_to_quat_wxyz(yaw)
        b.initial_pose = sapien.Pose(p=list(map(float, pos)), q=q)
        return b.build_static(name=name) if collision else b.build_kinematic(name=name)

    def build_cube(self, name: str, half: float, rgb, body: str = "dynamic"):
        b = self.scene.create_actor_builder()
        mat = sapien.render.RenderMaterial(base_color=[*rgb, 1.0], roughness=0.6)
        b.add_box_visual(half_size=[half] * 3, material=mat)
        if body == "dynamic":
            b.add_box_collision(half_size=[half] * 3)
        b.initial_pose = sapien.Pose(p=[0.0, 0.0, half])
        return b.build(name=name) if body == "dynamic" else b.build_kinematic(name=name)

    def build_marker(self, name: str, shape: str, half_size, rgb) -> "Marker":
        """Visual-only low-poly marker (goal point / target disc / region), not a physics body."""
        mat = sapien.render.RenderMaterial(base_color=[*rgb, 1.0], roughness=0.9)
        comp = sapien.render.RenderBodyComponent()
        comp.attach(S.mesh_render_shape(shape, mat, half_size))
        ent = sapien.Entity()
        ent.name = name
        ent.add_component(comp)
        self.scene.sub_scenes[0].add_entity(ent)
        return Marker(ent, mat)

    def _build_distractors(self) -> None:
        """Distractors are visual-only entities (no physics, no reconfigure): each episode
        removes the previous ones and adds the drawn low-poly meshes at the drawn size."""
        self._distractors: list[sapien.Entity] = []

    def _set_distractors(self, draw: dict) -> None:
        sub = self.scene.sub_scenes[0]
        for ent in self._distractors:
            sub.remove_entity(ent)
        self._distractors = []
        hext = max(self.robot_spec.spawn_half_extent_xy)
        for i in range(int(draw["distractors.count"])):
            shape, size = draw["distractors.shape"][i], float(draw["distractors.size"][i])
            ang, rad = draw["distractors.polar"][i]
            xy = np.asarray(self.robot_spec.spawn_center_xy) + rad * hext * np.array([math.cos(ang), math.sin(ang)])
            mat = sapien.render.RenderMaterial(base_color=[*draw["distractors.rgb"][i], 1.0], roughness=0.6)
            comp = sapien.render.RenderBodyComponent()
            comp.attach(S.mesh_render_shape(shape, mat, size))
            ent = sapien.Entity()
            ent.name = f"distractor_{i}_{shape}"
            ent.add_component(comp)
            ent.set_pose(sapien.Pose([float(xy[0]), float(xy[1]), size], rotations.yaw_to_quat_wxyz(ang)))
            sub.add_entity(ent)
            self._distractors.append(ent)

    def _load_lighting(self, options: dict):
        sub = self.scene.sub_scenes[0]
        self._lights = []
        for i in range(N_LIGHTS):
            ent = sapien.Entity()
            ent.name = f"s2r_light_{i}"
            light = sapien.render.RenderDirectionalLightComponent()
            light.shadow = False  # shadow maps cost ~5 ms per light per frame on lavapipe
            ent.add_component(light)
            light.color = [0.0, 0.0, 0.0]
            sub.add_entity(ent)
            self._lights.append(light)
        sub.render_system.ambient_light = [0.3, 0.3, 0.3]

    # ------------------------------------------------------------------ cameras
    @property
    def _default_sensor_configs(self):
        prepare_picture_formats(self.shader)
        out = []
        for cam in self.rig.cameras:
            h, w = self.camera_hw[cam.name]
            fovy = 2.0 * math.atan((h / 2.0) / cam.intrinsic(h, w)[1, 1])
            pose = sapien.Pose(self._camera_matrix(cam, {}))
            out.append(CameraConfig(cam.name, pose, w, h, fovy, 0.01, 10.0,
                                    mount=self._mount_link(cam), shader_config=shader_config(self.shader)))
        return out

    def _mount_link(self, cam: CamSpec):
        """The robot link a link-mounted camera rides on (None: static)."""
        if cam.static:
            return None
        if cam.link == "tcp":
            return self.agent.tcp
        links = self.agent.robot.links_map
        if cam.link not in links:
            raise unknown_name(f"robot link for camera {cam.name!r} (rig {self.rig.name})", cam.link, links)
        return links[cam.link]

    @property
    def _default_human_render_camera_configs(self):
        front = next(c for c in RIGS.get("front").cameras)
        return CameraConfig("render_camera", sapien.Pose(self._camera_matrix(front, {})), 256, 256,
                            math.radians(front.fovy_deg), 0.01, 10.0, shader_config=shader_config(self.shader))

    def _camera_matrix(self, cam: CamSpec, draw: dict) -> np.ndarray:
        """SAPIEN camera pose (x forward, y left, z up) in its parent: the world for static
        cameras, the link for link mounts; with the episode's L2 camera draw applied."""
        if cam.stereo_of is not None:
            m = self._camera_matrix(self.rig.camera(cam.stereo_of), draw)
            # OpenCV +x (image right) is SAPIEN -y (camera left axis)
            m[:3, 3] -= m[:3, 1] * self.stereo_baseline
            return m
        if not cam.static:
            return self._link_matrix(cam, draw)
        eye_off = np.asarray(draw.get("camera.eye_offset", (0, 0, 0)))
        target_off = np.asarray(draw.get("camera.target_offset", (0, 0, 0)))
        roll = float(draw.get("camera.roll", 0.0))
        if cam.look_at is not None:
            to_world = self.ws_to_world if cam.look_at_frame == "workspace" else self.base_to_world
            eye = to_world(cam.look_at[0]) + eye_off
            target = to_world(cam.look_at[1]) + target_off
            return look_at_matrix(eye, target, roll=roll, up=cam.up)
        m = optical_to_sapien(self._world_base() @ np.asarray(cam.pose, float).reshape(4, 4))
        return self._perturb_pose(m, eye_off, target_off, roll)

    def _link_matrix(self, cam: CamSpec, draw: dict) -> np.ndarray:
        offset = np.asarray(draw.get("wrist.offset", (0, 0, 0)), float)
        tilt = float(draw.get("wrist.tilt", 0.0))
        if cam.look_at is not None:
            eye = np.asarray(cam.look_at[0], float) + offset
            target = np.asarray(cam.look_at[1], float) + np.array([math.sin(tilt) * 0.1, 0.0, 0.0])
            up = np.array([-1.0, 0.0, 0.0]) if cam.up is None else np.asarray(cam.up, float)
            return look_at_matrix(eye, target, up=up)
        m = optical_to_sapien(np.asarray(cam.pose, float).reshape(4, 4))
        m[:3, 3] += offset
        m[:3, :3] = m[:3, :3] @ rotations.rot_y(tilt)  # pitch about the camera's left axis
        return m

    def _world_base(self) -> np.ndarray:
        t = np.eye(4)
        t[:3, 3] = self.robot_spec.base_xyz  # the base is placed unrotated (_reset_robot)
        return t

    def base_to_world(self, p) -> np.ndarray:
        return np.asarray(self.robot_spec.base_xyz, float) + np.asarray(p, float)

    def _perturb_pose(self, m: np.ndarray, eye_off: np.ndarray, target_off: np.ndarray, roll: float) -> np.ndarray:
        """A posed camera moved as the look-at draw moves a look-at camera: its eye by
        ``eye_off``, the point it looks at (on its axis, at the workspace origin's distance) by
        ``target_off``, then rolled; the nominal pose when all are zero."""
        if not (np.any(eye_off) or np.any(target_off) or roll):
            return m
        eye, fwd = m[:3, 3], m[:3, 0]
        target = eye + fwd * float(np.dot(self.ws_origin - eye, fwd))
        new_fwd = target + target_off - eye - eye_off
        new_fwd /= np.linalg.norm(new_fwd)
        out = np.eye(4)
        out[:3, :3] = _rotation_between(fwd, new_fwd) @ m[:3, :3] @ rotations.rot_x(roll)
        out[:3, 3] = eye + eye_off
        return out

    def _apply_camera_draw(self, draw: dict) -> None:
        fov_scale = float(draw.get("camera.fov_scale", 1.0))
        for cam in self.rig.cameras:
            h, w = self.camera_hw[cam.name]
            pp = np.asarray(draw.get("camera.principal_offset", (0.0, 0.0))) * (w / 128.0)
            rc = self._sensors[cam.name].camera
            rc.set_local_pose(sapien.Pose(self._camera_matrix(cam, draw)))
            k = cam.intrinsic(h, w)
            s = fov_scale if cam.static else 1.0
            off = pp if cam.static else np.zeros(2)
            rc.set_focal_lengths(float(k[0, 0] * s), float(k[1, 1] * s))
            rc.set_principal_point(float(k[0, 2] + off[0]), float(k[1, 2] + off[1]))

    # ------------------------------------------------------------------ episodes
    def _initialize_episode(self, env_idx: torch.Tensor, options: dict):
        self._state_cache.clear()
        self._last_cameras = None  # an episode's first observation is always rendered
        self._render_pending = False
        self._early_reward = None
        seed = int(self._episode_seed[0])
        draw = sample_draw(self.level, seed)
        self._transfer.begin_episode(draw, seed)
        if self.photos is not None and "table.texture" in self.level.ranges:  # L1+: the user's photos
            self.photos.assign(draw, seed)
        if self.condition is not None:  # a robustness condition (domain_rand/robustness.py)
            self.condition.apply(draw, seed)
        self.draw = draw
        self.instruction_index = int(draw["instruction"]) % len(self.INSTRUCTIONS)
        self._noise_rng = np.random.default_rng([seed & 0xFFFFFFFF, 17])
        self._reset_robot(draw)
        self._place_objects(draw)
        self._apply_visual_draw(draw)
        self._apply_camera_draw(draw)
        self._apply_lights(draw)
        self._apply_physics(draw)
        self._state_cache.clear()  # objects moved

    def _reset_robot(self, draw: dict) -> None:
        qpos = np.asarray(self.robot_spec.rest_qpos, float).copy()
        dof = self.robot_spec.arm_dof
        qpos[:dof] += np.asarray(draw["robot.qpos_noise"][:dof])
        robot = self.agent.robot
        robot.set_qpos(torch.tensor(qpos, dtype=torch.float32)[None])
        robot.set_qvel(torch.zeros((1, len(qpos))))
        robot.set_pose(sapien.Pose(p=list(self.robot_spec.base_xyz)))

    def _apply_visual_draw(self, draw: dict) -> None:
        rough, metal, spec = draw["material.roughness"], draw["material.metallic"], draw["material.specular"]
        seed = int(draw["seed"])
        for i, name in enumerate(("table", "floor", "background")):
            tex = draw[f"{name}.texture"]
            for m in self._surfaces[name]:
                if is_extra_texture(tex):
                    set_extra_surface(m, tex, draw[f"{name}.rgb"], seed + i, self.photos, rough, metal, spec)
                else:
                    S.set_surface(m, draw[f"{name}.rgb"], tex, seed + i, rough, metal, spec)
        for _, mats, base in self._object_materials:
            rgb = S.hsv_color(base, draw["object.hue_shift"], draw["object.saturation"], draw["object.value"])
            for m in mats:
                S.set_surface(m, rgb, "none", 0, rough, metal, spec)
        self._set_distractors(draw)

    def _apply_lights(self, draw: dict) -> None:
        n = int(draw["light.count"])
        for i, light in enumerate(self._lights):
            if i >= n:
                light.color = [0.0, 0.0, 0.0]
                continue
            d = S.light_direction(draw["light.azimuth"][i], draw["light.elevation"][i])
            light.color = (S.kelvin_to_rgb(draw["light.temperature"][i]) * draw["light.intensity"][i]).tolist()
            light.entity.set_pose(sapien.Pose([0, 0, 1.0], sapien.math.shortest_rotation([1, 0, 0], d)))
        a = float(draw["light.ambient"])
        self.scene.sub_scenes[0].render_system.ambient_light = [a, a, a]

    def _apply_physics(self, draw: dict) -> None:
        cfg = self.transfer_cfg
        for a in self._physics_objects():
            body = a._objs[0].find_component_by_type(sapien.physx.PhysxRigidDynamicComponent)
            if body is None:
                continue
            if not hasattr(a, "_s2r_mass0"):
                a._s2r_mass0 = float(body.mass)
            body.mass = a._s2r_mass0 * float(draw.get("transfer.mass_scale", 1.0))
            mu = float(draw.get("transfer.friction", 0.3 if cfg.physics else -1))
            if mu > 0:
                mat = sapien.physx.PhysxMaterial(mu, mu, 0.0)
                for shape in body.collision_shapes:
                    shape.physical_material = mat
        ks, kd = float(draw.get("transfer.stiffness_scale", 1.0)), float(draw.get("transfer.damping_scale", 1.0))
        for j, k0, d0, f0 in self._joint_drive0:
            j.set_drive_properties(k0 * ks, d0 * kd, f0)

    # ------------------------------------------------------------------ task hooks
    def _load_objects(self) -> None:
        raise NotImplementedError

    def _place_objects(self, draw: dict) -> None:
        raise NotImplementedError

    def _colored_objects(self) -> list[tuple[Any, tuple[float, float, float]]]:
        """(actor, nominal rgb) whose colour L1 jitters."""
        return []

    def _physics_objects(self) -> list[Any]:
        return []

    def is_grasping(self, obj) -> torch.Tensor:
        """The agent's grasp test, false on an episode's reset observation. Why: the test reads the
        contact forces of the last physics step, which at reset belong to the previous episode, so
        an episode would otherwise start "grasped" or not depending on what the env played before
        (and the same seed would record differently on a fresh env and on a used one)."""
        return self.agent.is_grasping(obj) & (self.elapsed_steps > 0)

    def privileged(self, info: dict) -> torch.Tensor:
        """Simulator state for experts / critic: ``PRIVILEGED_LAYOUT.join(privileged_fields(info))``."""
        return self.PRIVILEGED_LAYOUT.join(self.privileged_fields(info))

    def privileged_fields(self, info: dict) -> dict[str, torch.Tensor]:
        """Each field of PRIVILEGED_LAYOUT by name, [1, size] (docs/envs.md)."""
        raise NotImplementedError

    def observation_layouts(self) -> dict[str, VectorLayout]:
        """Layouts of the flat vectors in the observation: ``{"proprio": ..., "privileged": ...}``
        (the same as ``s2r.envs.observation_layouts(task, robot)``); datasets, sidecars and
        policies save them and find fields by name."""
        return {"proprio": self.proprio_layout, "privileged": self.PRIVILEGED_LAYOUT}

    @property
    def privileged_layout(self) -> VectorLayout:
        return self.PRIVILEGED_LAYOUT

    def goal_command(self) -> torch.Tensor:
        """World position [1, 3] the task wants its object at (the task command in proprio):
        the goal marker's centre. ``GOAL_FIELD`` names the privileged field it duplicates, whose
        object point a policy then need not estimate from images."""
        return self.goal_site.p

    @property
    def instruction(self) -> str:
        return self.INSTRUCTIONS[self.instruction_index]

    def compute_normalized_dense_reward(self, obs: Any, action: torch.Tensor, info: dict):
        return self.compute_dense_reward(obs=obs, action=action, info=info) / self.MAX_REWARD

    def arm_qvel(self) -> torch.Tensor:
        qvel = self._state_cache.get("arm_qvel")
        if qvel is None:  # read by both success (static) and reward; cached like pose_of
            qvel = self._state_cache["arm_qvel"] = self.agent.robot.get_qvel()[..., : self.robot_spec.arm_dof]
        return qvel

    def place_actor(self, actor, xy, z: float, yaw: float = 0.0) -> None:
        q = rotations.yaw_to_quat_wxyz(yaw)
        actor.set_pose(Pose.create_from_pq(torch.tensor([[float(xy[0]), float(xy[1]), float(z)]]), torch.tensor([q])))
        if hasattr(actor, "set_linear_velocity") and actor.px_body_type == "dynamic":
            actor.set_linear_velocity(torch.zeros((1, 3)))
            actor.set_angular_velocity(torch.zeros((1, 3)))

    # ------------------------------------------------------------------ stepping / obs
    def step(self, action):
        action = self._transfer.action(action, self.single_action_space)
        self._state_cache.clear()  # the step moves everything
        return super().step(action)

    def pose_of(self, obj) -> Pose:
        """``obj.pose`` (an actor, or a link such as ``self.agent.tcp``), read once per control
        step: success, reward and the privileged observation read the same few poses, and every
        ManiSkill ``.pose`` read builds a new batched Pose (several torch ops). Valid until the
        next ``step`` or episode reset; code that teleports objects in between must not rely on it."""
        key = id(obj)
        pose = self._state_cache.get(key)
        if pose is None:
            pose = self._state_cache[key] = obj.pose
        return pose

    def proprio_fields(self) -> dict[str, torch.Tensor]:
        """Each field of ``proprio_layout`` by name, [1, size], before sensor noise."""
        qpos = self.agent.robot.get_qpos()
        # single CPU env: sapien.Pose arithmetic is C++, ManiSkill's batched Pose is many torch ops;
        # the entity poses are what robot.pose / tcp.pose wrap
        base_pose = self.agent.robot.root._objs[0].entity_pose
        n_grip = qpos.shape[1] - self.robot_spec.arm_dof
        goal = self.goal_command()[0].cpu().numpy().astype(np.float64)
        return {
            "joint_pos": qpos, "joint_vel": self.agent.robot.get_qvel(),
            "tcp_pos": torch.from_numpy((base_pose.inv() * self.agent.tcp._objs[0].entity_pose).p)[None],
            "gripper_opening": qpos[:, -n_grip:].abs().sum(dim=1, keepdim=True) if n_grip else torch.zeros((1, 1)),
            "goal_pos": torch.from_numpy((base_pose.inv() * sapien.Pose(goal)).p)[None],
        }

    def proprio(self) -> torch.Tensor:
        """``obs["proprio"]``: ``proprio_layout`` assembled from ``proprio_fields``; the sensed fields
        get the sensor transfer noise, the told ones (TOLD_PROPRIO_FIELDS, the task command) none."""
        lay = self.proprio_layout
        values = {k: v.float() for k, v in self.proprio_fields().items()}
        sensed = lay.subset(n for n in lay.names if n not in TOLD_PROPRIO_FIELDS)
        noisy = self._transfer.proprio(sensed.join({n: values[n] for n in sensed.names}))
        values.update(sensed.split(noisy))
        return lay.join(values)

    def action_latency(self) -> torch.Tensor:
        """[1, 1] control steps between an action and its execution in this episode (the
        actuation group's ``transfer.action_latency``; 0 without it). Told, like the goal: on a
        real arm it is measured once on the bench and given to the policy (``s2r export --latency``)."""
        return torch.tensor([[float(self._transfer.values.get("transfer.action_latency", 0))]])

    def _common_obs(self, info: dict) -> dict:
        return dict(proprio=self.proprio(), privileged=self.privileged(info).float(),
                    action_latency=self.action_latency(),
                    instruction_id=torch.tensor([self.instruction_index], dtype=torch.int64))

    def _get_obs_state_dict(self, info: dict):
        return self._common_obs(info)

    def _get_obs_with_sensor_data(self, info: dict, apply_texture_transforms: bool = True) -> dict:
        obs = self._common_obs(info)
        if self.render_obs or self._last_cameras is None:
            self._last_cameras = self.render_rig()
        obs["cameras"] = self._last_cameras
        return obs

    def _sim_depth(self, rc) -> np.ndarray:
        """Simulator depth in metres: minimal / fast pack int16 millimetres, default float metres."""
        if self._packed_depth:
            return -rc.get_picture("PositionSegmentation")[..., 2].astype(np.float32) / 1000.0
        return -rc.get_picture("Position")[..., 2].astype(np.float32)

    def _step_action(self, action):
        action = super()._step_action(action)
        if self.render_obs and self._obs_mode not in ("state", "state_dict", "none"):
            self.begin_render()  # drawn while ManiSkill's step evaluates success (get_info)
            self._step_action_taken = action
        return action

    def get_info(self) -> dict:
        info = super().get_info()
        if self._render_pending:  # the step's pictures are being drawn: its reward (which reads the
            # state and info, not the observation) is computed meanwhile and returned by get_reward
            self._early_reward = super().get_reward(obs=None, action=self._step_action_taken, info=info)
        return info

    def get_reward(self, obs: Any, action: torch.Tensor, info: dict):
        early, self._early_reward = self._early_reward, None
        return early if early is not None else super().get_reward(obs=obs, action=action, info=info)

    def begin_render(self) -> None:
        """Submit the rig's pictures without waiting for them: lavapipe draws on its own threads
        while this thread goes on, and ``render_rig`` collects them (every camera is submitted
        before any is read, so a stereo pair or multi-view rig is drawn back to back)."""
        for obj in self._hidden_objects:
            obj.hide_visual()
        self.scene.update_render(update_sensors=True, update_human_render_cameras=False)
        for cam in self.rig.cameras:
            self._sensors[cam.name].capture()
        self._render_pending = True

    def render_rig(self) -> dict[str, dict[str, torch.Tensor]]:
        """Render only the rig's cameras (or collect the pictures ``begin_render`` submitted) and
        build rgb / depth (m) / intrinsic / extrinsic."""
        if not self._render_pending:
            self.begin_render()
        self._render_pending = False
        out: dict[str, dict[str, torch.Tensor]] = {}
        stereo_left = self.rig.pairs[0].left if self.rig.pairs else None
        for cam in self.rig.cameras:
            rc = self._sensors[cam.name].camera._render_cameras[0]
            want_depth = cam.depth or (cam.name == stereo_left and self.stereo_depth == "sim")
            rgba = rc.get_picture("Color")
            if rgba.dtype != np.uint8:  # default shader: float colour in [0, 1]
                rgba = (np.clip(rgba, 0, 1) * 255).astype(np.uint8)
            # OpenCV drops alpha in ~3 us; a numpy copy of the strided [..., :3] view takes ~95 us
            rgb = cv2.cvtColor(rgba, cv2.COLOR_RGBA2RGB)
            rgb = self._transfer.image(rgb)
            entry: dict[str, Any] = {"rgb": rgb}
            if want_depth:
                depth = self._sim_depth(rc)
                if cam.depth and self.depth_noise is not None and cam.depth_model == "structured_light":
                    depth = self.depth_noise.apply(depth, float(rc.get_intrinsic_matrix()[0, 0]), self._noise_rng)
                entry["depth"] = depth[..., None]
            k = rc.get_intrinsic_matrix().astype(np.float32)
            ext = np.eye(4, dtype=np.float32)
            ext[:3, :] = rc.get_extrinsic_matrix()
            entry["intrinsic"], entry["extrinsic"] = k, ext
            out[cam.name] = entry
        if self.rig.stereo and self.stereo_depth == "sgbm":
            pair = self.rig.pairs[0]
            k = out[pair.left]["intrinsic"]
            d = sgbm_depth(out[pair.left]["rgb"], out[pair.right]["rgb"], float(k[0, 0]), self.stereo_baseline)
            out[pair.left]["depth"] = d[..., None]
        for obj in self._hidden_objects:
            obj.show_visual()
        self.native_intrinsics = {n: e["intrinsic"].copy() for n, e in out.items()}
        if self.transfer_cfg.calibration:
            self._tell_calibration(out)
        if self.fit_images:
            for entry in out.values():
                self._fit_entry(entry)
        return {n: {k: torch.from_numpy(np.ascontiguousarray(v))[None] for k, v in e.items()} for n, e in out.items()}

    def _tell_calibration(self, out: dict[str, dict[str, Any]]) -> None:
        """The calibration group: the told intrinsic/extrinsic get the episode's error (cameras unmoved)."""
        from s2r.domain_rand.calibration import calibration_errors, told_camera

        errors = calibration_errors(self.draw, self.rig.rigid_groups(), int(self.draw.get("seed", 0)))
        true_ext = {n: e["extrinsic"] for n, e in out.items()}
        for name, entry in out.items():
            ref, err = errors[name]
            entry["intrinsic"], entry["extrinsic"] = told_camera(entry["intrinsic"], true_ext[name], true_ext[ref], err,
                                                                 self.camera_hw[name][1])

    def _fit_entry(self, entry: dict[str, Any]) -> None:
        """One camera's rgb / depth / K from its render size to the observation's (s2r.image_fit)."""
        src = entry["rgb"].shape[:2]
        if tuple(src) == self.image_hw:
            return
        entry["rgb"] = image_fit.fit_rgb_numpy(entry["rgb"], self.image_hw)
        if "depth" in entry:
            entry["depth"] = image_fit.fit_depth_numpy(entry["depth"][..., 0], self.image_hw)[..., None]
        a = image_fit.fit_matrix(src, self.image_hw)
        entry["intrinsic"] = (a @ entry["intrinsic"].astype(np.float64)).astype(np.float32)
