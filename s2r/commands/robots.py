"""``s2r robots``: the robots s2r ships, with DoF, reach, gripper stroke, triangle count and the
source of their parameters; ``s2r robots NAME`` for one robot's joints, limits and actions."""
from __future__ import annotations

import argparse
import json

ORDER = 15


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("robots", help="list the robots (DoF, reach, gripper, triangles, sources)",
                       description="List the robot descriptions s2r ships as ManiSkill agents: DoF, "
                       "published reach, gripper stroke, visual triangle count and where the "
                       "parameters come from. Give a NAME for its joints, limits and action layout.")
    p.add_argument("name", nargs="?", help="panda | piper | widowx (details for one robot)")
    p.add_argument("--json", action="store_true", help="machine-readable output")
    p.add_argument("--workspace", action="store_true",
                   help="also print the top-down reachable workspace (slow: a few seconds per robot)")
    p.set_defaults(func=run)


def _row(spec) -> dict:
    return dict(name=spec.name, agent_uid=spec.agent_uid, dof=spec.arm_dof, gripper="parallel, 2 fingers",
                reach_m=spec.reach, gripper_stroke_m=round(spec.gripper_stroke, 4),
                visual_triangles=spec.visual_triangles, cube_half_size_m=spec.cube_half_size,
                base_xyz=list(spec.base_xyz), tcp_link=spec.tcp_link, flange_link=spec.flange_link,
                param_source=spec.param_source, urdf=spec.urdf_path)


def _details(spec) -> dict:
    import xml.etree.ElementTree as ET

    from s2r.robots.common import EE_POS_STEP, EE_ROT_STEP, JOINT_STEP

    root = ET.parse(spec.urdf_path).getroot()
    joints = []
    for j in root.iter("joint"):
        if j.get("type") in ("revolute", "prismatic"):
            lim = j.find("limit")
            mimic = j.find("mimic")
            joints.append(dict(name=j.get("name"), type=j.get("type"), lower=float(lim.get("lower")),
                               upper=float(lim.get("upper")), velocity=float(lim.get("velocity")),
                               effort=float(lim.get("effort")),
                               mimic=None if mimic is None else mimic.get("joint")))
    n = spec.arm_dof
    actions = {
        "pd_joint_pos": f"{n + 1}: {n} joint targets (rad, joint limits) + gripper",
        "pd_joint_delta_pos": f"{n + 1}: {n} joint deltas (rad, +-{JOINT_STEP}) + gripper",
        "pd_ee_delta_pos": f"4: tcp dx, dy, dz (m, +-{EE_POS_STEP}, base frame) + gripper",
        "pd_ee_delta_pose": f"7: tcp dx, dy, dz (m, +-{EE_POS_STEP}) + axis-angle (rad, |r| <= {EE_ROT_STEP}) + gripper",
        "gripper": "+1 fully open, -1 closed",
    }
    return dict(_row(spec), joints=joints, actions=actions, rest_qpos=list(spec.rest_qpos),
                spawn_center_xy=list(spec.spawn_center_xy), spawn_half_extent_xy=list(spec.spawn_half_extent_xy))


def run(args: argparse.Namespace) -> int:
    from s2r.robots import ROBOTS, get_robot

    specs = [get_robot(args.name)] if args.name else [s for _, s in ROBOTS.items()]
    if args.json:
        data = [_details(s) if args.name else _row(s) for s in specs]
        print(json.dumps(data[0] if args.name else data, indent=2))
        return 0
    if args.name:
        d = _details(specs[0])
        print(f"{d['name']}  (ManiSkill agent {d['agent_uid']})")
        print(f"  urdf:     {d['urdf']}")
        print(f"  source:   {d['param_source']}")
        print(f"  reach {d['reach_m']} m, gripper stroke {d['gripper_stroke_m'] * 1000:.0f} mm, "
              f"{d['visual_triangles']} visual triangles, cube half size {d['cube_half_size_m']} m")
        print(f"  base in task world {tuple(d['base_xyz'])}, spawn box centre {tuple(d['spawn_center_xy'])} "
              f"+- {tuple(d['spawn_half_extent_xy'])}")
        print(f"  {'joint':14s} {'type':9s} {'lower':>9s} {'upper':>9s} {'vel':>7s} {'effort':>7s}")
        for j in d["joints"]:
            extra = f"  mimics {j['mimic']}" if j["mimic"] else ""
            print(f"  {j['name']:14s} {j['type']:9s} {j['lower']:9.4f} {j['upper']:9.4f} "
                  f"{j['velocity']:7.3f} {j['effort']:7.2f}{extra}")
        print("  actions (SI units per 20 Hz step, clipped to the bounds):")
        for k, v in d["actions"].items():
            print(f"    {k:19s} {v}")
    else:
        print(f"{'name':7s} {'agent uid':15s} {'DoF':>3s} {'reach m':>7s} {'stroke mm':>9s} "
              f"{'triangles':>9s}  parameters from")
        for s in specs:
            print(f"{s.name:7s} {s.agent_uid:15s} {s.arm_dof:3d} {s.reach:7.3f} {s.gripper_stroke * 1000:9.0f} "
                  f"{s.visual_triangles:9d}  {s.param_source}")
        print("DoF = arm joints; every robot adds a parallel two-finger gripper (one action, +1 open, -1 closed).")
    if args.workspace:
        from s2r.robots.workspace import report

        for s in specs:
            print(report(s.name))
    return 0
