"""``litchi export``: (re-)export a bundle's torch state to ONNX and check onnxruntime parity."""

from __future__ import annotations

import argparse
from pathlib import Path

#: The largest side of the parity check's image (px): a camera frame, not a memory test.
MAX_CHECK_SIDE = 4096


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--model", type=Path, required=True, help="the model bundle folder")
    parser.add_argument("--check-size", default="640x480", help="image size WxH of the parity check (default 640x480)")


def run(args: argparse.Namespace) -> int:
    import numpy as np
    import torch

    from litchi_torch.errors import BundleError, InputError
    from litchi_torch.outputs import atomic_write
    from litchi_torch.runtime.bundle import GRAPH, write_manifest
    from litchi_torch.sessions import make_session
    from litchi_torch.training.export import export_onnx
    from litchi_torch.training.model import load_model

    try:
        w, h = (int(v) for v in args.check_size.lower().split("x"))
    except ValueError:
        raise InputError(f"--check-size must look like 640x480, got '{args.check_size}'") from None
    net, manifest = load_model(args.model, check_graph=False)  # a new graph is written, and its digest
    window = manifest.window
    if not (window <= w <= MAX_CHECK_SIDE and window <= h <= MAX_CHECK_SIDE):
        raise InputError(f"--check-size sides must be {window} to {MAX_CHECK_SIDE} px, got {w}x{h}")
    data = export_onnx(net, torch.rand(1, 3, 120, 160), None, output_names=["probs", "fused"], min_size=window)
    rgb = torch.rand(1, 3, h, w, generator=torch.Generator().manual_seed(0))
    got = make_session(data).run(None, {"rgb": rgb.numpy()})
    with torch.no_grad():
        want = [t.numpy() for t in net(rgb)]
    err = max(float(np.abs(a - b).max()) for a, b in zip(got, want))
    if err > 1e-3:  # the bundle keeps its graph
        raise BundleError(
            f"onnxruntime disagrees with torch by {err:.2e}; {args.model / GRAPH} is left as it was; "
            "please report this bundle"
        )
    with atomic_write(args.model / GRAPH, "wb") as fh:
        fh.write(data)
    write_manifest(args.model, manifest)
    print(f"exported {args.model / GRAPH}; onnxruntime vs torch at {w}x{h}: max |diff| {err:.2e}")
    return 0
