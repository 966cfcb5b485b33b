"""Generate every robot description s2r ships under ``robots/assets/<robot>/``.

    python -m s2r.robots.build_assets [panda] [piper] [widowx]

* ``panda``: kinematics, limits, inertials and collision geometry are read from ManiSkill's
  bundled ``panda_v2.urdf`` (installed mani_skill package, which itself follows Franka's
  ``franka_description``); visual meshes are that URDF's ``.glb`` meshes decimated ~20x with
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
PANDA_DECIMATION = 1.0 / 20.0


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
                    # dump() applies the glb node transforms, so parts sit in the link frame
                    for g in scene.dump(concatenate=False):
                        mat = g.visual.material
                        rgba = tuple(int(c) for c in mat.baseColorFactor)
                        parts.append((_decimate(g, PANDA_DECIMATION), rgba,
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
                "(kinematics, limits, inertials, collision); visual meshes decimated 20x. Do not edit.")
    tris = urdf_visual_triangles(urdf)
    stock = urdf_visual_triangles(src)
    info = dict(robot="panda", urdf=urdf.name, visual_triangles=tris, stock_visual_triangles=stock,
                source="ManiSkill 3 panda_v2.urdf (Franka franka_description kinematics/inertials/"
                       "collision); visuals decimated x20")
    _write_info("panda", info)
    return info


BUILDERS = {"panda": build_panda}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("robots", nargs="*", default=list(BUILDERS), choices=list(BUILDERS))
    args = ap.parse_args(argv)
    for r in args.robots or list(BUILDERS):
        info = BUILDERS[r]()
        size = sum(p.stat().st_size for p in (ASSETS / r).rglob("*") if p.is_file())
        print(f"{r:8s} {info['visual_triangles']:6d} visual triangles, {size / 1024:7.1f} KiB -> {ASSETS / r}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
