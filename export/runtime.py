"""Run an exported policy (``.pt`` TorchScript, ``.pt2`` torch.export, ``.onnx`` onnxruntime)
with its sidecar: one call signature for record, eval-log and the latency bench."""
from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import torch

from s2r.errors import S2RError

RUNTIMES = {".pt": "torchscript", ".pt2": "pt2", ".onnx": "onnx"}


class ExportedPolicy:
    def __init__(self, path: str | Path, threads: int | None = 1, warmup: int = 2) -> None:
        from s2r.export.bundle import load_sidecar

        self.path = Path(path)
        if not self.path.is_file():
            raise S2RError(f"Exported policy {str(self.path)!r} does not exist (write one with `s2r export RUN`).")
        self.runtime = RUNTIMES.get(self.path.suffix)
        if self.runtime is None:
            raise S2RError(f"Cannot run {str(self.path)!r}: accepted exported policies are "
                           f"{', '.join(f'*{s} ({r})' for s, r in RUNTIMES.items())}.")
        self.sidecar: dict[str, Any] = load_sidecar(self.path)
        if threads is not None:
            torch.set_num_threads(threads)
        try:
            self._fn = self._load(threads or 1)
        except Exception as e:  # noqa: BLE001 - a damaged artifact is a user-facing problem
            raise S2RError(f"Could not load {str(self.path)!r} as {self.runtime} "
                           f"({type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''}).") from None
        self.cameras: list[str] = [c["name"] for c in self.sidecar["cameras"]]
        self.camera_hw = tuple(self.sidecar["spec"]["camera_hw"])
        self.action_dim = int(self.sidecar["action"]["dim"])
        self.instructions: list[str] = list(self.sidecar["instructions"])
        self.use_depth = bool(self.sidecar.get("use_depth", False))
        for _ in range(warmup):  # TorchScript optimises on its first calls; keep that out of timings
            self(*self.zeros())

    def zeros(self, batch: int = 1) -> tuple[np.ndarray, ...]:
        """Zero inputs shaped as the sidecar says (for warm-up and smoke tests)."""
        n, (h, w) = len(self.cameras), self.camera_hw
        K = np.broadcast_to(np.eye(3, dtype=np.float32), (batch, n, 3, 3))
        E = np.broadcast_to(np.eye(4, dtype=np.float32), (batch, n, 4, 4))
        return (np.zeros((batch, n, h, w, 3), np.uint8), np.zeros((batch, int(self.sidecar["proprio_dim"])), np.float32),
                np.zeros((batch,), np.int64), K, E, np.ones((batch, n, h, w, 1), np.float32))

    def _load(self, threads: int):
        if self.runtime == "torchscript":
            from s2r.export.torchscript import load_torchscript

            return load_torchscript(self.path).eval()
        if self.runtime == "pt2":
            from s2r.export.pt2 import load_pt2

            return load_pt2(self.path)
        from s2r.export.onnx import OrtPolicy

        return OrtPolicy(self.path, threads=threads)

    def instruction_index(self, text: str | None) -> int:
        if text is None:
            if len(self.instructions) == 1:
                return 0
            raise S2RError(f"No instruction given and the policy bakes {len(self.instructions)}: "
                           f"{self.instructions}. Pass --instruction TEXT.")
        if text not in self.instructions:
            raise S2RError(f"Instruction {text!r} is not baked into {self.path.name}. "
                           f"Accepted: {self.instructions}.")
        return self.instructions.index(text)

    def __call__(self, rgb: np.ndarray, proprio: np.ndarray, instruction: np.ndarray, intrinsic: np.ndarray,
                 extrinsic: np.ndarray, depth: np.ndarray | None = None) -> np.ndarray:
        """Batched numpy in (shapes as the sidecar's ``inputs``), actions [B, n_execute, A] out.
        ``depth`` (metres, [B,N,H,W,1]) is required by policies exported with depth, ignored otherwise."""
        # C-contiguous and writable (torch.from_numpy warns on read-only views, e.g. broadcasts).
        req = ["C", "W"]
        args = (np.require(rgb, np.uint8, req), np.require(proprio, np.float32, req),
                np.require(instruction, np.int64, req), np.require(intrinsic, np.float32, req),
                np.require(extrinsic, np.float32, req))
        if self.use_depth:
            if depth is None:
                raise S2RError(f"{self.path.name} was exported with depth input; no depth was given "
                               "(the log or env has no depth for its cameras).")
            args = args + (np.require(depth, np.float32, req),)
        if self.runtime == "onnx":
            return np.asarray(self._fn(*args))
        with torch.no_grad():
            return self._fn(*(torch.from_numpy(a) for a in args)).numpy()
