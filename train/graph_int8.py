"""What INT8 does to a bundle's paper graph (features, four classifiers, fusion): static quantisation
(QDQ, calibrated on training images at the working size) per channel and per tensor, timed beside
the float32 graph on one thread, and the share of cells whose labels (each classifier's and the
fused map at the bundle's threshold) stay as the float32 graph gives them on held-out images.

The quantised graphs are written beside the report, never into the bundle.

Example:
    python train/graph_int8.py --model litchi_torch/models/default \\
        --calibrate yisama_lychee:train@~0/4 --data yisama_lychee:train@0/4 --out int8_graph/
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
from detector_int8 import _cpu
from onnxruntime.quantization import CalibrationDataReader, QuantFormat, QuantType, quantize_static
from onnxruntime.quantization.shape_inference import quant_pre_process

from litchi_torch.commands.train import load_samples
from litchi_torch.evaluation.bench import median_ms
from litchi_torch.feature_maps import FEATURE_NAMES
from litchi_torch.io import read_image, write_json
from litchi_torch.runtime.bundle import read_manifest
from litchi_torch.runtime.coordinates import working_image
from litchi_torch.sessions import make_session


def _inputs(paths: list[str], cfg) -> list[dict[str, np.ndarray]]:
    """The graph's inputs: each image at the working size, ``(1, 3, h, w)`` in [0, 1]."""
    out = []
    for p in paths:
        work, _ = working_image(read_image(p), cfg)
        out.append({"rgb": np.ascontiguousarray(work.transpose(2, 0, 1)[None], np.float32) / np.float32(255)})
    return out


class _Reader(CalibrationDataReader):
    def __init__(self, inputs: list[dict[str, np.ndarray]]) -> None:
        self.it = iter(inputs)

    def get_next(self) -> dict | None:
        return next(self.it, None)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", type=Path, required=True, help="a bundle")
    ap.add_argument("--calibrate", nargs="+", required=True, help="training images the activations are calibrated on")
    ap.add_argument("--images", type=int, default=16, help="how many of them (default 16)")
    ap.add_argument("--data", nargs="+", required=True, help="held-out images the labels are compared on")
    ap.add_argument("--out", type=Path, required=True, help="folder for the quantised graphs and report.json")
    ap.add_argument("--repeat", type=int, default=15, help="timed runs on a 640x480 image (default 15)")
    args = ap.parse_args()
    cfg = read_manifest(args.model, FEATURE_NAMES).config
    threshold = cfg.classifiers.probability_threshold
    args.out.mkdir(parents=True, exist_ok=True)
    prepared = args.out / "model_prepared.onnx"
    quant_pre_process(str(args.model / "model.onnx"), str(prepared), skip_symbolic_shape=True)
    calib = _inputs([s.image_path for s in load_samples(args.calibrate, lenient=False)[: args.images]], cfg)
    held = _inputs([s.image_path for s in load_samples(args.data, lenient=False)], cfg)
    image = {"rgb": np.random.default_rng(0).random((1, 3, 480, 640), np.float32)}
    base = make_session((args.model / "model.onnx").read_bytes(), 1)
    reference = [base.run(None, x) for x in held]
    rows = {}
    for name, per_channel in (("float32", None), ("int8 per channel", True), ("int8 per tensor", False)):
        session = base
        if per_channel is not None:
            path = args.out / f"model_int8_{'channel' if per_channel else 'tensor'}.onnx"
            quantize_static(
                str(prepared),
                str(path),
                _Reader(calib),
                quant_format=QuantFormat.QDQ,
                per_channel=per_channel,
                activation_type=QuantType.QUInt8,
                weight_type=QuantType.QInt8,
            )
            session = make_session(path.read_bytes(), 1)
        same = [
            [float(((a > threshold) == (b > threshold)).mean()) for a, b in zip(ref, session.run(None, x), strict=True)]
            for ref, x in zip(reference, held, strict=True)
        ]
        classifiers, fused = np.mean([s[0] for s in same]), np.mean([s[1] for s in same])
        rows[name] = {
            "ms_640x480": round(median_ms(lambda: session.run(None, image), repeat=args.repeat), 1),
            "same_labels": classifiers,
        }
        rows[name]["same_fused_labels"] = fused
        print(f"{name}: {rows[name]['ms_640x480']} ms, labels as float32: {classifiers:.4f}, fused {fused:.4f}")
    cpu = _cpu()
    print(f"CPU: {cpu['name']} ({', '.join(cpu['int8_instructions'])})")
    write_json(args.out / "report.json", {"cpu": cpu, "rows": rows})


if __name__ == "__main__":
    main()
