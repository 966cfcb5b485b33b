"""``torch.export`` artifact (``.pt2``), the non-deprecated successor of TorchScript."""
from __future__ import annotations

import os
from pathlib import Path

import torch
import torch.nn as nn

from s2r.export.deploy import input_names
from s2r.export.torchscript import quiet_torchscript

MAX_BATCH = 64


def to_exported_program(module: nn.Module, example: tuple[torch.Tensor, ...]) -> torch.export.ExportedProgram:
    """Export with a dynamic batch dimension. The example batch must be >= 2: torch.export
    specialises size-1 dimensions to constants."""
    batch = torch.export.Dim("batch", min=1, max=MAX_BATCH)
    dyn = {name: {0: batch} for name in input_names(len(example) > 5)}
    with torch.no_grad(), quiet_torchscript():
        return torch.export.export(module.eval(), example, dynamic_shapes=dyn)


def save_pt2(ep: torch.export.ExportedProgram, path: str | Path, sidecar_json: str) -> None:
    path = Path(path)
    tmp = path.with_name(f".{path.stem}.partial.pt2")  # torch.export wants the .pt2 suffix
    try:
        torch.export.save(ep, str(tmp), extra_files={"s2r_policy.json": sidecar_json})
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def load_pt2(path: str | Path) -> nn.Module:
    return torch.export.load(str(path)).module()
