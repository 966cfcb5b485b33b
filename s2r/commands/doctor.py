from __future__ import annotations

ORDER = 90

import argparse


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("doctor", help="check versions, the Vulkan device and render speed",
                       description="Print Python/torch/ManiSkill/SAPIEN/TorchRL versions, the Vulkan "
                       "device SAPIEN picks, and the time to render one 128x128 frame. Exits 1 with "
                       "the apt command that fixes a missing or too-old Vulkan driver.")
    p.add_argument("--no-render", action="store_true", help="skip the render probe")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from s2r.doctor import doctor

    return doctor(render=not args.no_render)
