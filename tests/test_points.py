"""Object-point module of chunk_vla: projection / triangulation geometry, soft-argmax, the
augmentation keeping intrinsics consistent, and that the module learns to find a blob."""
from __future__ import annotations

import math

import numpy as np
import torch

from s2r.envs.cameras import intrinsic_from_fov, look_at_matrix
from s2r.trainers.augment import augment_batch
from s2r.trainers.policies.chunk_vla.points import (ObjectPoints, backproject, points_loss, project,
                                                     soft_argmax_px, triangulate)


def opencv_extrinsic(eye, target) -> np.ndarray:
    """world→camera (OpenCV: x right, y down, z forward) from a SAPIEN look-at pose."""
    m = look_at_matrix(np.asarray(eye, float), np.asarray(target, float))
    r_cv = np.array([[0, -1, 0], [0, 0, -1], [1, 0, 0]], float)   # SAPIEN cam axes → OpenCV
    rw = m[:3, :3] @ r_cv.T
    e = np.eye(4)
    e[:3, :3], e[:3, 3] = rw.T, -rw.T @ m[:3, 3]
    return e


def stereo_rig(b: int = 1, baseline: float = 0.06):
    ext = torch.tensor(np.stack([opencv_extrinsic([0.4, 0, 0.4], [0, 0, 0.12]),
                                 opencv_extrinsic([0.4, baseline, 0.4], [0, baseline, 0.12])]), dtype=torch.float32)
    k = torch.tensor(intrinsic_from_fov(48, 128, 128), dtype=torch.float32)
    return k.expand(b, 2, 3, 3).clone(), ext.expand(b, 2, 4, 4).clone()


def test_triangulation_inverts_projection():
    k, e = stereo_rig(b=3)
    pts = torch.tensor([[0.05, -0.03, 0.02], [0.0, 0.08, 0.2]]).expand(3, 2, 3)
    uv, z = project(pts, k, e)
    assert (z > 0.3).all()
    back = triangulate(uv, torch.ones(3, 2, 2), k, e)
    assert torch.allclose(back, pts, atol=1e-4)
    # a camera with zero weight is ignored: one camera alone cannot fix depth, so the answer moves
    off = triangulate(uv + torch.tensor([3.0, 0.0]), torch.ones(3, 2, 2), k, e)
    assert (off - pts).norm(dim=-1).min() > 0.005


def test_backproject_with_depth():
    k, e = stereo_rig(b=2)
    pts = torch.tensor([[0.03, 0.01, 0.05]]).expand(2, 1, 3)
    uv, z = project(pts, k, e)
    back = backproject(uv[:, 0], z[:, 0], k[:, 0], e[:, 0])
    assert torch.allclose(back, pts, atol=1e-5)


def test_soft_argmax_pixel_convention():
    logits = torch.full((1, 1, 16, 16), -1e4)
    logits[0, 0, 5, 9] = 0.0                       # cell (row 5, col 9) of 8-px cells
    uv, conf = soft_argmax_px(logits, (128, 128))
    assert torch.allclose(uv[0, 0], torch.tensor([9 * 8 + 3.5, 5 * 8 + 3.5]))
    assert conf[0, 0] > 0.99
    flat, conf_flat = soft_argmax_px(torch.zeros(1, 1, 16, 16), (128, 128))
    assert torch.allclose(flat, torch.tensor([[[63.5, 63.5]]])) and conf_flat[0, 0] < 0.2


def test_shift_augmentation_moves_principal_point_with_the_image():
    g = torch.Generator().manual_seed(0)
    k, e = stereo_rig(b=4)
    pts = torch.tensor([[0.02, -0.04, 0.02]]).expand(4, 1, 3)
    uv, _ = project(pts, k, e)
    rgb = torch.zeros(4, 2, 128, 128, 3, dtype=torch.uint8)
    for b in range(4):
        for c in range(2):
            u, v = (int(round(x)) for x in uv[b, c, 0].tolist())
            rgb[b, c, v, u] = 255                   # one white pixel where the point projects
    out = augment_batch({"rgb": rgb, "intrinsic": k, "extrinsic": e}, shift_px=6, jitter=0.0, generator=g)
    uv2, _ = project(pts, out["intrinsic"], e)
    for b in range(4):
        for c in range(2):
            v, u = divmod(int(out["rgb"][b, c, ..., 0].flatten().argmax()), 128)
            assert abs(u - uv2[b, c, 0, 0]) <= 0.5 and abs(v - uv2[b, c, 0, 1]) <= 0.5


def test_object_points_learn_a_coloured_blob():
    """The heatmap net + triangulation find a red square from images alone (2-D loss only)."""
    torch.manual_seed(0)
    g = torch.Generator().manual_seed(1)
    mod = ObjectPoints(1, 3, 16, 2)
    opt = torch.optim.Adam(mod.parameters(), lr=3e-3)

    def batch(n: int):
        k, e = stereo_rig(b=n)
        pts = torch.stack([torch.rand(n, generator=g) * 0.2 - 0.1, torch.rand(n, generator=g) * 0.2 - 0.1,
                           torch.full((n,), 0.02)], dim=-1)[:, None]
        uv, _ = project(pts, k, e)
        img = torch.full((n, 2, 3, 128, 128), -1.0)
        for b in range(n):
            for c in range(2):
                u, v = (int(round(x)) for x in uv[b, c, 0].tolist())
                img[b, c, 0, max(v - 4, 0):v + 4, max(u - 4, 0):u + 4] = 2.0
        return img.flatten(0, 1), k, e, pts

    def run(n: int):
        img, k, e, pts = batch(n)
        est, uv, _ = mod(img, (128, 128), k, e, None)
        return est, uv, k, e, pts

    for _ in range(150):
        est, uv, k, e, pts = run(16)
        l2d, _l3d = points_loss(uv, est, pts, k, e, (128, 128))
        opt.zero_grad()
        l2d.backward()
        opt.step()
    with torch.no_grad():
        est, uv, k, e, pts = run(32)
    err_cm = float((est - pts).norm(dim=-1).median()) * 100
    assert err_cm < 3.0, err_cm
    assert math.isfinite(err_cm)
