"""The OpenCV + scikit-learn reference of `litchi bench pipeline --reference`: its features against the
extractor, its scikit-learn classifiers against the bundle's, and the benchmark rows it adds."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from litchi_torch.classifiers.bank import ClassifierBank
from litchi_torch.config import load_config
from litchi_torch.data.synthetic import render_scene
from litchi_torch.evaluation.pipeline_bench import REFERENCE, bench_pipeline
from litchi_torch.evaluation.reference_pipeline import ReferencePipeline, reference_features
from litchi_torch.feature_maps import FEATURE_NAMES
from litchi_torch.features.extractor import FeatureExtractor
from litchi_torch.runtime.bundle import DEFAULT_BUNDLE

pytest.importorskip("sklearn")


@pytest.fixture(scope="module")
def scene() -> np.ndarray:
    return render_scene(seed=3, condition="SFN", size=(320, 240)).left


def test_features_follow_the_extractor(scene) -> None:
    """Affine colour components and contrast are the same window means; the rest are the same
    definitions computed another way (hard arg-max, every pixel), so they agree closely, not exactly."""
    cfg = load_config()
    ours = FeatureExtractor(cfg.features).raw(torch.from_numpy(scene).permute(2, 0, 1)[None].float() / 255)[0].numpy()
    ref = reference_features(scene, cfg)
    assert ref.shape == ours.shape and ref.dtype == np.float32
    inner = (slice(6, -6), slice(6, -6))  # away from the borders, which each pads its own way
    for k, name in enumerate(FEATURE_NAMES):
        a, b = ours[k][inner].ravel(), ref[k][inner].ravel()
        if name in ("r_minus_b", "intensity", "cb"):
            np.testing.assert_allclose(b, a, atol=1e-4)
        elif name == "contrast":
            np.testing.assert_allclose(b, a, atol=0.05)
        else:
            floor = {"b_star": 0.99, "coarseness": 0.8, "directionality": 0.95, "roughness": 0.95}.get(name, 0.4)
            assert np.corrcoef(a, b)[0, 1] >= floor, name


def test_sklearn_classifiers_hold_the_bundles_parameters(scene) -> None:
    """On the same standardised features, GaussianNB, LinearSVC and the MLP give the bundle's labels;
    the kNN votes per cell where the bundle's votes on 2x2 cell means (its grid step)."""
    cfg = load_config()
    ref = ReferencePipeline(DEFAULT_BUNDLE, _Calibration(), _Calibration(), cfg)
    state = torch.load(DEFAULT_BUNDLE / "state.pt", map_location="cpu", weights_only=True)
    bank = ClassifierBank.from_payload(state["bank"])
    x = (reference_features(scene, cfg) - ref.mean) / ref.std
    with torch.no_grad():
        ours = bank(torch.from_numpy(x)[None].float())[0].numpy() > 0.5
    labels = ref.predict(x)
    for k, name in enumerate(bank.names):
        agree = float((labels[name] == ours[k]).mean())
        assert agree >= (0.95 if name == "knn" else 0.999), (name, agree)


def test_bench_adds_the_reference_and_its_speed_up() -> None:
    result = bench_pipeline((640, 480), [1], 1, DEFAULT_BUNDLE, reference=True)
    rows = {r["fusion"]: r for r in result["rows"]}
    assert REFERENCE in rows and list(rows[REFERENCE]) == list(rows["or"])
    assert rows[REFERENCE]["graph"] > 0 and rows[REFERENCE]["total"] >= rows[REFERENCE]["graph"]
    for fusion in ("or", "learned", "detector"):
        speed_up = result["speed-up"][f"{fusion}, 1 thread(s)"]
        assert speed_up == pytest.approx(rows[REFERENCE]["total"] / rows[fusion]["total"], rel=0.01)


def test_reference_rectifies_raw_views_and_works_at_the_working_size(tmp_path) -> None:
    """A 1280x960 pair is rectified at its own size and reduced to the 640x480 working size, as
    the runtime does, so the reference's grid is the runtime's."""
    from litchi_torch.data.synthetic import write_dataset
    from litchi_torch.io import read_image
    from litchi_torch.runtime.pipeline import StereoLocator, load_calibration

    write_dataset(tmp_path, 1, seed=1000, condition="SFN", size=(1280, 960))
    scene = tmp_path / "scenes" / "0000"
    locator = StereoLocator.from_bundle(DEFAULT_BUNDLE, load_calibration(tmp_path / "calibration_true.yaml"))
    ref = ReferencePipeline(DEFAULT_BUNDLE, locator.calibration, locator.working_calibration, locator.recognizer.cfg)
    timing, outcome = ref.locate(read_image(scene / "left.png"), read_image(scene / "right.png"))
    assert all(label.shape == (120, 160) for label in outcome["labels"].values())
    assert timing["total"] >= timing["rectify"] > 0


class _Calibration:
    """Rectification maps of no change at 640x480, for a reference that is not asked to rectify."""

    image_size = (640, 480)

    def rectification_maps(self):
        grid = np.meshgrid(np.arange(640, dtype=np.float32), np.arange(480, dtype=np.float32))
        return grid[0], grid[1], grid[0], grid[1]
