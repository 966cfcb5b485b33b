"""ONNX artifact via the dynamo exporter (from the ExportedProgram), run with onnxruntime."""
from __future__ import annotations

import contextlib
import io
import logging
import warnings
from pathlib import Path
from typing import Sequence

import numpy as np
import torch

from s2r.export.deploy import INPUT_NAMES, input_names
from s2r.io import atomic_path


@contextlib.contextmanager
def _quiet_exporter():
    """The exporter prints progress and warns about optional torchvision ops; keep the user's
    terminal for our own report (errors still raise)."""
    loggers = [logging.getLogger(n) for n in ("torch.onnx", "torch.onnx._internal", "onnxscript", "onnx_ir")]
    levels = [lg.level for lg in loggers]
    for lg in loggers:
        lg.setLevel(logging.ERROR)
    try:
        with warnings.catch_warnings(), contextlib.redirect_stdout(io.StringIO()):
            warnings.simplefilter("ignore")
            yield
    finally:
        for lg, lv in zip(loggers, levels):
            lg.setLevel(lv)


def save_onnx(ep: torch.export.ExportedProgram, path: str | Path, use_depth: bool = False) -> None:
    with _quiet_exporter(), atomic_path(path) as tmp:
        prog = torch.onnx.export(ep, input_names=input_names(use_depth), output_names=["action"], dynamo=True)
        prog.save(str(tmp))


class OrtPolicy:
    """onnxruntime session with the deploy module's positional call signature."""

    def __init__(self, path: str | Path, threads: int = 1) -> None:
        import onnxruntime as ort

        so = ort.SessionOptions()
        so.intra_op_num_threads = threads
        so.inter_op_num_threads = 1
        so.log_severity_level = 3
        self.session = ort.InferenceSession(str(path), so, providers=["CPUExecutionProvider"])
        self.inputs = [i.name for i in self.session.get_inputs()]

    def __call__(self, *args: torch.Tensor | np.ndarray) -> np.ndarray:
        names = list(INPUT_NAMES) + ["depth"]
        feed = {n: (a.numpy() if isinstance(a, torch.Tensor) else a) for n, a in zip(names, args)}
        return self.session.run(None, {n: feed[n] for n in self.inputs})[0]

    @property
    def input_shapes(self) -> dict[str, Sequence]:
        return {i.name: i.shape for i in self.session.get_inputs()}
