"""ONNX export of the torch graphs (the dynamo exporter, opset 18, dynamic image size)."""

from __future__ import annotations

import contextlib
import io
import logging
import warnings
from pathlib import Path
from typing import Any

import torch

from litchi_torch.outputs import atomic_write

__all__ = ["OPSET", "export_onnx"]

OPSET = 18
#: The exporter's note on each node of the Python lines that made it. Dropped: it names the files
#: of the machine that exported (its install paths), so the same network exported from another
#: checkout would have other bytes and another digest, and a bundle would carry those paths.
STACK_TRACE = "pkg.torch.onnx.stack_trace"


def export_onnx(
    module: torch.nn.Module,
    example: torch.Tensor,
    path: str | Path | None = None,
    input_name: str = "rgb",
    output_names: list[str] | None = None,
    dynamic_hw: bool = True,
    min_size: int = 8,
    dynamic_batch: bool = False,
    multiple_of: int = 1,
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
        multiple_of: dynamic H and W are multiples of this (a network whose padding is constant
            only for such sizes then exports without size arithmetic).
    """
    module = module.eval()
    dims: dict[int, Any] = {}
    if dynamic_batch:
        dims[0] = torch.export.Dim(f"{input_name}_batch", min=1, max=1 << 20)
    if dynamic_hw:
        for axis, name in ((2, "height"), (3, "width")):
            dim = torch.export.Dim(f"{input_name}_{name}", min=max(1, min_size // multiple_of), max=8192 // multiple_of)
            dims[axis] = dim * multiple_of if multiple_of > 1 else dim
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
    proto = program.model_proto
    _drop_stack_traces(proto.graph)
    data = proto.SerializeToString()
    if path is not None:
        with atomic_write(path, "wb") as fh:
            fh.write(data)
    return data


def _drop_stack_traces(graph: Any) -> None:
    """Remove :data:`STACK_TRACE` from every node of an ONNX ``GraphProto``, its subgraphs' too."""
    for node in graph.node:
        kept = [p for p in node.metadata_props if p.key != STACK_TRACE]
        del node.metadata_props[:]
        node.metadata_props.extend(kept)
        for attr in node.attribute:
            for sub in ([attr.g] if attr.HasField("g") else []) + list(attr.graphs):
                _drop_stack_traces(sub)
