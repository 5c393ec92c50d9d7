"""ONNX export of the torch graphs (the dynamo exporter, opset 18, dynamic image size)."""

from __future__ import annotations

import contextlib
import io
import logging
import warnings
from pathlib import Path
from typing import Any

import torch

from .io import atomic_write

__all__ = ["OPSET", "export_onnx"]

OPSET = 18


def export_onnx(
    module: torch.nn.Module,
    example: torch.Tensor,
    path: str | Path | None = None,
    input_name: str = "rgb",
    output_names: list[str] | None = None,
    dynamic_hw: bool = True,
    min_size: int = 8,
    dynamic_batch: bool = False,
) -> bytes:
    """Export ``module(example)`` to ONNX and return the serialised model (also written to ``path``).

    Args:
        module: the graph; exported in eval mode.
        example: a ``(B, C, H, W)`` input; H and W at least twice ``min_size`` so the tracer keeps
            them symbolic.
        path: where to write the ``.onnx`` file (atomically), or ``None``.
        input_name: name of the single input.
        output_names: names of the outputs.
        dynamic_hw: make H and W dynamic (else the example's size is frozen).
        min_size: the smallest H and W the graph accepts.
        dynamic_batch: make B dynamic (the example needs B >= 2 so the tracer keeps it symbolic).
    """
    module = module.eval()
    dims: dict[int, Any] = {}
    if dynamic_batch:
        dims[0] = torch.export.Dim(f"{input_name}_batch", min=1, max=1 << 20)
    if dynamic_hw:
        dims[2] = torch.export.Dim(f"{input_name}_height", min=min_size, max=8192)
        dims[3] = torch.export.Dim(f"{input_name}_width", min=min_size, max=8192)
    dynamic_shapes = (dims,) if dims else None
    # The exporter is chatty (progress lines, optional-package notices); keep the user's terminal clean.
    with warnings.catch_warnings(), contextlib.redirect_stdout(io.StringIO()):
        warnings.simplefilter("ignore")
        logging.getLogger("torch.onnx").setLevel(logging.ERROR)
        program = torch.onnx.export(
            module,
            (example,),
            dynamo=True,
            opset_version=OPSET,
            external_data=False,
            input_names=[input_name],
            output_names=output_names,
            dynamic_shapes=dynamic_shapes,
            verbose=False,
        )
    data = program.model_proto.SerializeToString()
    if path is not None:
        with atomic_write(path, "wb") as fh:
            fh.write(data)
    return data
