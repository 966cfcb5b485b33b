"""Behaviour cloning with action chunking on recorded demonstrations.

Targets: for the frame at time t of an episode, the actions t .. t+chunk-1, padded at the end
of the episode with its last action (the robot holds still). Training: AdamW, linear warm-up
then cosine decay, random-shift + colour-jitter augmentation, an EMA of the weights (what is
evaluated), periodic atomic checkpoints so a killed run resumes where it left off."""
from __future__ import annotations

import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import torch
from tensordict import TensorDict
from torch import Tensor
from torch.optim.swa_utils import AveragedModel, get_ema_multi_avg_fn

from s2r.errors import S2RError
from s2r.io import load_torch, save_torch_atomic
from s2r.trainers.augment import augment_batch
from s2r.trainers.batching import obs_to_batch


@dataclass
class ChunkData:
    """All demonstration frames in memory, with chunk target indices."""
    obs: TensorDict            # [N] (only the keys the policy uses)
    actions: Tensor            # [N, A]
    target_idx: Tensor         # [N, chunk] rows of ``actions`` (clamped at episode end)
    lang: Tensor               # [N, 384]
    cameras: list[str]

    def __len__(self) -> int:
        return self.actions.shape[0]

    def batch(self, idx: Tensor, depth: bool, privileged: bool) -> dict[str, Tensor]:
        b = obs_to_batch(self.obs[idx], self.cameras, self.lang[idx], depth=depth, privileged=privileged)
        b["action"] = self.actions[self.target_idx[idx]]
        return b


def _keep_keys(ep: TensorDict, cameras: list[str], depth: bool, privileged: bool) -> TensorDict:
    obs = ep["obs"]
    cams = {}
    for c in cameras:
        keys = ["rgb", "intrinsic", "extrinsic"] + (["depth"] if depth else [])
        cams[c] = {k: obs["cameras", c, k] for k in keys}
    out = {"cameras": cams, "proprio": obs["proprio"]}
    if privileged:  # layouts differ across tasks: only kept when the policy uses them
        out["privileged"] = obs["privileged"]
    return TensorDict(out, batch_size=ep.batch_size)


def load_chunk_data(datasets: list, chunk: int, cameras: list[str], depth: bool = False,
                    privileged: bool = True, only_success: bool = True) -> ChunkData:
    """Concatenate every (successful) episode of ``datasets`` (DemoDatasets) into memory."""
    from s2r.language import embed_instructions

    obs, acts, tidx, instr = [], [], [], []
    offset = 0
    for ds in datasets:
        for i, info in enumerate(ds.infos):
            if only_success and not info.get("success", True):
                continue
            ep = ds.episode(i)
            t = ep.batch_size[0]
            obs.append(_keep_keys(ep, cameras, depth, privileged).clone())  # materialise from memmap
            acts.append(torch.as_tensor(ep["action"]).float().clone())
            steps = torch.arange(t)[:, None] + torch.arange(chunk)[None]
            tidx.append(offset + steps.clamp_max(t - 1))
            instr += [info["instruction"]] * t
            offset += t
    if not acts:
        raise S2RError("No successful demonstrations to learn from; record demos again (s2r demos).")
    uniq = list(dict.fromkeys(instr))
    table = embed_instructions(uniq)
    lang = table[torch.tensor([uniq.index(s) for s in instr])]
    return ChunkData(torch.cat(obs), torch.cat(acts), torch.cat(tidx), lang, cameras)


def make_optimizer(policy: torch.nn.Module, lr: float, weight_decay: float, warmup: int,
                   steps: int) -> tuple[torch.optim.Optimizer, torch.optim.lr_scheduler.LRScheduler]:
    opt = torch.optim.AdamW(policy.parameters(), lr=lr, weight_decay=weight_decay)

    def schedule(step: int) -> float:
        if step < warmup:
            return (step + 1) / max(warmup, 1)
        p = (step - warmup) / max(steps - warmup, 1)
        return 0.05 + 0.95 * 0.5 * (1 + math.cos(math.pi * min(p, 1.0)))

    return opt, torch.optim.lr_scheduler.LambdaLR(opt, schedule)


def make_ema(policy: torch.nn.Module, decay: float) -> AveragedModel:
    return AveragedModel(policy, multi_avg_fn=get_ema_multi_avg_fn(decay), use_buffers=True)


def save_bc_checkpoint(path: Path, step: int, policy, ema, opt, sched, gen: torch.Generator,
                       policy_name: str, policy_config: dict) -> None:
    save_torch_atomic({
        "stage": "bc", "step": step, "policy_name": policy_name, "policy_config": policy_config,
        "policy": policy.state_dict(), "ema": ema.module.state_dict(), "ema_n": ema.n_averaged.clone(),
        "optimizer": opt.state_dict(), "scheduler": sched.state_dict(), "rng": gen.get_state(),
        "torch_rng": torch.get_rng_state(),
    }, path)


def train_bc(policy: torch.nn.Module, data: ChunkData, cfg, ckpt_path: Path, *,
             policy_name: str, policy_config: dict,
             log: Callable[[int, dict[str, float]], None], seed: int = 0,
             progress: bool = True) -> torch.nn.Module:
    """Train ``policy`` in place; resume from ``ckpt_path`` if it exists. Returns the EMA policy
    (a plain copy of ``policy`` holding the averaged weights)."""
    from tqdm import tqdm

    torch.set_num_threads(cfg.threads)
    opt, sched = make_optimizer(policy, cfg.lr, cfg.weight_decay, cfg.warmup_steps, cfg.steps)
    ema = make_ema(policy, cfg.ema_decay)
    gen = torch.Generator().manual_seed(seed)
    start = 0
    if ckpt_path.is_file():
        ck = load_torch(ckpt_path)
        policy.load_state_dict(ck["policy"])
        ema.module.load_state_dict(ck["ema"])
        ema.n_averaged.copy_(ck["ema_n"])
        opt.load_state_dict(ck["optimizer"])
        sched.load_state_dict(ck["scheduler"])
        gen.set_state(ck["rng"])
        torch.set_rng_state(ck["torch_rng"])
        start = int(ck["step"])
    depth = bool(policy.config.use_depth)
    priv = policy.config.privileged_dim > 0
    policy.train()
    bar = tqdm(total=cfg.steps, initial=start, desc="imitation", unit="step", disable=not progress,
               dynamic_ncols=True)
    t0, acc = time.time(), {}
    for step in range(start, cfg.steps):
        idx = torch.randint(0, len(data), (cfg.batch_size,), generator=gen)
        batch = data.batch(idx, depth, priv)
        if cfg.augment:
            batch = augment_batch(batch, cfg.shift_px, cfg.color_jitter, gen)
        losses = policy.loss(batch)
        opt.zero_grad(set_to_none=True)
        losses["loss"].backward()
        torch.nn.utils.clip_grad_norm_(policy.parameters(), 1.0)
        opt.step()
        sched.step()
        ema.update_parameters(policy)
        for k, v in losses.items():
            acc[k] = acc.get(k, 0.0) + float(v.detach())
        done = step + 1
        bar.update(1)
        if done % cfg.log_every == 0 or done == cfg.steps:
            n = cfg.log_every if done % cfg.log_every == 0 else done % cfg.log_every
            row = {k: v / n for k, v in acc.items()}
            row["lr"] = sched.get_last_lr()[0]
            row["steps_per_s"] = n / max(time.time() - t0, 1e-9)
            bar.set_postfix(loss=f"{row['loss']:.4f}")
            log(done, row)
            t0, acc = time.time(), {}
        if done % cfg.ckpt_every == 0 or done == cfg.steps:
            save_bc_checkpoint(ckpt_path, done, policy, ema, opt, sched, gen, policy_name, policy_config)
    bar.close()
    out = ema.module
    out.eval()
    return out
