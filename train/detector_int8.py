"""What INT8 does to a bundle's fruit detector: static quantisation (QDQ, calibrated on training
images) per channel and per tensor, timed beside the float32 graph on one thread, and the fruit F1
of each on held-out images at the bundle's threshold.

The quantised graphs are written beside the report, never into the bundle.

Example:
    python train/detector_int8.py --model b_det0 --calibrate yisama_lychee:train@~0/4 \\
        --data yisama_lychee:train@0/4 --out int8/
"""

from __future__ import annotations

import argparse
import platform
from pathlib import Path

import numpy as np
from onnxruntime.quantization import CalibrationDataReader, QuantFormat, QuantType, quantize_static
from onnxruntime.quantization.shape_inference import quant_pre_process

from litchi_torch.commands.train import load_samples
from litchi_torch.config import Config
from litchi_torch.evaluation.bench import median_ms
from litchi_torch.feature_maps import FEATURE_NAMES
from litchi_torch.io import read_image, write_json
from litchi_torch.recognition.detector import DETECTOR_MODEL_FILE, INPUT, Detector, detector_input, read_detector
from litchi_torch.runtime.bundle import read_manifest
from litchi_torch.training.detector.bundle import held_out_f1


class _Images(CalibrationDataReader):
    """The detector's inputs of some training images, one at a time."""

    def __init__(self, paths: list[Path], max_side_px: int) -> None:
        self.inputs = iter([{INPUT: detector_input(read_image(p), max_side_px)[0]} for p in paths])

    def get_next(self) -> dict | None:
        return next(self.inputs, None)


def _cpu() -> dict[str, object]:
    """The CPU's name and the vector instruction sets INT8 kernels use, from /proc/cpuinfo."""
    info = {"name": platform.processor() or platform.machine(), "int8_instructions": []}
    try:
        text = Path("/proc/cpuinfo").read_text()
    except OSError:
        return info
    for line in text.splitlines():
        key, _, value = line.partition(":")
        if key.strip() == "model name":
            info["name"] = value.strip()
        elif key.strip() == "flags":
            wanted = ("avx2", "avx512f", "avx512_vnni", "avx_vnni", "amx_int8")
            info["int8_instructions"] = [f for f in wanted if f in value.split()]
            break
    return info


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", type=Path, required=True, help="a bundle with a detector")
    ap.add_argument("--calibrate", nargs="+", required=True, help="training images the activations are calibrated on")
    ap.add_argument("--images", type=int, default=32, help="how many of them (default 32)")
    ap.add_argument("--data", nargs="+", required=True, help="held-out images with per-fruit truth")
    ap.add_argument("--out", type=Path, required=True, help="folder for the quantised graphs and report.json")
    ap.add_argument("--repeat", type=int, default=15, help="timed runs on a 640x480 image (default 15)")
    args = ap.parse_args()
    cfg: Config = read_manifest(args.model, FEATURE_NAMES).config
    side = cfg.recognition.detector.max_side_px
    base = read_detector(args.model, threads=1)
    args.out.mkdir(parents=True, exist_ok=True)
    prepared = args.out / "detector_prepared.onnx"
    # The symbolic pass cannot follow the graph's size arithmetic; ONNX shape inference and the optimiser can.
    quant_pre_process(str(args.model / DETECTOR_MODEL_FILE), str(prepared), skip_symbolic_shape=True)
    calib = [s.image_path for s in load_samples(args.calibrate, lenient=False)[: args.images]]
    held_out = load_samples(args.data, lenient=False)
    image = np.random.default_rng(0).integers(0, 256, (480, 640, 3), np.uint8)
    rows = {}
    for name, per_channel in (("float32", None), ("int8 per channel", True), ("int8 per tensor", False)):
        if per_channel is None:
            det = base
        else:
            path = args.out / f"detector_int8_{'channel' if per_channel else 'tensor'}.onnx"
            quantize_static(
                str(prepared),
                str(path),
                _Images(calib, side),
                quant_format=QuantFormat.QDQ,
                per_channel=per_channel,
                activation_type=QuantType.QUInt8,
                weight_type=QuantType.QInt8,
                # The convolutions only: the decoding after them puts probabilities and pixel
                # coordinates into one tensor, which one 8-bit scale cannot hold.
                op_types_to_quantize=["Conv"],
            )
            det = Detector(path.read_bytes(), base.threshold, threads=1)
        f1 = held_out_f1(det, held_out, cfg)
        t = min(f1, key=lambda k: abs(k - base.threshold))
        rows[name] = {"ms_640x480": round(median_ms(lambda: det.maps(image, side), repeat=args.repeat), 1), **f1[t]}
        print(f"{name}: {rows[name]['ms_640x480']} ms, F1 {rows[name]['f1']:.3f} at {t:g}", flush=True)
    cpu = _cpu()
    print(f"CPU: {cpu['name']} ({', '.join(cpu['int8_instructions'])})")
    write_json(args.out / "report.json", {"cpu": cpu, "rows": rows})


if __name__ == "__main__":
    main()
