"""Object points: 2-D heatmap keypoints in every camera, lifted to 3-D with the cameras' own
intrinsics and extrinsics (2D-3D fusion by geometry rather than by a learned mapping).

A small full-resolution CNN (shared by all cameras) predicts one heatmap per task object
(PickCube: cube, goal); a soft-argmax gives each object's sub-pixel image position and a
confidence per camera; a confidence-weighted linear (DLT-style) least-squares solve through
every camera's projection matrix gives the object's world position. Under camera randomisation
(L2+) the geometry comes from the observed extrinsics, so nothing about the camera pose has to
be learnt. Training supervision: the true object positions (privileged state) projected into
each camera (2-D term) and the triangulated position itself (3-D term).
A single camera with depth lifts its keypoint by the depth read at it instead.

Everything is plain tensor code (TorchScript-able) so the exported policy keeps the module.
"""
from __future__ import annotations

import math

import torch
import torch.nn as nn
import torch.nn.functional as F
from torch import Tensor


def _gn(c: int) -> nn.GroupNorm:
    return nn.GroupNorm(math.gcd(8, c), c)


class HeatmapNet(nn.Module):
    """[M, C, H, W] → K heatmap logits at 1/8 resolution (16x16 at 128²). A patchify stem keeps
    full-resolution activations off the CPU; dilated convs give the context a cube needs to be
    told from the gripper and from distractors; the soft-argmax recovers sub-cell positions."""

    def __init__(self, in_ch: int, k: int, width: int = 32) -> None:
        super().__init__()
        c1 = width // 2

        def block(a: int, b: int, stride: int = 1, dil: int = 1) -> nn.Sequential:
            return nn.Sequential(nn.Conv2d(a, b, 3, stride=stride, padding=dil, dilation=dil, bias=False),
                                 _gn(b), nn.GELU())

        stem = nn.Sequential(nn.Conv2d(in_ch, c1, 4, stride=4, bias=False), _gn(c1), nn.GELU())
        self.net = nn.Sequential(stem, block(c1, c1), block(c1, width, 2),
                                 block(width, width, 1, 2), block(width, width, 1, 4))
        self.out = nn.Conv2d(width, k, 1)

    def forward(self, x: Tensor) -> Tensor:
        return self.out(self.net(x))


def soft_argmax_px(logits: Tensor, image_hw: tuple[int, int]) -> tuple[Tensor, Tensor]:
    """Heatmap logits [M, K, h, w] → expected pixel (u, v) in the input image's OpenCV pixel
    coordinates (pixel centres at integers) [M, K, 2], and a confidence in (0, 1] [M, K]
    (1 / (1 + spread in pixels / 4): a flat heatmap, e.g. an object out of view, counts less)."""
    m, k, h, w = logits.shape
    prob = torch.softmax(logits.flatten(2), dim=-1).view(m, k, h, w)
    sx, sy = float(image_hw[1]) / w, float(image_hw[0]) / h
    us = (torch.arange(w, dtype=logits.dtype, device=logits.device) + 0.5) * sx - 0.5
    vs = (torch.arange(h, dtype=logits.dtype, device=logits.device) + 0.5) * sy - 0.5
    px, py = prob.sum(2), prob.sum(3)                      # marginals [M, K, w], [M, K, h]
    u, v = (px * us).sum(-1), (py * vs).sum(-1)
    with torch.no_grad():  # a weight, not a learning signal (and sqrt has no gradient at 0)
        var = (px * us * us).sum(-1) - u * u + (py * vs * vs).sum(-1) - v * v
        conf = 1.0 / (1.0 + (var.clamp_min(0.0) + 1e-6).sqrt() / 4.0)
    return torch.stack([u, v], dim=-1), conf


def project(points: Tensor, intrinsic: Tensor, extrinsic: Tensor) -> tuple[Tensor, Tensor]:
    """World points [B, K, 3] into N cameras ([B,N,3,3], [B,N,4,4] world→camera) →
    pixels [B, N, K, 2] and camera-frame depth [B, N, K]."""
    rot, t = extrinsic[..., :3, :3], extrinsic[..., :3, 3]
    cam = torch.einsum("bnij,bkj->bnki", rot, points) + t.unsqueeze(2)
    z = cam[..., 2]
    uvw = torch.einsum("bnij,bnkj->bnki", intrinsic, cam)
    return uvw[..., :2] / uvw[..., 2:3].clamp_min(1e-4), z


def triangulate(uv: Tensor, weight: Tensor, intrinsic: Tensor, extrinsic: Tensor) -> Tensor:
    """Weighted linear triangulation. uv [B,N,K,2] pixels, weight [B,N,K], cameras as in
    :func:`project` → world points [B, K, 3]. Each camera adds two rows (u·P3 − P1, v·P3 − P2)
    of A·[X; 1] = 0; the 3x3 normal equations are solved with a small ridge for stability."""
    proj = torch.matmul(intrinsic, extrinsic[..., :3, :])             # [B, N, 3, 4]
    p1, p2, p3 = proj[:, :, None, 0], proj[:, :, None, 1], proj[:, :, None, 2]   # [B, N, 1, 4]
    rows = torch.stack([uv[..., 0:1] * p3 - p1, uv[..., 1:2] * p3 - p2], dim=3)  # [B, N, K, 2, 4]
    # scale rows to unit norm of their first 3 entries (pixel errors, not homogeneous scale)
    rows = rows / torch.linalg.vector_norm(rows[..., :3], dim=-1, keepdim=True).clamp_min(1e-6)
    rows = rows * weight[..., None, None]
    a = rows.permute(0, 2, 1, 3, 4).flatten(2, 3)                     # [B, K, 2N, 4]
    ata = torch.matmul(a[..., :3].transpose(-1, -2), a[..., :3])
    atb = -torch.matmul(a[..., :3].transpose(-1, -2), a[..., 3:4])
    eye = torch.eye(3, dtype=uv.dtype, device=uv.device)
    return solve3(ata + 1e-6 * eye, atb[..., 0])


def solve3(a: Tensor, b: Tensor) -> Tensor:
    """Solve [...,3,3] x = [...,3] by the adjugate (explicit ops: exports to ONNX, which has no
    linear-solve operator)."""
    c0 = torch.cross(a[..., 1, :], a[..., 2, :], dim=-1)
    c1 = torch.cross(a[..., 2, :], a[..., 0, :], dim=-1)
    c2 = torch.cross(a[..., 0, :], a[..., 1, :], dim=-1)
    det = (a[..., 0, :] * c0).sum(-1, keepdim=True)
    inv_t = torch.stack([c0, c1, c2], dim=-2)       # rows of adj(a)^T = columns of adj(a)
    return torch.matmul(inv_t.transpose(-1, -2), b.unsqueeze(-1)).squeeze(-1) / det


def backproject(uv: Tensor, depth_at: Tensor, intrinsic: Tensor, extrinsic: Tensor) -> Tensor:
    """One camera: pixels [B,K,2] with depth [B,K] (m) → world points [B,K,3]."""
    fx, fy = intrinsic[:, 0, 0, None], intrinsic[:, 1, 1, None]
    cx, cy = intrinsic[:, 0, 2, None], intrinsic[:, 1, 2, None]
    cam = torch.stack([(uv[..., 0] - cx) / fx * depth_at, (uv[..., 1] - cy) / fy * depth_at, depth_at], dim=-1)
    rot, t = extrinsic[:, :3, :3], extrinsic[:, :3, 3]
    return torch.einsum("bji,bkj->bki", rot, cam - t.unsqueeze(1))      # R^T (x - t)


def sample_depth(depth: Tensor, uv: Tensor) -> Tensor:
    """depth [B,H,W,1], pixels [B,K,2] → bilinear depth at the pixels [B,K] (0 = no reading)."""
    b, h, w, _ = depth.shape
    grid = torch.stack([(uv[..., 0] + 0.5) / w * 2 - 1, (uv[..., 1] + 0.5) / h * 2 - 1], dim=-1)
    d = F.grid_sample(depth.permute(0, 3, 1, 2), grid.unsqueeze(1), mode="bilinear", align_corners=False)
    return d[:, 0, 0]


class ObjectPoints(nn.Module):
    """Images of every camera → (world points [B,K,3], pixels [B,N,K,2], confidence [B,N,K])."""

    def __init__(self, k: int, in_ch: int, width: int, n_cam: int) -> None:
        super().__init__()
        self.k, self.n_cam = int(k), int(n_cam)
        self.heat = HeatmapNet(in_ch, self.k, width)

    def forward(self, img: Tensor, image_hw: tuple[int, int], intrinsic: Tensor, extrinsic: Tensor,
                depth: Tensor | None) -> tuple[Tensor, Tensor, Tensor]:
        b = intrinsic.shape[0]
        uv, conf = soft_argmax_px(self.heat(img), image_hw)             # [B*N, K, 2], [B*N, K]
        uv = uv.view(b, self.n_cam, self.k, 2)
        conf = conf.view(b, self.n_cam, self.k)
        if self.n_cam == 1 and depth is not None:
            d = sample_depth(depth[:, 0].float(), uv[:, 0])
            pts = backproject(uv[:, 0], d, intrinsic[:, 0], extrinsic[:, 0])
        else:
            pts = triangulate(uv, conf, intrinsic, extrinsic)
        return pts, uv, conf


def points_loss(uv: Tensor, pts: Tensor, target: Tensor, intrinsic: Tensor, extrinsic: Tensor,
                image_hw: tuple[int, int]) -> tuple[Tensor, Tensor]:
    """(2-D term: smooth-L1 of pixel error / 4 px over in-view objects; 3-D term: smooth-L1 of the
    triangulation error in cm). ``target`` [B,K,3] world positions from the privileged state."""
    true_uv, z = project(target, intrinsic, extrinsic)
    h, w = float(image_hw[0]), float(image_hw[1])
    vis = (z > 0.05) & (true_uv[..., 0] > -0.5) & (true_uv[..., 0] < w - 0.5) \
        & (true_uv[..., 1] > -0.5) & (true_uv[..., 1] < h - 0.5)
    err2 = F.smooth_l1_loss(uv / 4.0, true_uv / 4.0, reduction="none").sum(-1)
    l2d = (err2 * vis).sum() / vis.sum().clamp_min(1)
    l3d = F.smooth_l1_loss(pts * 100.0, target * 100.0, reduction="none").sum(-1).mean()
    return l2d, l3d
