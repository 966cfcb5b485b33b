"""``s2r export RUN``: rebuild the trained policy from a run directory, read the env interface
(cameras, calibration, joints, bounds, instructions) from one env reset, export everything."""
from __future__ import annotations

from pathlib import Path
from typing import Any, Callable

import torch
import torch.nn as nn

from s2r.errors import S2RError
from s2r.export.deploy import DeploySpec


def spec_from_interface(iface: dict[str, Any], policy_cfg: dict[str, Any], n_execute: int) -> DeploySpec:
    chunk = int(policy_cfg.get("chunk", 1))
    if not 1 <= n_execute <= chunk:
        raise S2RError(f"n_execute must be between 1 and the policy's chunk ({chunk}), got {n_execute}.")
    pol_cams = list(policy_cfg.get("cameras", iface["camera_names"]))
    if pol_cams != iface["camera_names"]:
        raise S2RError(f"The policy was trained on cameras {pol_cams}, the env rig has {iface['camera_names']}.")
    return DeploySpec(
        cameras=iface["camera_names"], camera_hw=list(iface["image_hw"]),
        policy_hw=list(policy_cfg.get("image_size", iface["image_hw"])),
        proprio_dim=int(policy_cfg["proprio_dim"]), action_dim=int(policy_cfg["action_dim"]), chunk=chunk,
        n_execute=n_execute, action_low=iface["action_low"], action_high=iface["action_high"],
        instructions=iface["instructions"], control_mode=iface["control_mode"],
        action_units=iface["action_units"])


def sidecar_meta(iface: dict[str, Any], extra: dict[str, Any]) -> dict[str, Any]:
    keys = ("robot", "task", "fps", "joint_names", "arm_dof", "proprio_layout", "action_layout",
            "camera_calibration")
    return {**{k: iface[k] for k in keys}, **extra}


def export_for_env(policy: nn.Module, policy_cfg: dict[str, Any], iface: dict[str, Any], out_dir: str | Path,
                   n_execute: int, formats: tuple[str, ...] = ("torchscript", "pt2", "onnx"),
                   extra_meta: dict[str, Any] | None = None, log: Callable[[str], None] = print) -> dict[str, Any]:
    from s2r.export.bundle import export_policy
    from s2r.language import embed_instructions

    spec = spec_from_interface(iface, policy_cfg, n_execute)
    lang = embed_instructions(list(spec.instructions))
    return export_policy(policy, spec, lang, out_dir, sidecar_meta(iface, extra_meta or {}), formats, log=log)


def latest_checkpoint(run: Path) -> Path:
    ck = run / "checkpoints"
    files = sorted(ck.glob("*.pt"), key=lambda p: p.stat().st_mtime) if ck.is_dir() else []
    if not files:
        raise S2RError(f"{str(run)!r} has no checkpoints/*.pt (is it an s2r run directory?).")
    return files[-1]


def load_run_policy(run: Path, checkpoint: str | None) -> tuple[nn.Module, dict[str, Any], dict[str, Any], Path]:
    """(policy in eval mode, policy config dict, run config dict, checkpoint path)."""
    import yaml

    from s2r.io import load_torch
    from s2r.trainers.policies import build_policy

    if not (run / "config.yaml").is_file():
        raise S2RError(f"{str(run)!r} is not an s2r run directory (no config.yaml).")
    cfg = yaml.safe_load((run / "config.yaml").read_text()) or {}
    path = Path(checkpoint) if checkpoint else latest_checkpoint(run)
    if not path.is_absolute() and not path.is_file():
        path = run / "checkpoints" / path
    ck = load_torch(path)
    for key in ("policy_name", "policy_config"):
        if key not in ck:
            raise S2RError(f"Checkpoint {str(path)!r} has no {key!r}; it was not written by s2r train.")
    policy = build_policy(ck["policy_name"], ck["policy_config"])
    state = ck.get("ema") or ck.get("policy") or ck.get("actor")
    if state is None:
        raise S2RError(f"Checkpoint {str(path)!r} holds no policy weights (keys: {sorted(ck)}).")
    missing, unexpected = policy.load_state_dict(state, strict=False)
    if missing:
        raise S2RError(f"Checkpoint {str(path)!r} lacks weights for {missing[:5]}...")
    return policy.eval(), dict(ck["policy_config"]), cfg, path


def export_run(run_dir: str | Path, out_dir: str | Path | None = None, checkpoint: str | None = None,
               n_execute: int | None = None, formats: tuple[str, ...] = ("torchscript", "pt2", "onnx"),
               log: Callable[[str], None] = print) -> dict[str, Any]:
    from s2r.envs.make import make_env
    from s2r.export.record import interface

    run = Path(run_dir)
    policy, pcfg, cfg, ck = load_run_policy(run, checkpoint)
    env_cfg = cfg.get("env", {})
    task = (env_cfg.get("tasks") or ["PickCube"])[0]
    env = make_env(task, env_cfg.get("robot", "panda"), env_cfg.get("cameras", "stereo"), "L0",
                   image_size=tuple(env_cfg.get("image_size", [128, 128])),
                   control_mode=env_cfg.get("control_mode", "pd_ee_delta_pos"))
    obs, _ = env.reset(seed=0)
    iface = interface(env, obs)
    env.close()
    n_exec = n_execute or int(cfg.get("eval", {}).get("execute_steps", 1))
    out = Path(out_dir) if out_dir else run / "export"
    with torch.no_grad():
        return export_for_env(policy, pcfg, iface, out, n_exec, formats,
                              {"run": str(run.resolve()), "checkpoint": ck.name, "policy_name": cfg.get("policy", {}).get("name", "")},
                              log=log)
