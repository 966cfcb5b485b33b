"""TorchScript artifact (for libtorch consumers): scripted, frozen-free, saved with the sidecar
JSON embedded as an extra file so the ``.pt`` alone is self-describing."""
from __future__ import annotations

import warnings
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator

import torch
import torch.nn as nn

from s2r.io import atomic_path


@contextmanager
def quiet_torchscript() -> Iterator[None]:
    """TorchScript is deprecated (torch >= 2.11) and says so on every script/trace/load; we
    ship it on purpose for libtorch, so silence exactly that warning here and nowhere else."""
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", category=DeprecationWarning, message=r".*(TorchScript|torch\.jit|torch\.export).*")
        warnings.filterwarnings("ignore", category=FutureWarning, message=r".*(TorchScript|torch\.jit).*")
        yield


def to_torchscript(module: nn.Module, example: tuple[torch.Tensor, ...]) -> tuple[torch.jit.ScriptModule, str]:
    """Script the module (keeps ``instruction_index`` and any control flow); fall back to
    tracing for policies TorchScript cannot compile. Returns (module, "script"|"trace")."""
    module = module.eval()
    with quiet_torchscript():
        try:
            return torch.jit.script(module), "script"
        except Exception as e:  # noqa: BLE001 - any compile failure means: trace instead
            script_error = f"{type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''}"
        with torch.no_grad(), warnings.catch_warnings():
            warnings.simplefilter("ignore", torch.jit.TracerWarning)
            traced = torch.jit.trace(module, example, check_trace=False)
        traced._s2r_script_error = script_error  # type: ignore[attr-defined]
        return traced, "trace"


def save_torchscript(sm: torch.jit.ScriptModule, path: str | Path, sidecar_json: str) -> None:
    with quiet_torchscript(), atomic_path(path) as tmp:
        torch.jit.save(sm, str(tmp), _extra_files={"s2r_policy.json": sidecar_json})


def load_torchscript(path: str | Path) -> torch.jit.ScriptModule:
    with quiet_torchscript():
        return torch.jit.load(str(path), map_location="cpu")
