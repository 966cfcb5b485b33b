"""An exported artifact in ``s2r eval``'s closed loop (``trainers.evaluate.run_episode``), called
in-process or through ``s2r serve``'s client: how the server is checked to run the same episodes
as the artifact itself (``tests/test_serve.py`` on a small policy, ``bench/serve_closed_loop.py``
on a trained run's)."""
from __future__ import annotations

from types import SimpleNamespace
from typing import Any, Callable

import numpy as np
import torch

Call = Callable[[dict, str], np.ndarray]  # (run_episode's batch, instruction) -> the executed actions


class ArtifactPolicy:
    """``run_episode``'s policy interface (``config``, ``act_chunk``) over an exported artifact:
    ``call(batch, instruction)`` returns the n_execute actions of one query. ``lang`` is the
    episode's instruction hook (the artifact embeds instructions itself, so it keeps the text);
    every chunk returned is kept in ``chunks``."""

    def __init__(self, call: Call, cameras: list[str]) -> None:
        self.call, self.config = call, SimpleNamespace(cameras=cameras, use_depth=False)
        self.chunks: list[np.ndarray] = []
        self.instruction = ""

    def lang(self, text: str) -> torch.Tensor:
        self.instruction = text
        return torch.zeros(384)

    def act_chunk(self, batch: dict) -> torch.Tensor:
        actions = np.asarray(self.call(batch, self.instruction), np.float32)
        self.chunks.append(actions)
        return torch.from_numpy(actions)[None]


def in_process(policy: Any) -> Call:
    """Calls of an ``ExportedPolicy`` in this process."""
    def call(batch: dict, text: str) -> np.ndarray:
        return policy(batch["rgb"].numpy(), batch["proprio"].numpy(),
                      np.asarray([policy.instruction_index(text)], np.int64),
                      batch["intrinsic"].numpy(), batch["extrinsic"].numpy())[0]
    return call


def wire_observation(batch: dict, cameras: list[str], text: str) -> dict[str, Any]:
    """What a robot sends the server, from ``run_episode``'s (unbatched) batch."""
    return {"images": {c: batch["rgb"][0, i].numpy() for i, c in enumerate(cameras)},
            "proprio": batch["proprio"][0].numpy(), "instruction": text,
            "intrinsic": {c: batch["intrinsic"][0, i].numpy() for i, c in enumerate(cameras)},
            "extrinsic": {c: batch["extrinsic"][0, i].numpy() for i, c in enumerate(cameras)}}


def through(client: Any, cameras: list[str], check: Callable[[Any], None] | None = None) -> Call:
    """Calls through a connected ``PolicyClient``; ``check`` sees each reply (an ``ActionChunk``)."""
    def call(batch: dict, text: str) -> np.ndarray:
        chunk = client.infer(wire_observation(batch, cameras, text))
        if check is not None:
            check(chunk)
        return chunk.actions
    return call
