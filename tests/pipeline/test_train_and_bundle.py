"""Training, the model bundle, ONNX parity of the whole graph, and the torch-free runtime."""

from __future__ import annotations

import hashlib
import json
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from litchi_torch.config import load_config
from litchi_torch.data.datasets import load_dataset
from litchi_torch.errors import BundleError, DataError
from litchi_torch.feature_maps import FEATURE_NAMES
from litchi_torch.io import read_image, read_json, write_json
from litchi_torch.runtime.bundle import REPORT, read_manifest
from litchi_torch.runtime.recognizer import Recognizer
from litchi_torch.training.classifiers import train_model
from litchi_torch.training.export import export_onnx
from litchi_torch.training.model import load_model


def test_training_report_and_determinism(trained, synthetic_sets, small_config) -> None:
    result, bundle = trained
    report = result.report
    # The bundle carries it, written before the bundle's move into place, as the manifest's training.
    written = read_json(bundle / REPORT)
    assert (
        written == read_json(bundle / "manifest.json")["training"]
        and written["heldout_patches"].keys() == report["heldout_patches"].keys()
    )
    assert set(report["heldout_patches"]) >= {"bayes", "knn", "bp", "svm", "fusion_or", "fusion_vote", "fusion_learned"}
    # Synthetic fruit are easy to tell from leaves: every classifier must do far better than chance.
    assert all(v["accuracy"] > 0.8 for v in report["heldout_patches"].values()), report["heldout_patches"]
    # The hard negatives join the training part only; the held-out patches stay balanced.
    mined = report["patches"]["kinds"]["hard_negative"]
    # 30 asked for at 60 + 60 patches, scaled down with the patch shortfall.
    assert 0 < mined <= round(30 * report["patches"]["all"]["background"] / 60)
    assert report["patches"]["train"]["background"] == report["patches"]["train"]["fruit"] + mined
    assert report["patches"]["heldout"]["background"] == report["patches"]["heldout"]["fruit"]
    again = train_model(load_dataset(str(synthetic_sets["train"])), small_config)
    rgb = torch.rand(1, 3, 64, 80, generator=torch.Generator().manual_seed(0))
    with torch.no_grad():
        for a, b in zip(result.net(rgb), again.net(rgb)):
            torch.testing.assert_close(a, b, atol=0, rtol=0)


def test_bundle_round_trip_and_onnx_parity(trained) -> None:
    result, bundle = trained
    net, manifest = load_model(bundle)
    assert manifest.feature_names == list(FEATURE_NAMES) and manifest.stride == 4
    rec = Recognizer(bundle)
    for h, w in [(120, 160), (200, 264)]:
        rgb = torch.rand(1, 3, h, w, generator=torch.Generator().manual_seed(h))
        with torch.no_grad():
            want = [t.numpy() for t in result.net(rgb)]
            loaded = [t.numpy() for t in net(rgb)]
        got = rec.session.run(None, {"rgb": rgb.numpy()})
        for a, b, c in zip(got, want, loaded):
            np.testing.assert_allclose(a, b, atol=1e-4)
            np.testing.assert_array_equal(b, c)


def test_bundle_errors(trained, tmp_path) -> None:
    _, bundle = trained
    with pytest.raises(BundleError, match="not found"):
        read_manifest(tmp_path / "nothing")
    manifest = json.loads((bundle / "manifest.json").read_text())
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / "model.onnx").write_bytes((bundle / "model.onnx").read_bytes())
    write_json(bad / "manifest.json", {**manifest, "feature_names": manifest["feature_names"][:9]})
    with pytest.raises(BundleError, match="differ from this code"):
        read_manifest(bad, FEATURE_NAMES)
    write_json(
        bad / "manifest.json", {**manifest, "config": {**manifest["config"], "features": {"window": 36, "stride": 5}}}
    )
    with pytest.raises(BundleError, match="retrain"):
        read_manifest(bad, FEATURE_NAMES)


@pytest.mark.parametrize(
    "graph, message",
    [
        (b"", "onnxruntime cannot load it as an ONNX graph"),
        (bytes(range(256)) * 4, "onnxruntime cannot load it as an ONNX graph"),
        ("truncated", "onnxruntime cannot load it as an ONNX graph"),
        ("another", "has inputs ['x'], not ['rgb']: it is another graph"),
    ],
)
def test_a_damaged_graph_is_a_bundle_error(graph, message, trained, tmp_path) -> None:
    """An empty, foreign, truncated or swapped model.onnx is refused by its digest; and when the
    manifest records the damaged file's own digest, when onnxruntime opens it."""
    _, bundle = trained
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / "manifest.json").write_bytes((bundle / "manifest.json").read_bytes())
    data = (bundle / "model.onnx").read_bytes()
    if graph == "truncated":
        graph = data[: len(data) // 2]
    elif graph == "another":
        export_onnx(torch.nn.Conv2d(3, 1, 1), torch.zeros(1, 3, 8, 8), bad / "x.onnx", input_name="x")
        graph = (bad / "x.onnx").read_bytes()
    (bad / "model.onnx").write_bytes(graph)
    with pytest.raises(BundleError, match=r"bad/model.onnx is not the file this bundle's manifest was written with"):
        Recognizer(bad)
    manifest = read_json(bad / "manifest.json")
    manifest["files"]["model.onnx"] = hashlib.sha256(graph).hexdigest()
    write_json(bad / "manifest.json", manifest)
    with pytest.raises(BundleError, match=re.escape(message)):
        Recognizer(bad)


def test_a_bundle_proves_its_files(trained, tmp_path) -> None:
    """The manifest records each file's SHA-256: a graph or state copied from another bundle is a
    one-line error that names the file; a manifest without digests (an earlier version) says how
    to record them, and ``litchi export`` does, after which the bundle loads."""
    from litchi_torch.cli import main

    _, bundle = trained
    manifest = read_json(bundle / "manifest.json")
    assert set(manifest["files"]) == {"model.onnx", "state.pt"}
    assert manifest["files"]["state.pt"] == hashlib.sha256((bundle / "state.pt").read_bytes()).hexdigest()
    copy = tmp_path / "copy"
    shutil.copytree(bundle, copy)
    (copy / "state.pt").write_bytes((copy / "state.pt").read_bytes() + b"\0")
    with pytest.raises(BundleError, match=r"copy/state.pt is not the file this bundle's manifest was written with"):
        load_model(copy)
    shutil.copy(bundle / "state.pt", copy / "state.pt")
    del manifest["files"]
    write_json(copy / "manifest.json", manifest)
    with pytest.raises(BundleError, match=r"records no digest of model.onnx .*run `litchi export --model .*copy`"):
        Recognizer(copy)
    assert main(["export", "--model", str(copy)]) == 0
    assert set(read_json(copy / "manifest.json")["files"]) == {"model.onnx", "state.pt"}
    Recognizer(copy)


def test_training_data_errors() -> None:
    with pytest.raises(DataError, match="empty"):
        train_model([], load_config())


def test_runtime_runs_without_torch(trained, synthetic_sets) -> None:
    """The deployment path (detect, and locate: rectify, recognise, match, triangulate) imports and
    runs with torch and kornia absent."""
    _, bundle = trained
    scene = synthetic_sets["test"] / "scenes" / "0000"
    calib = synthetic_sets["test"] / "calibration_true.yaml"
    out = Path(bundle).parent
    code = f"""
import sys
for name in ("torch", "kornia", "torchvision"):
    sys.modules[name] = None
from litchi_torch.cli import main
rc = main(["detect", {str(scene / "left.png")!r}, "--model", {str(bundle)!r}, "--out", {str(out / "torchfree.json")!r}])
rc |= main(["locate", {str(scene / "left.png")!r}, {str(scene / "right.png")!r}, "--calib", {str(calib)!r},
            "--model", {str(bundle)!r}, "--out", {str(out / "torchfree_locate.json")!r}])
sys.exit(rc)
"""
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert "fruit" in proc.stdout and "clusters in" in proc.stdout
    doc = json.loads((out / "torchfree.json").read_text())
    assert (
        doc["schema"] == "litchi_torch.results" and doc["images"][0]["width"] == read_image(scene / "left.png").shape[1]
    )
    pair = json.loads((out / "torchfree_locate.json").read_text())["pairs"][0]
    assert any(m["xyz_mm"] is not None for m in pair["matches"])


@pytest.mark.parametrize(
    "classifiers",
    [["svm", "bp", "knn", "bayes"], ["bayes", "knn"], ["bayes", "knn", "bp", "svm", "x", "y", "z"], "bayes", None],
)
def test_a_manifest_with_other_classifiers_is_refused(classifiers, trained, tmp_path) -> None:
    """The graph's maps are in one order: a reordered, shortened, longer or mistyped list is refused."""
    _, bundle = trained
    bad = shutil.copytree(bundle, tmp_path / "bad")
    manifest = json.loads((bad / "manifest.json").read_text())
    manifest["classifiers"] = classifiers
    (bad / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(BundleError, match="'classifiers' must be"):
        Recognizer(bad)
