"""The fruit detector: targets and loss against numpy loops, decoding against a plain peak search,
gradcheck of the loss, the fit lowering its loss, onnxruntime parity of the exported graph, and the
training images' boxes on their pixels, re-lit or not."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest
import torch

from litchi_torch.data.annotations import Sample
from litchi_torch.io import write_image
from litchi_torch.nn.lite0 import Lite0
from litchi_torch.recognition.detector import decode_detections
from litchi_torch.sessions import make_session
from litchi_torch.training.detector.bundle import choose_threshold, export_detector
from litchi_torch.training.detector.data import TrainingImages, mirrored, mosaic, training_images
from litchi_torch.training.detector.fit import cache_taps, fit_heads, fit_square, predict
from litchi_torch.training.detector.net import STRIDE, FruitDetector, decode_outputs
from litchi_torch.training.detector.targets import ALPHA, BETA, centre_targets, detector_loss, focal_loss

BOXES = np.array([[10.0, 12.0, 42.0, 40.0], [60.0, 8.0, 76.0, 26.0], [61.0, 9.0, 75.0, 25.0]])


def test_centre_targets_match_a_loop() -> None:
    t = centre_targets(BOXES, (8, 12))
    # fruit 0: centre (26, 26) px -> cell (3, 3), offset (0.25, 0.25), 4 x 3.5 cells
    assert t["mask"].sum() == 2 and t["mask"][3, 3] and t["mask"][2, 8]
    np.testing.assert_allclose(t["offset"][:, 3, 3], [0.25, 0.25], atol=1e-6)
    np.testing.assert_allclose(t["size"][:, 3, 3], np.log([4.0, 3.5]), atol=1e-6)
    # fruits 1 and 2 share cell (2, 8): the larger (1) keeps it
    np.testing.assert_allclose(t["size"][:, 2, 8], np.log([2.0, 2.25]), atol=1e-6)
    want = np.zeros((8, 12))
    for x0, y0, x1, y1 in BOXES:
        bw, bh = (x1 - x0) / STRIDE, (y1 - y0) / STRIDE
        j, i = int((x0 + x1) / 2 / STRIDE), int((y0 + y1) / 2 / STRIDE)
        sigma = max(0.5, (bw + bh) / 12)
        for r in range(8):
            for c in range(12):
                want[r, c] = max(want[r, c], math.exp(-((c - j) ** 2 + (r - i) ** 2) / (2 * sigma**2)))
    np.testing.assert_allclose(t["heat"], want, atol=1e-6)


def test_focal_loss_matches_a_loop_and_gradcheck() -> None:
    gen = torch.Generator().manual_seed(0)
    logits = torch.randn(2, 1, 5, 6, generator=gen, dtype=torch.float64)
    heat = torch.rand(2, 1, 5, 6, generator=gen, dtype=torch.float64) * 0.9
    heat[0, 0, 1, 2] = heat[1, 0, 4, 5] = heat[1, 0, 0, 0] = 1.0
    total, n = 0.0, 0
    for z, y in zip(logits.flatten().tolist(), heat.flatten().tolist()):
        p = 1 / (1 + math.exp(-z))
        if y >= 1:
            total += (1 - p) ** ALPHA * math.log(p)
            n += 1
        else:
            total += (1 - y) ** BETA * p**ALPHA * math.log(1 - p)
    assert float(focal_loss(logits, heat)) == pytest.approx(-total / n, rel=1e-10)
    assert torch.autograd.gradcheck(lambda z: focal_loss(z, heat), (logits.clone().requires_grad_(),))


def test_detector_loss_is_zero_on_a_perfect_output() -> None:
    t = {k: torch.from_numpy(v)[None] for k, v in centre_targets(BOXES, (8, 12)).items()}
    raw = torch.zeros(1, 5, 8, 12, dtype=torch.float64)
    raw[:, 0] = torch.where(t["heat"] >= 1, 30.0, -30.0)
    raw[:, 1:3] = t["size"]
    raw[:, 3:5] = torch.logit(t["offset"].double().clamp(1e-9, 1 - 1e-9))
    losses = detector_loss(raw, t)
    assert float(losses["size"]) < 1e-6 and float(losses["offset"]) < 1e-6 and float(losses["centre"]) < 1e-6


def test_decode_outputs_and_detections() -> None:
    raw = torch.full((1, 5, 6, 8), -8.0)
    raw[0, :, 2, 3] = torch.tensor([3.0, math.log(4.0), math.log(2.0), 0.0, 0.0])  # 32 x 16 px at (28, 20)
    raw[0, 0, 2, 4] = 1.0  # a weaker neighbour: not a peak
    raw[0, :, 5, 7] = torch.tensor([0.5, 0.0, 0.0, 0.0, 0.0])
    out = decode_outputs(raw)[0].numpy()
    assert out[0, 2, 3] == pytest.approx(1 / (1 + math.exp(-3)))
    np.testing.assert_allclose(out[1:, 2, 3], [32.0, 16.0, 28.0, 20.0], rtol=1e-6)
    boxes, scores = decode_detections(out, threshold=0.5)
    np.testing.assert_allclose(boxes, [[12.0, 12.0, 44.0, 28.0], [56.0, 40.0, 64.0, 48.0]], atol=1e-4)
    assert scores[0] > scores[1] and len(decode_detections(out, threshold=0.7)[0]) == 1
    twin = out.copy()
    twin[:, 2, 5] = out[:, 2, 3]
    twin[3, 2, 5] += 4.0  # a second peak 4 px to the right: the same fruit, suppressed
    twin[0, 2, 5] -= 0.01
    assert len(decode_detections(twin, threshold=0.5)[0]) == 2


def test_fit_square_keeps_boxes_on_their_pixels() -> None:
    image = np.zeros((60, 100, 3), np.uint8)
    image[10:20, 30:50] = 255
    out, boxes, scale = fit_square(image, np.array([[30.0, 10.0, 50.0, 20.0]]), 64)
    assert out.shape == (64, 64, 3) and scale == pytest.approx(0.64)
    x0, y0, x1, y1 = np.round(boxes[0]).astype(int)
    assert out[y0 + 1 : y1 - 1, x0 + 1 : x1 - 1].min() > 200 and out[40:].max() == 0


@pytest.fixture(scope="module")
def detector() -> FruitDetector:
    torch.manual_seed(0)
    return FruitDetector(Lite0().eval().requires_grad_(False), width=16)


def _squares(n: int) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """``n`` green 64 px squares, each with one red 16 px fruit, and their boxes."""
    rng = np.random.default_rng(0)
    images, boxes = [], []
    for _ in range(n):
        image = np.full((64, 64, 3), (40, 110, 40), np.uint8)
        x, y = rng.integers(8, 40, 2)
        image[y : y + 16, x : x + 16] = (200, 30, 40)
        images.append(image)
        boxes.append(np.array([[x, y, x + 16, y + 16]], float))
    return images, boxes


def test_fit_lowers_the_loss_on_cached_maps(detector: FruitDetector) -> None:
    images, boxes = _squares(4)
    taps = cache_taps(detector, images, progress=False)
    assert [t.dtype for t in taps] == [torch.float16] * 3 and taps[0].shape == (4, 40, 8, 8)
    (history,) = fit_heads(detector, taps, boxes, epochs=40, batch=2, lr=1e-2, seed=0, progress=False)
    assert history[-1]["total"] < 0.5 * history[0]["total"]
    assert predict(detector, images).shape == (4, 5, 8, 8)


def test_heads_fit_apart_and_average_their_raw_outputs() -> None:
    """Each head is fitted on its own loss from its own seed; the detector's raw output is their mean,
    and the first head is the one a single-head detector of the same seeds would fit."""
    images, boxes = _squares(4)
    backbone = Lite0().eval().requires_grad_(False)
    torch.manual_seed(0)
    two = FruitDetector(backbone, width=16, heads=2)
    torch.manual_seed(0)
    one = FruitDetector(backbone, width=16)
    taps = cache_taps(two, images, progress=False)
    histories = fit_heads(two, taps, boxes, epochs=3, batch=2, seed=5, progress=False)
    (alone,) = fit_heads(one, taps, boxes, epochs=3, batch=2, seed=5, progress=False)
    assert len(histories) == 2 and histories[0] == alone
    floats = [t.float() for t in taps]
    with torch.no_grad():
        first, second = (h(floats) for h in two.heads)
        torch.testing.assert_close(first, one.head(floats))
        torch.testing.assert_close(two.head(floats), (first + second) / 2)
    assert (first - second).abs().max() > 1e-3
    session = make_session(export_detector(two))
    x = torch.rand(1, 3, 64, 96)
    with torch.no_grad():
        want = two(x).numpy()
    np.testing.assert_allclose(session.run(None, {"rgb": x.numpy()})[0], want, atol=1e-4, rtol=1e-4)
    with pytest.raises(ValueError, match="at least one head"):
        FruitDetector(backbone, heads=0)


def test_onnxruntime_parity_of_the_detector(detector: FruitDetector) -> None:
    """The bundle's export: one graph for every size that divides by 32, within 1e-4 of torch."""
    session = make_session(export_detector(detector))
    for hw in [(64, 96), (96, 64), (160, 128)]:
        x = torch.rand(1, 3, *hw)
        with torch.no_grad():
            want = detector(x).numpy()
        (got,) = session.run(None, {"rgb": x.numpy()})
        np.testing.assert_allclose(got, want, atol=1e-4, rtol=1e-4)


def test_the_threshold_is_the_highest_within_the_tie_of_the_best_f1() -> None:
    table = {t: {"f1": f} for t, f in [(0.3, 0.806), (0.35, 0.818), (0.4, 0.813), (0.45, 0.797), (0.5, 0.774)]}
    assert choose_threshold(table) == 0.4  # 0.813 is within 0.01 of 0.818; 0.797 is not
    assert choose_threshold(table, tie=0.0) == 0.35
    assert choose_threshold(table, tie=0.05) == 0.5
    assert choose_threshold({0.45: {"f1": 0.0}, 0.2: {"f1": 0.0}}) == 0.45


def _square(x: int, y: int, side: int, size: int = 64) -> tuple[np.ndarray, np.ndarray]:
    image = np.zeros((size, size, 3), np.uint8)
    image[y : y + side, x : x + side] = 255
    return image, np.array([[x, y, x + side, y + side]], float)


def test_mirrored_and_mosaic_keep_boxes_on_their_pixels() -> None:
    items = [_square(4 + 8 * k, 10, 16) for k in range(4)]
    image, boxes = mirrored(items[0])
    np.testing.assert_allclose(boxes, [[44.0, 10.0, 60.0, 26.0]])
    assert image[10:26, 44:60].min() == 255 and image[:, :44].max() == 0
    image, boxes = mosaic(items, np.random.default_rng(0))
    assert image.shape == (64, 64, 3) and boxes.shape == (4, 4)
    for x1, y1, x2, y2 in boxes:  # each half-scale square is white inside its box, black around it
        assert x2 - x1 == 8 and y2 - y1 == 8
        assert image[int(y1) : int(y2), int(x1) : int(x2)].min() == 255
    assert (image.sum(-1) > 0).sum() == 4 * 8 * 8


def test_relit_training_images_keep_their_boxes(tmp_path) -> None:
    polygons = []
    image = np.full((96, 96, 3), (40, 120, 40), np.uint8)
    for cx, cy in ((30, 30), (66, 60)):
        t = np.linspace(0, 2 * np.pi, 32, endpoint=False)
        polygons.append(np.column_stack([cx + 12 * np.cos(t), cy + 12 * np.sin(t)]))
        cv2.fillPoly(image, [np.round(polygons[-1]).astype(np.int32)], (200, 30, 40))
    samples = []
    for i in range(4):
        write_image(tmp_path / f"{i}.png", image)
        samples.append(Sample(tmp_path / f"{i}.png", fruit_polygons=tuple(polygons), image_size=(96, 96)))
    plain = training_images(samples, TrainingImages(size=64, composites=1.0), seed=3)
    relit = training_images(samples, TrainingImages(size=64, composites=1.0, relit=True), seed=3)
    assert len(relit) == len(plain) == 12
    for (a, boxes_a), (b, boxes_b) in zip(plain, relit, strict=True):
        np.testing.assert_array_equal(boxes_a, boxes_b)
        assert a.shape == b.shape
    assert np.mean([np.abs(a.astype(int) - b).mean() for (a, _), (b, _) in zip(plain, relit, strict=True)]) > 2
    again = training_images(samples, TrainingImages(size=64, composites=1.0, relit=True), seed=3)
    assert all(np.array_equal(a, b) for (a, _), (b, _) in zip(relit, again, strict=True))
