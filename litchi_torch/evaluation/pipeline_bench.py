"""``litchi bench pipeline``: one whole stereo pair (rectify, graph, post-processing, NCC matching)
on a synthetic 640x480 scene, per fusion and thread count (medians after warm-up): ``or`` and
``learned``, ``judge`` when the bundle has a judge of candidates and ``detector`` when it has a
detector."""

from __future__ import annotations

import statistics
import tempfile
from pathlib import Path

from litchi_torch.errors import InputError

__all__ = ["bench_pipeline"]


def bench_pipeline(
    size: tuple[int, int], threads: list[int], repeat: int, model: Path | None, overrides: dict | None = None
) -> dict:
    """Stage medians (ms) of :class:`~litchi_torch.runtime.pipeline.StereoLocator` on a rendered pair, the
    bundle's configuration replaced where ``overrides`` (``{section: {key: value}}``) says."""
    from litchi_torch.data.synthetic import write_dataset
    from litchi_torch.evaluation.bench import torch_threads
    from litchi_torch.io import read_image
    from litchi_torch.recognition.detector import DETECTOR_FILE
    from litchi_torch.recognition.judge.files import read_judge
    from litchi_torch.runtime.pipeline import StereoLocator, load_calibration

    if model is None:
        raise InputError(
            "the pipeline benchmark needs a bundle: pass --model BUNDLE (e.g. litchi_torch/models/default)"
        )
    if size not in ((640, 480), (1280, 960)):
        raise InputError("the pipeline benchmark renders the paper's rig: --size 640x480 or 1280x960")
    fusions = ("or", "learned", *(("judge",) if read_judge(model) is not None else ()))
    fusions += ("detector",) if (Path(model) / DETECTOR_FILE).is_file() else ()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        write_dataset(tmp, 1, seed=1000, condition="SFP", size=size)
        scene = Path(tmp) / "scenes" / "0000"
        left, right = read_image(scene / "left.png"), read_image(scene / "right.png")
        calib = load_calibration(Path(tmp) / "calibration_true.yaml")
        for t in threads:
            for fusion in fusions:
                with torch_threads(t):
                    locator = StereoLocator.from_bundle(model, calib, threads=t, fusion=fusion, overrides=overrides)
                    for _ in range(3):
                        locator.locate(left, right)
                    runs = [locator.locate(left, right).timing_ms for _ in range(repeat)]
                med = {k: statistics.median(r[k] for r in runs) for k in runs[0]}
                rows.append({"fusion": fusion, "threads": t, **{k: round(v, 2) for k, v in med.items()}})
    return {
        "stage": "pipeline",
        "size": f"{size[0]}x{size[1]}",
        "rows": rows,
        "reference": "paper: 2.5 s per stereo pair (MATLAB, Core i5-2500)",
    }
