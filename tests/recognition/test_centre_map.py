"""The centre map: its input, targets and peaks against plain loops, its loss against the formula
(and gradcheck), ONNX parity, a fit that finds known fruit, and its record in a CNN judge's."""

from __future__ import annotations

import json
import math

import cv2
import numpy as np
import onnxruntime as ort
import pytest
import torch

from litchi_torch.errors import BundleError, InputError
from litchi_torch.recognition.judge.centres import (
    FINE_RADIUS,
    MIN_SIGMA_CELLS,
    SIGMA_RADII,
    STRIDE,
    CentreMap,
    centre_circles,
    centre_targets,
    map_input,
    map_peaks,
)
from litchi_torch.recognition.judge.cnn import CnnJudge
from litchi_torch.recognition.judge.files import CENTRE_MODEL_FILE, JUDGE_FILE, read_judge, write_judge
from litchi_torch.training.judge.centre_net import CROP_PX, CentreNet, centre_loss, export_centre_net, fit_centre_net


def test_map_input_pads_to_a_multiple_of_eight() -> None:
    rng = np.random.default_rng(0)
    work = rng.integers(0, 256, (13, 21, 3), dtype=np.uint8)
    union = rng.random((13, 21)).astype(np.float32)
    x = map_input(work, union)
    assert x.shape == (1, 4, 16, 24) and x.dtype == np.float32
    for c in range(3):
        np.testing.assert_allclose(x[0, c, :13, :21], work[:, :, c] / 255.0, atol=1e-7)
    np.testing.assert_array_equal(x[0, 3, :13, :21], union)
    assert not x[0, :, 13:].any() and not x[0, :, :, 21:].any()
    with pytest.raises(InputError, match="uint8"):
        map_input(work.astype(np.float32), union)


def test_peaks_against_a_plain_loop() -> None:
    rng = np.random.default_rng(1)
    out = rng.normal(0, 1, (5, 9, 11)).astype(np.float32)
    out[0] = rng.normal(-1, 2, (9, 11))
    got = map_peaks(out, 40.0, threshold=0.3, limit=1000)
    p = 1 / (1 + np.exp(-out[0].astype(np.float64)))
    want = []
    for i in range(9):
        for j in range(11):
            hood = p[max(0, i - 1) : i + 2, max(0, j - 1) : j + 2]
            if p[i, j] >= 0.3 and p[i, j] >= hood.max():
                ox, oy, sw, sh = out[1:, i, j]
                w, h = 40 * math.exp(sw), 40 * math.exp(sh)
                want.append(((j + 0.5 + ox) * STRIDE - 0.5, (i + 0.5 + oy) * STRIDE - 0.5, (w + h) / 4, p[i, j]))
    want = np.array(sorted(want, key=lambda t: -t[3]))
    assert len(want) >= 3
    np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-5)
    assert len(map_peaks(out, 40.0, threshold=0.3, limit=2)) == 2
    np.testing.assert_allclose(map_peaks(out, 40.0, threshold=0.3, limit=2), want[:2], rtol=1e-5, atol=1e-5)


def test_fine_pass_maps_the_enlarged_peaks_back() -> None:
    """A stand-in network that answers each pass with the exact map of known fruit (at that pass's
    scale): the working image's peaks come first, then the fine pass's, mapped back to working px,
    and only those under FINE_RADIUS of the diameter."""
    boxes = np.array([[10.0, 20.0, 50.0, 60.0], [80.0, 30.0, 96.0, 44.0]])  # 40 px (r 20) and 15 px (r 7.5)
    h, w, d = 80, 120, 40.0
    work, union = np.zeros((h, w, 3), np.uint8), np.zeros((h, w), np.float32)
    for scale in (2.0, 1.5):
        seen = []

        def run(x: np.ndarray, scale: float = scale) -> np.ndarray:
            s = 1.0 if not seen else scale
            seen.append(x.shape)
            assert x.shape[2:] == (-(-round(h * s) // 8) * 8, -(-round(w * s) // 8) * 8)
            heat, regress, centre = centre_targets((boxes + 0.5) * s - 0.5, (round(h * s), round(w * s)), d)
            return np.concatenate([np.where(centre, 10.0, -10.0)[None], regress]).astype(np.float32)

        got = centre_circles(run, work, union, d, fine_scale=scale)
        cx, cy, r = (
            (boxes[:, 0] + boxes[:, 2]) / 2,
            (boxes[:, 1] + boxes[:, 3]) / 2,
            (boxes[:, 2:] - boxes[:, :2]).sum(1) / 4,
        )
        want = np.column_stack([cx, cy, r])[::-1]  # equally likely peaks come in row order: the small fruit first
        assert want[0, 2] < FINE_RADIUS * d <= want[1, 2] and len(seen) == 2
        np.testing.assert_allclose(got, np.vstack([want, want[:1]]), atol=1e-4)
        seen.clear()
        np.testing.assert_allclose(centre_circles(run, work, union, d), want, atol=1e-4)
        assert len(seen) == 1  # no fine pass: one look


def test_targets_against_a_plain_loop() -> None:
    boxes = np.array([[10.0, 12.0, 50.0, 44.0], [60.0, 5.0, 70.0, 13.0], [-30.0, 0.0, -10.0, 10.0]])
    heat, regress, centre = centre_targets(boxes, (50, 90), 40.0)
    assert heat.shape == (56 // STRIDE, 96 // STRIDE) and regress.shape == (4, *heat.shape)
    want = np.zeros_like(heat, dtype=np.float64)
    cells = []
    for x1, y1, x2, y2 in boxes[:2]:  # the third's centre lies outside the image
        cx, cy, w, h = (x1 + x2) / 2, (y1 + y2) / 2, x2 - x1, y2 - y1
        u, v = (cx + 0.5) / STRIDE, (cy + 0.5) / STRIDE
        sigma = max(MIN_SIGMA_CELLS, SIGMA_RADII * (w + h) / 4 / STRIDE)
        for i in range(heat.shape[0]):
            for j in range(heat.shape[1]):
                want[i, j] = max(want[i, j], math.exp(-((i - int(v)) ** 2 + (j - int(u)) ** 2) / (2 * sigma**2)))
        cells.append((int(v), int(u), (u - int(u) - 0.5, v - int(v) - 0.5, math.log(w / 40), math.log(h / 40))))
    np.testing.assert_allclose(heat, want, atol=1e-6)
    assert centre.sum() == 2
    for i, j, r in cells:
        assert centre[i, j] and heat[i, j] == 1.0
        np.testing.assert_allclose(regress[:, i, j], r, atol=1e-6)
    # The peak of the targets' own map gives the boxes' circles back.
    logit = np.log(np.clip(heat, 1e-6, 1 - 1e-6) / np.clip(1 - heat, 1e-6, 1))
    logit[centre] = 10.0
    peaks = map_peaks(np.concatenate([logit[None], regress]), 40.0, threshold=0.99)
    np.testing.assert_allclose(peaks[np.argsort(peaks[:, 2])][:, :3], [[65, 9, 4.5], [30, 28, 18]], atol=1e-4)


def test_loss_against_the_formula_and_gradcheck() -> None:
    g = torch.Generator().manual_seed(0)
    out = torch.randn(2, 5, 6, 7, generator=g, dtype=torch.float64)
    heat = torch.rand(2, 6, 7, generator=g, dtype=torch.float64) * 0.9
    centre = torch.zeros(2, 6, 7, dtype=torch.bool)
    centre[0, 1, 2] = centre[1, 4, 5] = centre[1, 0, 0] = True
    heat[centre] = 1.0
    regress = torch.randn(2, 4, 6, 7, generator=g, dtype=torch.float64)
    p = torch.sigmoid(out[:, 0]).numpy()
    h, c = heat.numpy(), centre.numpy()
    focal = -np.where(c, (1 - p) ** 2 * np.log(p), (1 - h) ** 4 * p**2 * np.log(1 - p)).sum()
    l1 = sum(np.abs(out[b, 1:, i, j].numpy() - regress[b, :, i, j].numpy()).sum() for b, i, j in zip(*np.nonzero(c)))
    want = focal / 3 + l1 / (4 * 3)
    assert float(centre_loss(out, heat, regress, centre)) == pytest.approx(want, rel=1e-10)
    # Without fruit, the focal term alone over one.
    none = torch.zeros_like(centre)
    assert float(centre_loss(out, heat * 0.5, regress, none)) == pytest.approx(
        -(((1 - h * 0.5) ** 4) * p**2 * np.log(1 - p)).sum(), rel=1e-10
    )
    out.requires_grad_(True)
    assert torch.autograd.gradcheck(lambda o: centre_loss(o, heat, regress, centre), (out,))


def test_onnx_map_matches_the_torch_network() -> None:
    torch.manual_seed(0)
    net = CentreNet().eval()
    for p in net.parameters():  # away from the near-zero start, so every output is exercised
        p.data.normal_(0, 0.2)
    session = ort.InferenceSession(export_centre_net(net), providers=["CPUExecutionProvider"])
    rng = np.random.default_rng(0)
    for h, w in ((37, 50), (96, 64)):
        work = rng.integers(0, 256, (h, w, 3), dtype=np.uint8)
        union = rng.random((h, w)).astype(np.float32)
        x = map_input(work, union)
        got = session.run(None, {"image": x})[0]
        with torch.no_grad():
            want = net(torch.from_numpy(x)).numpy()
        assert got.shape == (1, 5, x.shape[2] // STRIDE, x.shape[3] // STRIDE)
        np.testing.assert_allclose(got, want, rtol=1e-4, atol=1e-4)


def _disk_scene(rng: np.random.Generator, size: int = CROP_PX) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A green image with 4-6 red disks of radius 8-20 px, not touching; the map is the disks."""
    work = np.zeros((size, size, 3), np.uint8)
    work[:] = (40, 120, 40)
    union = np.zeros((size, size), np.float32)
    boxes: list[tuple[float, float, float, float]] = []
    while len(boxes) < rng.integers(4, 7):
        r = float(rng.uniform(8, 20))
        x, y = rng.uniform(r, size - r, 2)
        if all(math.hypot(x - (b[0] + b[2]) / 2, y - (b[1] + b[3]) / 2) > r + (b[2] - b[0]) / 2 + 4 for b in boxes):
            cv2.circle(work, (round(x), round(y)), round(r), (200, 40, 50), -1)
            cv2.circle(union, (round(x), round(y)), round(r), 1.0, -1)
            boxes.append(
                (
                    round(x) - round(r) - 0.5,
                    round(y) - round(r) - 0.5,
                    round(x) + round(r) + 0.5,
                    round(y) + round(r) + 0.5,
                )
            )
    return work, union, np.array(boxes)


def test_fit_finds_known_fruit_and_is_repeatable() -> None:
    torch.set_num_threads(1)
    rng = np.random.default_rng(0)
    train = [_disk_scene(rng) for _ in range(12)]
    net = fit_centre_net(train, 40.0, epochs=40, crops_per_image=4, seed=3, batch=8)
    test = [_disk_scene(rng) for _ in range(4)]
    found = total = extra = 0
    for work, union, boxes in test:
        with torch.no_grad():
            peaks = map_peaks(net(torch.from_numpy(map_input(work, union)))[0].numpy(), 40.0, threshold=0.3)
        cx, cy, r = (boxes[:, 0] + boxes[:, 2]) / 2, (boxes[:, 1] + boxes[:, 3]) / 2, (boxes[:, 2] - boxes[:, 0]) / 2
        d = np.hypot(peaks[:, None, 0] - cx, peaks[:, None, 1] - cy)  # (K, F)
        hit = (d < 0.3 * r) & (np.abs(np.log(peaks[:, None, 2] / r)) < 0.3)
        found += int(hit.any(0).sum())
        total += len(boxes)
        extra += int((~hit.any(1)).sum())
    assert found >= 0.9 * total and extra <= 0.1 * total
    again = fit_centre_net(train, 40.0, epochs=1, crops_per_image=2, seed=3)
    once = fit_centre_net(train, 40.0, epochs=1, crops_per_image=2, seed=3)
    for a, b in zip(again.parameters(), once.parameters()):
        assert torch.equal(a, b)
    with pytest.raises(InputError, match="fruit"):
        fit_centre_net([(w, u, np.zeros((0, 4))) for w, u, _ in train[:2]], 40.0)


def test_a_cnn_judge_records_its_map_and_refuses_a_changed_one(tmp_path) -> None:
    from litchi_torch.training.judge.cnn_net import CnnJudgeNet, export_cnn_judge_net

    net, centres = export_cnn_judge_net(CnnJudgeNet().eval()), export_centre_net(CentreNet().eval())
    write_judge(tmp_path, net, 0.5, {"n": 1}, centre_map=centres)
    judge = read_judge(tmp_path, threads=2)
    assert isinstance(judge, CnnJudge) and isinstance(judge.centre_map, CentreMap)
    assert judge.centre_map.threads == 2 and judge.centre_map.model == tmp_path / CENTRE_MODEL_FILE
    rng = np.random.default_rng(0)
    work, union = rng.integers(0, 256, (40, 56, 3), dtype=np.uint8), rng.random((40, 56)).astype(np.float32)
    assert judge.centre_map.run(work, union).shape == (5, 10, 14)
    data = json.loads((tmp_path / JUDGE_FILE).read_text())
    data["centre_map"]["limit"] = 0
    (tmp_path / JUDGE_FILE).write_text(json.dumps(data))
    with pytest.raises(BundleError, match="limit"):
        read_judge(tmp_path)
    write_judge(tmp_path, net, 0.5, centre_map=centres, fine_scale=2.0)
    assert read_judge(tmp_path).centre_map.fine_scale == 2.0
    data = json.loads((tmp_path / JUDGE_FILE).read_text())
    for bad in (1.0, 9.0, -1.0):
        data["centre_map"]["fine_scale"] = bad
        (tmp_path / JUDGE_FILE).write_text(json.dumps(data))
        with pytest.raises(BundleError, match="fine_scale"):
            read_judge(tmp_path)
    del data["centre_map"]["fine_scale"]  # a map written before the fine pass has none
    (tmp_path / JUDGE_FILE).write_text(json.dumps(data))
    assert read_judge(tmp_path).centre_map.fine_scale == 0.0
    write_judge(tmp_path, net, 0.5, centre_map=centres)
    (tmp_path / CENTRE_MODEL_FILE).write_bytes(centres[:-1])
    with pytest.raises(BundleError, match="not the network"):
        read_judge(tmp_path)
    # A judge written without a map has none, and leaves no stale file behind.
    write_judge(tmp_path, net, 0.5)
    assert read_judge(tmp_path).centre_map is None and not (tmp_path / CENTRE_MODEL_FILE).exists()
