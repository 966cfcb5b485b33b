"""Observation (env / dataset, nested like docs/architecture.md) → flat policy batch."""
from __future__ import annotations

from typing import Any, Mapping

import numpy as np
import torch
from torch import Tensor


def _get(obs: Any, *keys: str) -> Any:
    for k in keys:
        obs = obs[k]
    return obs


def _as_tensor(x: Any) -> Tensor:
    return torch.from_numpy(np.ascontiguousarray(x)) if isinstance(x, np.ndarray) else torch.as_tensor(x)


def camera_names(obs: Any) -> list[str]:
    return list(obs["cameras"].keys())


def obs_to_batch(obs: Any, cameras: list[str], lang: Tensor, *, depth: bool = False,
                 privileged: bool = False, unbatched: bool = False) -> dict[str, Tensor]:
    """``obs`` is a TensorDict (batch [B]) or a dict of arrays (``unbatched=True`` adds B=1).
    ``lang`` is [B, 384] (or [384])."""

    def leaf(*keys: str) -> Tensor:
        t = _as_tensor(_get(obs, *keys))
        return t.unsqueeze(0) if unbatched else t

    def stack(name: str) -> Tensor:
        return torch.stack([leaf("cameras", c, name) for c in cameras], dim=1)

    batch = {"rgb": stack("rgb"), "intrinsic": stack("intrinsic").float(),
             "extrinsic": stack("extrinsic").float(), "proprio": leaf("proprio").float()}
    if depth:
        batch["depth"] = stack("depth").float()
    if privileged:
        batch["privileged"] = leaf("privileged").float()
    if "action_latency" in obs.keys():
        batch["action_latency"] = leaf("action_latency").float()
    lang = lang.float()
    batch["lang"] = lang.unsqueeze(0).expand(batch["proprio"].shape[0], -1) if lang.dim() == 1 else lang
    return batch


def executed_actions(chunk: Tensor, k: int, latency: Tensor | None = None) -> Tensor:
    """The ``k`` actions [B, k, A] of each predicted chunk [B, C, A] that are executed before the
    next decision: from index 0, or, with the episode's action latency L known (latency
    compensation), from index L, the action planned for the step at which a command sent now takes
    effect (L clamped to C - k). Why: under an L-step latency the first L actions of a new chunk
    would run L steps late, and the imitation policy's success at L = 2 falls by half."""
    if latency is None:
        return chunk[:, :k]
    start = latency.reshape(-1).round().long().clamp(0, chunk.shape[1] - k)
    idx = start[:, None] + torch.arange(k, device=chunk.device)
    return torch.gather(chunk, 1, idx[..., None].expand(-1, -1, chunk.shape[-1]))


def mapping_to_device(batch: Mapping[str, Tensor], device: str | torch.device) -> dict[str, Tensor]:
    return {k: v.to(device) for k, v in batch.items()}
