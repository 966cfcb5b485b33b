"""Camera shader packs for the CPU renderer (lavapipe), by name.

* ``fast`` (s2r's own, ``envs/shaders/fast/``): one forward pass — base colour or texture,
  ambient, up to three directional lights with Lambert diffuse and a roughness/metallic/specular
  driven highlight — and no composite, shadow or image-based-lighting work. On the 2-vCPU dev
  machine it renders a 128x128 PickCube frame in ~55-65 % of ``minimal``'s time, with the same
  depth and a mean colour difference under 1/255 (``pytest tests/test_envs.py -k shader``).
* ``minimal``: SAPIEN's fastest stock pack (a lit G-buffer pass plus a composite pass).
* ``default``: SAPIEN's PBR pack (float colour, ~2x slower than ``minimal``).
"""
from __future__ import annotations

from pathlib import Path
from typing import Any

SHADERS = ("fast", "minimal", "default")
FAST_DIR = Path(__file__).resolve().parent / "fast"


def shader_config(name: str) -> Any:
    """The ManiSkill ``ShaderConfig`` of a shader pack name (``fast`` keeps minimal's outputs:
    uint8 ``Color`` and int16-millimetre ``PositionSegmentation``)."""
    from mani_skill.render.shaders import PREBUILT_SHADER_CONFIGS, ShaderConfig

    from s2r.errors import unknown_name

    if name not in SHADERS:
        raise unknown_name("shader", name, SHADERS)
    if name != "fast":
        return PREBUILT_SHADER_CONFIGS[name]
    minimal = PREBUILT_SHADER_CONFIGS["minimal"]
    return ShaderConfig(shader_pack=str(FAST_DIR), texture_names=dict(minimal.texture_names),
                        texture_transforms=dict(minimal.texture_transforms))


def prepare_picture_formats(name: str) -> None:
    """Picture formats are global in SAPIEN and ManiSkill sets them only for its own packs; set
    ``fast``'s before its cameras are created."""
    if name == "fast":
        import sapien

        sapien.render.set_picture_format("Color", "r8g8b8a8unorm")
        sapien.render.set_picture_format("PositionSegmentation", "r16g16b16a16sint")
