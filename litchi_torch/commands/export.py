"""``litchi export``: (re-)export a bundle's torch state to ONNX and check onnxruntime parity."""

from __future__ import annotations

import argparse
from pathlib import Path

HELP = "export a model bundle's graph to ONNX for the torch-free runtime"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--model", type=Path, required=True, help="the model bundle folder")
    parser.add_argument("--check-size", default="640x480", help="image size WxH of the parity check (default 640x480)")


def run(args: argparse.Namespace) -> int:
    import numpy as np
    import torch

    from ..bundle import GRAPH
    from ..errors import BundleError, InputError
    from ..export import export_onnx
    from ..model import load_model
    from ..runtime.session import make_session

    try:
        w, h = (int(v) for v in args.check_size.lower().split("x"))
    except ValueError:
        raise InputError(f"--check-size must look like 640x480, got '{args.check_size}'") from None
    net, manifest = load_model(args.model)
    window = manifest.window
    if w < window or h < window:
        raise InputError(f"--check-size must be at least {window}x{window}")
    data = export_onnx(net, torch.rand(1, 3, 120, 160), args.model / GRAPH, output_names=["probs", "fused"], min_size=window)
    rgb = torch.rand(1, 3, h, w, generator=torch.Generator().manual_seed(0))
    got = make_session(data).run(None, {"rgb": rgb.numpy()})
    with torch.no_grad():
        want = [t.numpy() for t in net(rgb)]
    err = max(float(np.abs(a - b).max()) for a, b in zip(got, want))
    print(f"exported {args.model / GRAPH}; onnxruntime vs torch at {w}x{h}: max |diff| {err:.2e}")
    if err > 1e-3:
        raise BundleError(f"onnxruntime disagrees with torch by {err:.2e}; please report this bundle")
    return 0
