"""Latency of the deploy module at batch 1 on one thread: eager, TorchScript, torch.export (.pt2)
and ONNX Runtime. Prints p50/p99 ms per policy call and per executed action (a call yields
``n_execute`` actions of the chunk).

    python bench/latency.py                       # default chunk_vla, stereo 128x128, n_execute 8
    python bench/latency.py --export-dir DIR      # an existing `s2r export` output (policy.pt/.onnx)
"""
from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np
import torch


def timings(fn, args, iters: int, warmup: int) -> np.ndarray:
    for _ in range(warmup):
        fn(*args)
    out = np.empty(iters)
    for i in range(iters):
        t0 = time.perf_counter()
        fn(*args)
        out[i] = (time.perf_counter() - t0) * 1e3
    return out


def default_export(out: Path, cameras: list[str], hw: int, n_execute: int) -> None:
    from s2r.export.bundle import export_policy
    from s2r.export.deploy import DeploySpec
    from s2r.trainers.policies import build_policy

    torch.manual_seed(0)
    p = build_policy("chunk_vla", {"cameras": cameras, "image_size": [hw, hw], "proprio_dim": 22, "action_dim": 4})
    spec = DeploySpec(cameras=cameras, camera_hw=[hw, hw], policy_hw=[hw, hw], proprio_dim=22, action_dim=4,
                      chunk=p.config.chunk, n_execute=n_execute, action_low=[-0.05] * 3 + [-1.0],
                      action_high=[0.05] * 3 + [1.0], instructions=["pick up the red cube"])
    export_policy(p, spec, torch.randn(1, 384), out, {"robot": "panda"})


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--export-dir", default=None)
    ap.add_argument("--cameras", default="left,right")
    ap.add_argument("--size", type=int, default=128)
    ap.add_argument("--n-execute", type=int, default=8)
    ap.add_argument("--iters", type=int, default=200)
    ap.add_argument("--warmup", type=int, default=20)
    a = ap.parse_args()
    torch.set_num_threads(1)
    from s2r.export.bundle import load_sidecar
    from s2r.export.deploy import build_deploy, example_inputs
    from s2r.export.onnx import OrtPolicy
    from s2r.export.pt2 import load_pt2
    from s2r.export.torchscript import load_torchscript

    d = Path(a.export_dir) if a.export_dir else Path(tempfile.mkdtemp(prefix="s2r_latency_"))
    if not a.export_dir:
        default_export(d, a.cameras.split(","), a.size, a.n_execute)
    side = load_sidecar(d / "policy.json")
    from s2r.export.deploy import DeploySpec

    spec = DeploySpec(**side["spec"])
    n_exec = spec.n_execute
    ex = example_inputs(spec, 1, 0)
    runners = {}
    if not a.export_dir:
        # Eager reference: the same deploy module, rebuilt from the TorchScript's weights is not
        # possible, so eager is only timed for the default policy built here.
        from s2r.trainers.policies import build_policy

        torch.manual_seed(0)
        p = build_policy("chunk_vla", {"cameras": spec.cameras, "image_size": spec.policy_hw, "proprio_dim": 22,
                                       "action_dim": 4})
        eager = build_deploy(p, spec, torch.randn(1, 384))
        runners["eager"] = lambda *x: eager(*x)
    ts = load_torchscript(d / "policy.pt")
    runners["torchscript"] = lambda *x: ts(*x)
    if (d / "policy.pt2").is_file():
        pt2 = load_pt2(d / "policy.pt2")
        runners["pt2"] = lambda *x: pt2(*x)
    ort_p = OrtPolicy(d / "policy.onnx", threads=1)
    np_ex = tuple(t.numpy() for t in ex)
    print(f"policy: {side.get('robot')} cameras {spec.cameras} {spec.camera_hw[0]}x{spec.camera_hw[1]}, "
          f"chunk {spec.chunk}, n_execute {n_exec}; batch 1, torch threads {torch.get_num_threads()}, "
          f"ORT intra-op threads 1; {a.iters} timed calls after {a.warmup} warm-up")
    print(f"{'runtime':12s} {'p50 ms/call':>12s} {'p99 ms/call':>12s} {'p50 ms/action':>14s} {'p99 ms/action':>14s}")
    with torch.no_grad():
        for name, fn in runners.items():
            t = timings(fn, ex, a.iters, a.warmup)
            print(f"{name:12s} {np.percentile(t, 50):12.2f} {np.percentile(t, 99):12.2f} "
                  f"{np.percentile(t, 50) / n_exec:14.3f} {np.percentile(t, 99) / n_exec:14.3f}")
        t = timings(ort_p, np_ex, a.iters, a.warmup)
        print(f"{'onnxruntime':12s} {np.percentile(t, 50):12.2f} {np.percentile(t, 99):12.2f} "
              f"{np.percentile(t, 50) / n_exec:14.3f} {np.percentile(t, 99) / n_exec:14.3f}")


if __name__ == "__main__":
    main()
