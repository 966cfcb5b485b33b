"""Image augmentation for imitation: random shift (pad + crop, per image) and colour jitter.
Works on the policy batch's uint8 images so the policy's own preprocessing is unchanged."""
from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor


def random_shift(x: Tensor, pad: int, generator: torch.Generator | None = None) -> tuple[Tensor, Tensor]:
    """float [M, C, H, W]: replicate-pad by ``pad`` px, crop back at a random integer offset.
    Also returns each image's content shift (dx, dy) in pixels [M, 2]: a point at pixel u
    moves to u + dx, i.e. the principal point moves by the same amount."""
    if pad <= 0:
        return x, torch.zeros(x.shape[0], 2)
    m, _, h, w = x.shape
    padded = F.pad(x, (pad, pad, pad, pad), mode="replicate")
    off = torch.randint(0, 2 * pad + 1, (m, 2), generator=generator)
    # a slice per image is much cheaper on CPU than gathering with index tensors
    out = torch.stack([padded[i, :, oy:oy + h, ox:ox + w] for i, (oy, ox) in enumerate(off.tolist())])
    return out, (pad - off.flip(1)).float()


def color_jitter(x: Tensor, amount: float, generator: torch.Generator | None = None) -> Tensor:
    """float [M, 3, H, W] in [0, 1]: random brightness, contrast and saturation in 1 ± amount."""
    if amount <= 0:
        return x
    m = x.shape[0]

    def factor() -> Tensor:
        return (1 + amount * (2 * torch.rand(m, 1, 1, 1, generator=generator) - 1))

    x = x * factor()
    mean = x.mean(dim=(1, 2, 3), keepdim=True)
    x = (x - mean) * factor() + mean
    gray = x.mean(dim=1, keepdim=True)
    x = (x - gray) * factor() + gray
    return x.clamp(0, 1)


def augment_batch(batch: dict[str, Tensor], shift_px: int, jitter: float,
                  generator: torch.Generator | None = None) -> dict[str, Tensor]:
    """Shift ``rgb`` (and ``depth``, with the same offsets) per image, moving each camera's
    principal point with its image, then jitter ``rgb``."""
    rgb = batch["rgb"]
    b, n, h, w, _ = rgb.shape
    x = rgb.reshape(b * n, h, w, 3).permute(0, 3, 1, 2).float() / 255.0
    has_depth = "depth" in batch
    if has_depth:
        x = torch.cat([x, batch["depth"].reshape(b * n, h, w, 1).permute(0, 3, 1, 2).float()], 1)
    x, shift = random_shift(x, shift_px, generator)
    out = dict(batch)
    if "intrinsic" in batch:  # keep K consistent with the shifted pixels (geometry-aware modules)
        k = batch["intrinsic"].clone()
        k[..., 0, 2] += shift[:, 0].view(b, n)
        k[..., 1, 2] += shift[:, 1].view(b, n)
        out["intrinsic"] = k
    if has_depth:
        out["depth"] = x[:, 3:].permute(0, 2, 3, 1).reshape(b, n, h, w, 1)
        x = x[:, :3]
    x = color_jitter(x, jitter, generator)
    out["rgb"] = (x * 255).round().to(torch.uint8).permute(0, 2, 3, 1).reshape(b, n, h, w, 3)
    return out
