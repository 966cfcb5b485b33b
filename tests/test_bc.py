"""Imitation: chunk targets, augmentation, checkpoint round trip and resume, on a small
synthetic DemoDataset written to disk with the real dataset code."""
from __future__ import annotations

import torch
from tensordict import TensorDict

from s2r.dataset import DemoDataset, EpisodeInfo
from s2r.io import load_torch
from s2r.trainers.augment import augment_batch
from s2r.trainers.bc import load_chunk_data, train_bc
from s2r.trainers.config import BCSection
from s2r.trainers.policies import build_policy

P, A, K, H = 9, 4, 5, 32


def synthetic_episode(t: int, seed: int, p: int = P, k: int = K) -> TensorDict:
    g = torch.Generator().manual_seed(seed)
    cam = lambda: {"rgb": torch.randint(0, 256, (t, H, H, 3), generator=g, dtype=torch.uint8),
                   "intrinsic": torch.tensor([[30.0, 0, 16], [0, 30.0, 16], [0, 0, 1]]).expand(t, 3, 3).clone(),
                   "extrinsic": torch.eye(4).expand(t, 4, 4).clone()}
    obs = {"cameras": {"left": cam(), "right": cam()}, "proprio": torch.randn(t, p, generator=g),
           "privileged": torch.randn(t, k, generator=g), "instruction_id": torch.zeros(t, dtype=torch.int64)}
    # action t = 100*episode + t in dim 0, so chunk targets are checkable
    action = torch.zeros(t, A)
    action[:, 0] = torch.arange(t) + 100 * seed
    return TensorDict({"obs": obs, "action": action, "reward": torch.zeros(t), "success": torch.ones(t, dtype=torch.bool)},
                      batch_size=[t])


def make_dataset(root, lengths=(7, 5), p: int = P, k: int = K) -> DemoDataset:
    ds = DemoDataset.create(root, {"task": "PickCube", "robot": "panda", "cameras": "stereo",
                                   "control_mode": "pd_ee_delta_pos", "action_dim": A, "image_size": [H, H]})
    for i, t in enumerate(lengths):
        ds.append(synthetic_episode(t, i, p, k), EpisodeInfo(seed=i, task="PickCube", instruction=f"pick cube {i % 2}",
                                                      success=True, length=t, rand={}))
    return ds


def test_chunk_targets_pad_with_last_action(tmp_path):
    ds = make_dataset(tmp_path / "ds")
    data = load_chunk_data([ds], chunk=4, cameras=["left", "right"])
    assert len(data) == 12
    b = data.batch(torch.tensor([0, 5, 6, 7, 11]), depth=False, privileged=True)
    assert b["rgb"].shape == (5, 2, H, H, 3) and b["rgb"].dtype == torch.uint8
    assert b["lang"].shape == (5, 384) and b["privileged"].shape == (5, K)
    assert b["action"][:, :, 0].tolist() == [[0, 1, 2, 3], [5, 6, 6, 6], [6, 6, 6, 6],
                                             [100, 101, 102, 103], [104, 104, 104, 104]]
    # different instructions give different embeddings
    assert not torch.allclose(b["lang"][0], b["lang"][3])


def test_augment_shifts_and_jitters_but_keeps_format():
    rgb = torch.randint(0, 256, (2, 2, H, H, 3), dtype=torch.uint8)
    out = augment_batch({"rgb": rgb, "depth": torch.rand(2, 2, H, H, 1)}, 4, 0.3, torch.Generator().manual_seed(0))
    assert out["rgb"].dtype == torch.uint8 and out["rgb"].shape == rgb.shape
    assert out["depth"].shape == (2, 2, H, H, 1)
    assert (out["rgb"].float() - rgb.float()).abs().mean() > 5
    same = augment_batch({"rgb": rgb}, 0, 0.0)
    assert torch.equal(same["rgb"], rgb)


def _policy():
    return build_policy("chunk_vla", dict(cameras=["left", "right"], image_size=[H, H], proprio_dim=P,
                                          action_dim=A, privileged_dim=K, chunk=4, encoder_input=32,
                                          encoder_channels=[8, 16], token_grid=2, d_model=32,
                                          head_layers=1))


def test_bc_checkpoint_round_trip_and_resume(tmp_path):
    ds = make_dataset(tmp_path / "ds")
    data = load_chunk_data([ds], chunk=4, cameras=["left", "right"])
    cfg = BCSection(steps=6, batch_size=4, warmup_steps=2, ckpt_every=3, log_every=3, threads=1)
    logged = []
    ckpt = tmp_path / "bc_last.pt"
    torch.manual_seed(0)
    pol = _policy()
    ema = train_bc(pol, data, cfg, ckpt, policy_name="chunk_vla", policy_config={}, progress=False,
                   log=lambda s, v: logged.append((s, v)))
    assert [s for s, _ in logged] == [3, 6]
    assert all("loss" in v and "lr" in v for _, v in logged)
    ck = load_torch(ckpt)                      # weights_only=True
    assert ck["step"] == 6 and ck["stage"] == "bc"
    fresh = _policy()
    fresh.load_state_dict(ck["ema"])
    b = data.batch(torch.arange(3), False, False)
    assert torch.allclose(fresh.eval().predict_chunk(b), ema.predict_chunk(b), atol=1e-6)
    # resuming a finished checkpoint does no more steps; a longer budget continues from step 6
    logged.clear()
    cfg_more = BCSection(steps=9, batch_size=4, warmup_steps=2, ckpt_every=3, log_every=3, threads=1)
    train_bc(_policy(), data, cfg_more, ckpt, policy_name="chunk_vla", policy_config={}, progress=False,
             log=lambda s, v: logged.append((s, v)))
    assert [s for s, _ in logged] == [9]
    assert load_torch(ckpt)["step"] == 9
