"""Low-poly tabletop scene pieces and the per-episode visual updates (no reconfigure).

Everything here is cheap to render on lavapipe: boxes (12 triangles), an 80-triangle
icosphere and a 12-sided cylinder for distractors, 64x64 procedural textures.
"""
from __future__ import annotations

import colorsys
import math
from functools import lru_cache

import numpy as np
import sapien

TEXTURE_PX = 64


def procedural_texture(kind: str, seed: int) -> np.ndarray | None:
    """A 64x64 RGBA uint8 greyscale pattern (tinted by the material's base colour)."""
    if kind == "none":
        return None
    rng = np.random.default_rng(seed)
    n = TEXTURE_PX
    yy, xx = np.mgrid[0:n, 0:n]
    if kind == "checker":
        cells = int(rng.integers(2, 9))
        g = ((xx * cells // n + yy * cells // n) % 2) * 0.45 + 0.55
    elif kind == "stripes":
        period = float(rng.uniform(4, 16))
        ang = float(rng.uniform(0, math.pi))
        g = 0.7 + 0.3 * np.sign(np.sin((xx * math.cos(ang) + yy * math.sin(ang)) * 2 * math.pi / period))
    elif kind == "noise":
        coarse = rng.random((8, 8))
        g = 0.55 + 0.45 * np.kron(coarse, np.ones((n // 8, n // 8)))
    elif kind == "grain":
        freq = float(rng.uniform(0.2, 0.6))
        g = 0.75 + 0.2 * np.sin(yy * freq + 3 * np.sin(xx * 0.05 + rng.uniform(0, 6))) + 0.05 * rng.random((n, n))
    else:
        raise ValueError(f"unknown texture kind {kind!r}")
    g = np.clip(g, 0, 1)
    rgba = np.empty((n, n, 4), np.uint8)
    rgba[..., :3] = (g[..., None] * 255).astype(np.uint8)
    rgba[..., 3] = 255
    return rgba


@lru_cache(maxsize=64)
def _pattern(kind: str, variant: int) -> np.ndarray | None:
    return procedural_texture(kind, variant)


def tinted_texture(kind: str, variant: int, rgb) -> sapien.render.RenderTexture2D | None:
    """The pattern multiplied by the colour: SAPIEN's shaders use the texture *instead of*
    base_color, so the tint is baked into a fresh 64x64 texture (a cheap upload)."""
    pat = _pattern(kind, variant)
    if pat is None:
        return None
    arr = pat.copy()
    arr[..., :3] = (pat[..., :3].astype(np.float32) * np.clip(np.asarray(rgb[:3], np.float32), 0, 1)).astype(np.uint8)
    return sapien.render.RenderTexture2D(arr, "R8G8B8A8Unorm", mipmap_levels=1, filter_mode="nearest")


def set_surface(material: sapien.render.RenderMaterial, rgb, texture: str = "none", variant: int = 0,
                roughness: float | None = None, metallic: float | None = None,
                specular: float | None = None) -> None:
    """Per-episode colour/texture/PBR update of one render material (takes effect next render)."""
    # texture first: assigning a texture after the colour loses the colour update (SAPIEN 3.0.3)
    material.base_color_texture = tinted_texture(texture, variant % 4, rgb)
    material.base_color = [float(rgb[0]), float(rgb[1]), float(rgb[2]), 1.0]
    if roughness is not None:
        material.roughness = float(roughness)
    if metallic is not None:
        material.metallic = float(metallic)
    if specular is not None:
        material.specular = float(specular)


def hsv_color(base_rgb, hue_shift: float, saturation: float, value: float) -> list[float]:
    """Keep the base colour's hue (shifted a little), set saturation/value: 'red' stays red."""
    h, _, _ = colorsys.rgb_to_hsv(*base_rgb[:3])
    return list(colorsys.hsv_to_rgb((h + hue_shift) % 1.0, saturation, value))


def kelvin_to_rgb(kelvin: float) -> np.ndarray:
    """Approximate black-body colour (normalised to max 1) for 1000-40000 K."""
    t = kelvin / 100.0
    r = 255.0 if t <= 66 else 329.698727446 * (t - 60) ** -0.1332047592
    g = 99.4708025861 * math.log(t) - 161.1195681661 if t <= 66 else 288.1221695283 * (t - 60) ** -0.0755148492
    b = 255.0 if t >= 66 else (0.0 if t <= 19 else 138.5177312231 * math.log(t - 10) - 305.0447927307)
    rgb = np.clip(np.array([r, g, b]) / 255.0, 0, 1)
    return rgb / rgb.max()


def light_direction(azimuth: float, elevation: float) -> np.ndarray:
    """Unit vector the light travels along (pointing down onto the table)."""
    ce = math.cos(elevation)
    return -np.array([ce * math.cos(azimuth), ce * math.sin(azimuth), math.sin(elevation)])


def low_poly_mesh(shape) -> tuple[np.ndarray, np.ndarray]:
    """Unit-size (half extent 1) vertices/triangles for a distractor / marker shape;
    ``("disc", r, h)`` is a flat 24-sided disc (radius r, half height h), ``("box", r, h)`` a
    flat square (half side r)."""
    import trimesh

    if isinstance(shape, tuple) and shape[0] == "disc":
        _, r, h = shape
        m = trimesh.creation.cylinder(radius=r, height=2 * h, sections=24)
    elif isinstance(shape, tuple) and shape[0] == "box":  # ("box", half side, half height)
        _, r, h = shape
        m = trimesh.creation.box(extents=(2 * r, 2 * r, 2 * h))
    elif shape == "box":
        m = trimesh.creation.box(extents=(2, 2, 2))
    elif shape == "sphere":
        m = trimesh.creation.icosphere(subdivisions=1, radius=1.0)
    elif shape == "cylinder":
        m = trimesh.creation.cylinder(radius=1.0, height=2.0, sections=12)
    else:
        raise ValueError(shape)
    return np.asarray(m.vertices, np.float32), np.asarray(m.faces, np.uint32)


def mesh_render_shape(shape: str, material: sapien.render.RenderMaterial,
                      half_size: float = 1.0) -> sapien.render.RenderShapeTriangleMesh:
    import trimesh

    v, f = low_poly_mesh(shape)
    v = v * np.float32(half_size)
    # flat shading: unshare vertices so each face has its own normal
    v = v[f.reshape(-1)]
    f = np.arange(len(v), dtype=np.uint32).reshape(-1, 3)
    n = np.repeat(trimesh.triangles.normals(v.reshape(-1, 3, 3))[0], 3, axis=0).astype(np.float32)
    uv = np.zeros((len(v), 2), np.float32)
    return sapien.render.RenderShapeTriangleMesh(v, f, n, uv, material)


def render_materials(entity: sapien.Entity) -> list[sapien.render.RenderMaterial]:
    """Every render material on an entity (primitive shapes and mesh parts)."""
    out = []
    comp = entity.find_component_by_type(sapien.render.RenderBodyComponent)
    if comp is None:
        return out
    for shape in comp.render_shapes:
        parts = getattr(shape, "parts", None)
        if parts:
            out += [p.material for p in parts]
        else:
            out.append(shape.material)
    return out
