"""The model shipped in the package: present, within its size, fitted only on licensed data with
its inputs recorded, loaded torch-free when no bundle is named, and finding fruit on real photos."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from litchi_torch.io import read_json, write_image
from litchi_torch.runtime.bundle import DEFAULT_BUNDLE, GRAPH, STATE
from litchi_torch.runtime.recognizer import Recognizer

#: What the package may carry (issue: a default model of at most 25 MB).
MAX_MB = 25
#: The only real set whose licence lets a shipped model be fitted on it.
LICENSED = ("yisama_lychee:",)


def test_the_packaged_model_is_whole_and_small() -> None:
    files = {p.name: p.stat().st_size for p in DEFAULT_BUNDLE.iterdir()}
    assert {"manifest.json", GRAPH, STATE, "detector.json", "detector.onnx"} <= set(files)
    assert sum(files.values()) <= MAX_MB * 2**20
    Recognizer()  # digests checked: the graph and the detector are the ones their records name


def test_it_is_fitted_on_licensed_data_only_and_records_its_inputs() -> None:
    training = read_json(DEFAULT_BUNDLE / "manifest.json")["training"]
    detector = read_json(DEFAULT_BUNDLE / "detector.json")
    for names in (training["data"], detector["data"], ["yisama_lychee:train@0/4"]):
        assert names and all(n.startswith(LICENSED) for n in names), names
    for digest in (training["data_digest"], detector["data_digest"], detector["held_out_digest"]):
        assert len(digest) == 64 and int(digest, 16) >= 0
    assert detector["recipe"]["seed"] == 0 and detector["held_out_images"] > 0


def test_detect_without_a_model_uses_it_torch_free(tmp_path) -> None:
    image = np.full((240, 320, 3), (40, 110, 40), np.uint8)  # foliage green, nothing on it
    write_image(tmp_path / "leaves.png", image)
    code = f"""
import sys
for name in ("torch", "kornia", "torchvision"):
    sys.modules[name] = None
from litchi_torch.cli import main
sys.exit(main(["detect", {str(tmp_path / "leaves.png")!r}, "--out", {str(tmp_path / "r.json")!r}]))
"""
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    record = json.loads((tmp_path / "r.json").read_text())["images"][0]
    assert record["fusion"] == "detector" and record["fruit"] == []


@pytest.mark.realdata
def test_it_finds_the_fruit_of_real_photographs(shared_set) -> None:
    """On ten yisama test photographs (a report split: a smoke check here, the figures are in the
    model card), fruit F1 at IoU 0.5 well above chance."""
    from litchi_torch.data.datasets import load_dataset
    from litchi_torch.evaluation.metrics import detection_metrics, fruit_boxes
    from litchi_torch.io import read_image

    shared_set("litchi", "yisama_lychee")
    samples = load_dataset("yisama_lychee", "test")[:10]
    rec = Recognizer()
    found = [rec.recognise(read_image(s.image_path)) for s in samples]
    boxes, scores = zip(*(fruit_boxes(r.fruit, r.image_size[::-1]) for r in found))
    assert detection_metrics(boxes, scores, [s.fruit_boxes for s in samples])["f1"] > 0.7
