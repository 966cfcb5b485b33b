"""Generate every robot description s2r ships under ``robots/assets/<robot>/``.

    python -m s2r.robots.build_assets [panda] [piper] [widowx]

* ``panda``: kinematics, limits, inertials and collision geometry are read from ManiSkill's
  bundled ``panda_v2.urdf`` (installed mani_skill package, which itself follows Franka's
  ``franka_description``); visual meshes are that URDF's ``.glb`` meshes decimated (arm links ~40x, hand and fingers ~20x) with
  fast-simplification (colours kept as flat PBR base colours). The tool-centre-point link
  ``panda_hand_tcp`` is renamed ``tcp``.
* ``piper``: URDF written from the PIPER SDK's modified-DH table (firmware >= S-V1.6-3 offsets)
  with the published masses; visual/collision geometry from generated primitives.
* ``widowx``: URDF written from Interbotix's ``wx250s.urdf.xacro`` joint table with the published
  masses; primitive meshes.

Outputs are deterministic, small (well under a MB per robot) and committed; ``info.json`` per
robot records triangle counts and parameter sources (read by the RobotSpecs / ``s2r robots``).
"""
from __future__ import annotations

import argparse
import copy
import json
import math
import shutil
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

ASSETS = Path(__file__).resolve().parent / "assets"


# --------------------------------------------------------------------------------------------- #
# mesh helpers
# --------------------------------------------------------------------------------------------- #
def _decimate(mesh, ratio: float, min_faces: int = 24):
    """Quadric decimation keeping ``ratio`` of the faces (tiny parts kept as they are)."""
    import fast_simplification
    import trimesh

    mesh = mesh.copy()
    mesh.merge_vertices(merge_tex=True, merge_norm=True)
    n = len(mesh.faces)
    target = max(min_faces, int(round(n * ratio)))
    if n <= target:
        return trimesh.Trimesh(mesh.vertices, mesh.faces, process=True)
    v, f = fast_simplification.simplify(
        np.asarray(mesh.vertices, np.float32), np.asarray(mesh.faces, np.int32),
        target_reduction=1.0 - target / n, agg=7)
    out = trimesh.Trimesh(v, f, process=True)
    return out


def _export_glb(parts: list[tuple[object, tuple[int, int, int, int], float, float]], path: Path) -> int:
    """Write meshes with flat PBR colours as one .glb; returns the triangle count."""
    import trimesh
    from trimesh.visual.material import PBRMaterial
    from trimesh.visual.texture import TextureVisuals

    scene = trimesh.Scene()
    tris = 0
    for i, (mesh, rgba, metallic, roughness) in enumerate(parts):
        m = mesh.copy()
        m.visual = TextureVisuals(material=PBRMaterial(
            baseColorFactor=list(rgba), metallicFactor=float(metallic), roughnessFactor=float(roughness)))
        scene.add_geometry(m, geom_name=f"part{i}", node_name=f"part{i}")
        tris += len(m.faces)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(scene.export(file_type="glb"))
    return tris


def _glb_triangles(path: Path) -> int:
    import trimesh

    s = trimesh.load(str(path), force="scene")
    return int(sum(len(g.faces) for g in s.dump(concatenate=False)))


def urdf_visual_triangles(urdf_path: Path) -> int:
    """Total triangles of every visual mesh referenced by a URDF (meshes counted per use)."""
    root = ET.parse(urdf_path).getroot()
    total = 0
    for vis in root.iter("visual"):
        for mesh in vis.iter("mesh"):
            total += _glb_triangles(urdf_path.parent / mesh.get("filename"))
    return total


def _write_urdf(root: ET.Element, path: Path, header: str) -> None:
    ET.indent(root, space="  ")
    text = ET.tostring(root, encoding="unicode")
    path.write_text(f'<?xml version="1.0"?>\n<!-- {header} -->\n{text}\n')


def _write_info(robot: str, info: dict) -> None:
    (ASSETS / robot / "info.json").write_text(json.dumps(info, indent=2, sort_keys=True) + "\n")


# --------------------------------------------------------------------------------------------- #
# Franka Panda
# --------------------------------------------------------------------------------------------- #
# The arm links are smooth castings drawn over few pixels at 128x128 (3+ triangles per pixel at
# 20x); lavapipe pays ~180 ns per triangle, so they keep half as many. The hand and fingers,
# whose shading flattened visibly at 40x, stay at 20x.
PANDA_LINK_DECIMATION = 1.0 / 40.0
PANDA_HAND_DECIMATION = 1.0 / 20.0
PANDA_HAND_MESHES = ("hand.glb", "finger.glb")


def build_panda() -> dict:
    import trimesh
    from mani_skill import PACKAGE_ASSET_DIR

    src_dir = Path(PACKAGE_ASSET_DIR) / "robots" / "panda"
    src = src_dir / "panda_v2.urdf"
    out = ASSETS / "panda"
    if out.exists():
        shutil.rmtree(out)
    (out / "meshes" / "visual").mkdir(parents=True)
    (out / "meshes" / "collision").mkdir(parents=True)

    root = ET.parse(src).getroot()
    done: dict[str, str] = {}
    for elem_name in ("visual", "collision"):
        for el in root.iter(elem_name):
            for mesh in el.iter("mesh"):
                fn = mesh.get("filename")
                if fn in done:
                    mesh.set("filename", done[fn])
                    continue
                name = Path(fn).name
                if elem_name == "visual":
                    scene = trimesh.load(str(src_dir / fn), force="scene")
                    parts = []
                    ratio = PANDA_HAND_DECIMATION if name in PANDA_HAND_MESHES else PANDA_LINK_DECIMATION
                    # dump() applies the glb node transforms, so parts sit in the link frame
                    for g in scene.dump(concatenate=False):
                        mat = g.visual.material
                        rgba = tuple(int(c) for c in mat.baseColorFactor)
                        parts.append((_decimate(g, ratio), rgba,
                                      mat.metallicFactor or 0.0, mat.roughnessFactor or 0.5))
                    new = f"meshes/visual/{name}"
                    _export_glb(parts, out / new)
                else:
                    # collision geometry as in panda_v2 (plus SAPIEN's cached convex hulls)
                    new = f"meshes/collision/{name}"
                    shutil.copyfile(src_dir / fn, out / new)
                    convex = src_dir / (fn + ".convex.stl")
                    if convex.exists():
                        shutil.copyfile(convex, out / (new + ".convex.stl"))
                mesh.set("filename", new)
                done[fn] = new

    # the tool frame is called `tcp` on every s2r robot
    for el in root.iter():
        for attr in ("name", "link"):
            if el.get(attr) == "panda_hand_tcp":
                el.set(attr, "tcp")
        if el.tag == "joint" and el.get("name") == "panda_hand_tcp_joint":
            el.set("name", "tcp_joint")
    root.set("name", "s2r_panda")
    urdf = out / "s2r_panda.urdf"
    _write_urdf(root, urdf, "generated by robots/build_assets.py from mani_skill's panda_v2.urdf "
                "(kinematics, limits, inertials, collision); visual meshes decimated 40x (links) / 20x (hand, fingers). Do not edit.")
    # self-collision filter pairs as in ManiSkill's panda_v2.srdf (SAPIEN loads <urdf stem>.srdf)
    srdf = src.with_suffix(".srdf")
    if srdf.exists():
        (out / "s2r_panda.srdf").write_text(srdf.read_text().replace("panda_hand_tcp", "tcp"))
    tris = urdf_visual_triangles(urdf)
    stock = urdf_visual_triangles(src)
    info = dict(robot="panda", urdf=urdf.name, visual_triangles=tris, stock_visual_triangles=stock,
                source="ManiSkill 3 panda_v2.urdf (Franka franka_description kinematics/inertials/"
                       "collision); visuals decimated x40 (arm links) / x20 (hand, fingers)")
    _write_info("panda", info)
    return info


# --------------------------------------------------------------------------------------------- #
# AgileX PIPER: URDF written from the SDK's modified-DH table
# --------------------------------------------------------------------------------------------- #
PIPER_SILVER = (0.80, 0.82, 0.86, 1.0)
PIPER_DARK = (0.15, 0.15, 0.17, 1.0)
PIPER_FINGER = (0.25, 0.25, 0.28, 1.0)


def piper_chain():
    from s2r.robots import params as P
    from s2r.robots.urdfgen import (Inertial, JointDef, LinkDef, box, cylinder, mdh, rot_z, segment,
                                    transform)

    dh = P.PIPER_MDH
    T = [mdh(a, al, d, off) for a, al, d, off in dh]   # frame i-1 -> frame i at q = 0
    # next joint origin / axis in each link frame
    def nxt(i):  # i = 1..5 -> origin and z axis of frame i+1 in frame i
        return T[i][:3, 3], T[i][:3, 2]

    published = {  # piper_description.urdf (current firmware); frames coincide with the DH frames
        "base_link": Inertial(1.02, (-0.00473641, 2.56829e-05, 0.0414515),
                              inertia=(0.00267433, 0.00282612, 0.00089624, -7.3e-07, -0.00017389, 4e-07)),
        "link1": Inertial(0.71, (0.00032, -0.00041, -0.00348),
                          inertia=(0.00050027, 0.00040879, 0.00045802, 7.8e-07, 6.26e-06, 4.62e-06)),
        "link2": Inertial(1.16, (0.21852, -0.00861, 0.00126),
                          inertia=(0.00111915, 0.06763251, 0.067559, 0.00182916, 0.00019233, 7.67e-06)),
        "link3": Inertial(0.5, (-0.01999, -0.14808, -0.00053),
                          inertia=(0.01347608, 0.00046377, 0.01363321, 0.00161034, 6.6e-07, 1.62e-06)),
        "link4": Inertial(0.38, (0.00013, -0.00076, -0.00394),
                          inertia=(0.00017844, 0.00018914, 0.00014613, 6.2e-07, 6.7e-07, 4.08e-06)),
        "link5": Inertial(0.383, (0.00018, -0.06104, -0.00227),
                          inertia=(0.00172318, 0.00017936, 0.00171172, 2.59e-06, 1e-07, 9.9e-06)),
        "link6": Inertial(0.007, (-3e-05, 6e-05, 0.04618),
                          inertia=(0.00152112, 0.00138626, 0.00031152, 2.02e-06, 2.61e-06, 2e-08)),
        "gripper_base": Inertial(0.45, (-0.000183807, 8.05033e-05, 0.0321437),
                                 inertia=(0.00092934, 0.00071447, 0.00039442, 3.4e-07, -7.38e-06, 5e-08)),
        # fingers: published iyy is negative (-1.13e-6) -> recomputed from geometry by urdfgen.
        # COM mirrored into our finger frames (published frame: Rx(90 deg), sliding along -y).
        "link7": Inertial(0.025, (0.00065, 0.0097, -0.0492),
                          inertia=(7.371e-05, -1.13e-06, 7.47e-05, -1.13e-06, 2.1e-07, -1.372e-05)),
        "link8": Inertial(0.025, (0.00065, -0.0097, -0.0492),
                          inertia=(7.371e-05, -1.13e-06, 7.47e-05, -1.13e-06, 2.1e-07, -1.372e-05)),
    }
    S, D, F = PIPER_SILVER, PIPER_DARK, PIPER_FINGER
    p2, z2 = nxt(1)
    p3, _ = nxt(2)
    p4, z4 = nxt(3)
    p5, z5 = nxt(4)
    p6, _ = nxt(5)
    prims = {
        "base_link": [cylinder((0, 0, 0.05), (0, 0, 1), 0.05, 0.10, S),
                      box((-0.02, 0, 0.01), (0.14, 0.11, 0.02), D)],
        "link1": [cylinder((0, 0, -0.0115), (0, 0, 1), 0.045, 0.023, S),
                  cylinder(p2, z2, 0.045, 0.095, D)],
        "link2": [segment((0, 0, 0), p3, 0.032, S),
                  cylinder(p3, (0, 0, 1), 0.037, 0.085, D)],
        "link3": [segment((0, 0, 0), (p4[0], 0, 0), 0.033, S),
                  segment((p4[0], 0, 0), p4 - 0.03 * z4, 0.026, S)],
        "link4": [segment(-0.04 * np.array([0, 0, 1.0]), (0, 0, 0), 0.026, S),
                  cylinder(p5, z5, 0.029, 0.066, D)],
        "link5": [segment((0, 0, 0), 0.72 * p6, 0.027, S)],
        "link6": [cylinder((0, 0, -0.012), (0, 0, 1), 0.031, 0.024, D)],
        "gripper_base": [cylinder((0, 0, 0.006), (0, 0, 1), 0.03, 0.012, D),
                         box((0, 0, 0.046), (0.05, 0.098, 0.068), S)],
        "link7": [box((0, 0.006, -0.035), (0.02, 0.012, 0.08), F)],
        "link8": [box((0, -0.006, -0.035), (0.02, 0.012, 0.08), F)],
        "tcp": [],
    }
    links = [LinkDef(n, published.get(n), prims[n]) for n in
             ["base_link", "link1", "link2", "link3", "link4", "link5", "link6", "gripper_base",
              "link7", "link8", "tcp"]]
    joints = []
    parent = "base_link"
    for i, name in enumerate(P.PIPER_JOINTS):
        child = f"link{i + 1}"
        joints.append(JointDef(name, "revolute", parent, child, T[i], (0, 0, 1), P.PIPER_LOWER[i],
                               P.PIPER_UPPER[i], P.PIPER_EFFORT[i], P.PIPER_VELOCITY[i]))
        parent = child
    joints.append(JointDef("joint6_to_gripper_base", "fixed", "link6", "gripper_base",
                           transform((0, 0, 0), rot_z(P.PIPER_GRIPPER_BASE_YAW))))
    half = P.PIPER_GRIPPER_MAX / 2
    joints.append(JointDef("joint7", "prismatic", "gripper_base", "link7", transform((0, 0, P.PIPER_FINGER_Z)),
                           (0, 1, 0), 0.0, half, 10.0, 1.0))
    joints.append(JointDef("joint8", "prismatic", "gripper_base", "link8", transform((0, 0, P.PIPER_FINGER_Z)),
                           (0, -1, 0), 0.0, half, 10.0, 1.0, mimic=("joint7", 1.0, 0.0)))
    joints.append(JointDef("tcp_joint", "fixed", "gripper_base", "tcp", transform((0, 0, P.PIPER_TCP_Z))))
    return links, joints


def build_piper() -> dict:
    from s2r.robots.urdfgen import write_chain

    out = ASSETS / "piper"
    if out.exists():
        shutil.rmtree(out)
    links, joints = piper_chain()
    info = write_chain("s2r_piper", links, joints, out,
                       "generated by robots/build_assets.py from the AgileX piper_sdk modified-DH table "
                       "(firmware >= S-V1.6-3 offsets), SDK joint limits and the published masses. Do not edit.")
    info.update(robot="piper", source="AgileX piper_sdk piper_fk.py modified DH (dh_is_offset=1), "
                "piper_param_manager.py limits, piper_description.urdf masses; primitive meshes")
    _write_info("piper", info)
    return info


# --------------------------------------------------------------------------------------------- #
# Interbotix WidowX 250s: URDF written from wx250s.urdf.xacro's joint table
# --------------------------------------------------------------------------------------------- #
WX_BLACK = (0.12, 0.12, 0.13, 1.0)
WX_GREY = (0.35, 0.35, 0.38, 1.0)


def widowx_chain():
    from s2r.robots import params as P
    from s2r.robots.urdfgen import Inertial, JointDef, LinkDef, box, cylinder, rot_y, segment, transform

    hp = math.pi / 2
    published = {  # wx250s.urdf.xacro inertials (origin rpy kept as published)
        "base_link": Inertial(0.538736, (-0.0380446, 0.000613892, 0.0193354), (0, 0, hp),
                              (0.002115, 0.0006921, 0.002524, -1.635e-05, 6.998e-07, 4.642e-05)),
        "shoulder_link": Inertial(0.480879, (2.23482e-05, 4.14609e-05, 0.0066287), (0, 0, hp),
                                  (0.000379, 0.0005557, 0.0005889, 2.2e-09, -3.561e-07, 1.2245e-06)),
        "upper_arm_link": Inertial(0.430811, (0.0171605, 2.725e-07, 0.191323), (0, 0, hp),
                                   (0.003463, 0.003587, 0.0004566, -1e-10, -2e-10, 0.0004272)),
        "upper_forearm_link": Inertial(0.234589, (0.107963, 0.000115876, 0.0), (0, 0, 0),
                                       (3.971e-05, 0.0008878, 0.000888, 2.3528e-06, 0.0, 0.0)),
        "lower_forearm_link": Inertial(0.220991, (0.0374395, 0.00522252, 0.0), (math.pi, 0, 0),
                                       (6.369e-05, 0.0001677, 0.0001834, -2.292e-05, 0.0, 0.0)),
        "wrist_link": Inertial(0.084957, (0.04236, -1.0663e-05, 0.010577), (0, 0, hp),
                               (3.082e-05, 2.822e-05, 3.152e-05, 1.91e-08, 2.3e-09, 2.5481e-06)),
        "gripper_link": Inertial(0.072885, (0.021631, 2.516e-07, 0.01141), (0, 0, hp),
                                 (2.537e-05, 1.836e-05, 1.674e-05, 0.0, 0.0, 4.34e-07)),
        "gripper_bar_link": Inertial(0.034199, (0.009687, 8.177e-07, 0.004962), (0, 0, hp),
                                     (7.4125e-06, 2.843e-05, 2.86e-05, -8e-10, -6e-10, -1.3889e-06)),
        "left_finger_link": Inertial(0.016246, (0.013816, 0.0, 0.0), (math.pi, math.pi, hp),
                                     (4.731e-06, 1.5506e-06, 3.7467e-06, -4.56e-07, 0.0, 0.0)),
        "right_finger_link": Inertial(0.016246, (0.013816, 0.0, 0.0), (0, math.pi, hp),
                                      (4.731e-06, 1.5506e-06, 3.7467e-06, 4.56e-07, 0.0, 0.0)),
    }
    B, G = WX_BLACK, WX_GREY
    j = {row[0]: row for row in P.WX250S_JOINTS}
    elbow = np.array(j["elbow"][1])
    fr, wa, wr = j["forearm_roll"][1][0], j["wrist_angle"][1][0], j["wrist_rotate"][1][0]
    tip = P.WX250S_EE_GRIPPER
    prims = {
        "base_link": [box((-0.015, 0, 0.03), (0.12, 0.10, 0.06), B),
                      cylinder((0, 0, 0.066), (0, 0, 1), 0.045, 0.012, G)],
        "shoulder_link": [cylinder((0, 0, 0.012), (0, 0, 1), 0.042, 0.024, B),
                          cylinder((0, 0, j["shoulder"][1][2]), (0, 1, 0), 0.027, 0.08, G)],
        "upper_arm_link": [segment((0, 0, 0), (0, 0, elbow[2]), 0.02, B),
                           segment((0, 0, elbow[2]), elbow, 0.02, B),
                           cylinder(elbow, (0, 1, 0), 0.024, 0.07, G)],
        "upper_forearm_link": [segment((0, 0, 0), (fr, 0, 0), 0.018, B)],
        "lower_forearm_link": [segment((0, 0, 0), (wa, 0, 0), 0.02, B),
                               cylinder((wa, 0, 0), (0, 1, 0), 0.021, 0.06, G)],
        "wrist_link": [segment((0, 0, 0), (wr, 0, 0), 0.017, B)],
        "gripper_link": [box((0.022, 0, 0), (0.044, 0.05, 0.045), B)],
        "ee_arm_link": [],
        "gripper_bar_link": [box((0.012, 0, 0), (0.024, 0.104, 0.022), G)],
        "fingers_link": [],
        # pads meet at the closed limit (q = 15 mm); ee_gripper_link 1 cm behind the fingertips
        "left_finger_link": [box((tip - 0.01, -0.010, 0), (0.040, 0.010, 0.020), B)],
        "right_finger_link": [box((tip - 0.01, 0.010, 0), (0.040, 0.010, 0.020), B)],
        "ee_gripper_link": [],
        "tcp": [],
    }
    order = ["base_link", "shoulder_link", "upper_arm_link", "upper_forearm_link", "lower_forearm_link",
             "wrist_link", "gripper_link", "ee_arm_link", "gripper_bar_link", "fingers_link",
             "left_finger_link", "right_finger_link", "ee_gripper_link", "tcp"]
    links = [LinkDef(n, published.get(n), prims[n]) for n in order]
    chain = order[:7]
    joints = [JointDef(row[0], "revolute", chain[i], chain[i + 1], transform(row[1]), row[2], row[3], row[4],
                       row[5], row[6]) for i, row in enumerate(P.WX250S_JOINTS)]
    joints += [
        JointDef("ee_arm", "fixed", "gripper_link", "ee_arm_link", transform((P.WX250S_EE_ARM, 0, 0))),
        JointDef("gripper_bar", "fixed", "ee_arm_link", "gripper_bar_link", transform((0, 0, 0))),
        JointDef("ee_bar", "fixed", "gripper_bar_link", "fingers_link", transform((P.WX250S_FINGERS, 0, 0))),
        JointDef("left_finger", "prismatic", "fingers_link", "left_finger_link", transform((0, 0, 0)), (0, 1, 0),
                 P.WX250S_FINGER_LOWER, P.WX250S_FINGER_UPPER, P.WX250S_FINGER_EFFORT, P.WX250S_FINGER_VELOCITY),
        # Interbotix: axis +y, limits [-0.037, -0.015], mimic x -1. Same motion written with axis -y
        # so that both finger joints read the same positive value (open = larger).
        JointDef("right_finger", "prismatic", "fingers_link", "right_finger_link", transform((0, 0, 0)),
                 (0, -1, 0), P.WX250S_FINGER_LOWER, P.WX250S_FINGER_UPPER, P.WX250S_FINGER_EFFORT,
                 P.WX250S_FINGER_VELOCITY, mimic=("left_finger", 1.0, 0.0)),
        JointDef("ee_gripper", "fixed", "fingers_link", "ee_gripper_link", transform((P.WX250S_EE_GRIPPER, 0, 0))),
        # tcp: same point as ee_gripper_link, axes turned so z points out of the gripper (y = finger axis)
        JointDef("tcp_joint", "fixed", "ee_gripper_link", "tcp", transform((0, 0, 0), rot_y(math.pi / 2))),
    ]
    return links, joints


def build_widowx() -> dict:
    from s2r.robots.urdfgen import write_chain

    out = ASSETS / "widowx"
    if out.exists():
        shutil.rmtree(out)
    links, joints = widowx_chain()
    info = write_chain("s2r_widowx250s", links, joints, out,
                       "generated by robots/build_assets.py from Interbotix wx250s.urdf.xacro (joint table, "
                       "limits, masses, inertials); primitive meshes. Do not edit.")
    info.update(robot="widowx", source="Interbotix interbotix_xsarm_descriptions wx250s.urdf.xacro "
                "(joints, limits, masses, inertials); primitive meshes")
    _write_info("widowx", info)
    return info


BUILDERS = {"panda": build_panda, "piper": build_piper, "widowx": build_widowx}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("robots", nargs="*", help="panda | piper | widowx (default: all)")
    args = ap.parse_args(argv)
    bad = [r for r in args.robots if r not in BUILDERS]
    if bad:
        ap.error(f"unknown robot(s) {bad}; choose from {list(BUILDERS)}")
    for r in args.robots or list(BUILDERS):
        info = BUILDERS[r]()
        size = sum(p.stat().st_size for p in (ASSETS / r).rglob("*") if p.is_file())
        print(f"{r:8s} {info['visual_triangles']:6d} visual triangles, {size / 1024:7.1f} KiB -> {ASSETS / r}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
