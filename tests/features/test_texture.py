"""Tamura texture approximations against the exact 1978 reference, OpenCV and plain numpy loops.

Run with ``-s`` to see the six Spearman figures.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch
from scipy.stats import spearmanr

from litchi_torch.config import FeatureConfig
from litchi_torch.errors import ConfigError, InputError
from litchi_torch.feature_maps import TEXTURE_CHANNELS
from litchi_torch.features import tamura_reference as ref
from litchi_torch.features.pooling import grid_size, patch_cell_index, window_mean
from litchi_torch.features.texture import (
    TamuraTexture,
    _edge_vectors,
    _prewitt_diagonal,
    tamura_features,
)
from litchi_torch.io import read_image
from litchi_torch.sessions import make_session
from litchi_torch.training.export import export_onnx

_HOPE = "litchi/hope_diamond/Calculate_picking_points/object_detect_data_voc"
_YISAMA = "litchi/yisama_lychee/lychee_dataset/lychee3/train"
#: Spearman floors the approximations must reach: coarseness, contrast, directionality 0.9, the others 0.7.
_FLOORS = dict(zip(TEXTURE_CHANNELS, (0.9, 0.9, 0.9, 0.7, 0.7, 0.7)))
#: Largest median |approximation - exact| per feature at a patch's centre cell (``_assert_values_close``).
_VALUE_TOLERANCE = dict(zip(TEXTURE_CHANNELS, (1.0, 1e-3, 0.07, 0.09, 0.04, 1.0)))


def _smooth_image(h: int, w: int, seed: int = 0) -> torch.Tensor:
    """A textured grey test image in [0, 1], ``(1, 1, h, w)``."""
    g = torch.Generator().manual_seed(seed)
    coarse = torch.rand(1, 1, h // 6 + 1, w // 6 + 1, generator=g)
    smooth = torch.nn.functional.interpolate(coarse, size=(h, w), mode="bilinear", align_corners=False)
    return (0.7 * smooth + 0.3 * torch.rand(1, 1, h, w, generator=g)).clamp(0, 1)


# ----------------------------------------------------------------------------------------- patches


def _yolo_boxes(label: Path, w: int, h: int, polygons: bool) -> list[tuple[float, float, float, float]]:
    """Fruit boxes (px) from a YOLO file: its class 1 boxes, or with ``polygons`` the bounding boxes of its
    polygons."""
    boxes = []
    if not label.exists():
        return boxes
    for line in label.read_text().splitlines():
        parts = line.split()
        if polygons and len(parts) >= 5:
            xy = np.array([float(v) for v in parts[1:]]).reshape(-1, 2) * (w, h)
            boxes.append((xy[:, 0].min(), xy[:, 1].min(), xy[:, 0].max(), xy[:, 1].max()))
        elif not polygons and len(parts) == 5 and parts[0] == "1":
            cx, cy, bw, bh = (float(v) for v in parts[1:])
            boxes.append(((cx - bw / 2) * w, (cy - bh / 2) * h, (cx + bw / 2) * w, (cy + bh / 2) * h))
    return boxes


def _real_patches(root: Path, images_per_set: int = 30, size: int = 40, seed: int = 0) -> np.ndarray:
    """40x40 grey patches (0..255): per image two inside fruit boxes and two of background."""
    rng = np.random.default_rng(seed)
    sets = [
        [
            (p, root / _HOPE / "labels_yolo_from_xml/train" / f"{p.stem}.txt", False)
            for p in sorted((root / _HOPE / "train_140/train_img").glob("*.jpg"))
        ],
        [
            (p, root / _YISAMA / "labels" / f"{p.stem}.txt", True)
            for p in sorted((root / _YISAMA / "images").glob("*.jpg"))
        ],
    ]
    patches = []
    for items in sets:
        for i in sorted(rng.choice(len(items), size=images_per_set, replace=False)):
            path, label, polygons = items[i]
            img = read_image(path)
            h, w = img.shape[:2]
            grey = img.astype(np.float64).mean(axis=2)
            boxes = _yolo_boxes(label, w, h, polygons)
            fruit = [b for b in boxes if b[2] - b[0] >= 0.6 * size and b[3] - b[1] >= 0.6 * size]
            for _ in range(2 if fruit else 0):
                b = fruit[rng.integers(len(fruit))]
                x0 = int(np.clip(rng.uniform(b[0], max(b[0], b[2] - size)), 0, w - size))
                y0 = int(np.clip(rng.uniform(b[1], max(b[1], b[3] - size)), 0, h - size))
                patches.append(grey[y0 : y0 + size, x0 : x0 + size])
            for _ in range(2):
                for _try in range(50):
                    x0, y0 = int(rng.integers(0, w - size + 1)), int(rng.integers(0, h - size + 1))
                    if all(x0 + size <= b[0] or x0 >= b[2] or y0 + size <= b[1] or y0 >= b[3] for b in boxes):
                        break
                patches.append(grey[y0 : y0 + size, x0 : x0 + size])
    return np.stack(patches)


def _synthetic_patches(n: int = 240, size: int = 40, seed: int = 0) -> np.ndarray:
    """Textured 40x40 grey patches (0..255): gratings, blurred noise, blobs, oriented streaks."""
    rng = np.random.default_rng(seed)
    y, x = np.mgrid[0:size, 0:size].astype(np.float64)
    out = []
    for i in range(n):
        kind = i % 4
        if kind == 0:  # a sinusoidal grating
            period, theta = rng.uniform(3, 24), rng.uniform(0, np.pi)
            v = np.sin(2 * np.pi * (x * np.cos(theta) + y * np.sin(theta)) / period + rng.uniform(0, 6.3))
        elif kind == 1:  # isotropic noise blurred to a random scale
            v = cv2.GaussianBlur(rng.normal(size=(size, size)), (0, 0), rng.uniform(0.5, 6))
        elif kind == 2:  # Gaussian blobs of random sizes and signs
            v = np.zeros((size, size))
            for _ in range(rng.integers(1, 12)):
                cx, cy, r = rng.uniform(0, size), rng.uniform(0, size), rng.uniform(2, 12)
                v += np.exp(-((x - cx) ** 2 + (y - cy) ** 2) / (2 * r * r)) * rng.uniform(-1, 1)
        else:  # oriented streaks: noise smeared along a random direction (bark, veins)
            length, theta = int(rng.uniform(3, 15)), rng.uniform(0, 180)
            k = np.zeros((31, 31))
            k[15, 15 - length : 16 + length] = 1.0
            k = cv2.warpAffine(k, cv2.getRotationMatrix2D((15, 15), theta, 1.0), (31, 31))
            v = cv2.filter2D(rng.normal(size=(size + 30, size + 30)), -1, k / k.sum())[15:-15, 15:-15]
            v = cv2.GaussianBlur(v, (0, 0), rng.uniform(0.5, 2))
        v = v / (np.abs(v).max() + 1e-9) + rng.normal(scale=rng.uniform(0, 0.3), size=v.shape)
        grey = 128 + rng.uniform(5, 60) * v / (np.abs(v).max() + 1e-9) + rng.uniform(-40, 40)
        out.append(np.clip(np.round(grey), 0, 255))
    return np.stack(out)


def _centre_values(patches: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(N, 6)`` the approximation at each patch's centre cell and ``(N, 6)`` the exact reference."""
    cfg = FeatureConfig()
    exact = np.array([[r[name] for name in TEXTURE_CHANNELS] for r in map(ref.tamura_reference, patches)])
    with torch.no_grad():
        maps = tamura_features(torch.tensor(patches / 255.0, dtype=torch.float32)[:, None], cfg)
    c = patch_cell_index(cfg.window, cfg.stride)
    return maps[:, :, c, c].numpy(), exact


def _spearman_figures(approx: np.ndarray, exact: np.ndarray, label: str) -> dict[str, float]:
    figures = {name: float(spearmanr(approx[:, i], exact[:, i]).statistic) for i, name in enumerate(TEXTURE_CHANNELS)}
    print(f"\nSpearman, approximation vs exact Tamura, {len(approx)} {label} 40x40 patches:")
    print("  " + "  ".join(f"{k}={v:.3f}" for k, v in figures.items()))
    return figures


def _assert_floors(figures: dict[str, float]) -> None:
    low = {k: round(v, 3) for k, v in figures.items() if not v >= _FLOORS[k]}
    assert not low, f"below the floors {_FLOORS}: {low}"


def _assert_values_close(approx: np.ndarray, exact: np.ndarray) -> None:
    """The approximations also keep the reference's scale, which a rank correlation cannot see:
    the median absolute difference per feature stays under :data:`_VALUE_TOLERANCE` (a margin over
    what the approximations give on synthetic and real patches; the contrast is exact)."""
    errors = {name: float(np.median(np.abs(approx[:, i] - exact[:, i]))) for i, name in enumerate(TEXTURE_CHANNELS)}
    high = {k: round(v, 4) for k, v in errors.items() if not v <= _VALUE_TOLERANCE[k]}
    assert not high, f"median |approximation - exact| above {_VALUE_TOLERANCE}: {high}"


def test_spearman_on_real_patches(shared_data: Path, shared_set) -> None:
    shared_set("litchi", "hope_diamond"), shared_set("litchi", "yisama_lychee")
    patches = _real_patches(shared_data)
    assert len(patches) >= 200
    approx, exact = _centre_values(patches)
    _assert_floors(_spearman_figures(approx, exact, "real (hope_diamond + yisama_lychee train)"))
    _assert_values_close(approx, exact)


def test_spearman_on_synthetic_patches() -> None:
    """The same floors on generated textures, so that the check runs without the real data."""
    approx, exact = _centre_values(_synthetic_patches())
    _assert_floors(_spearman_figures(approx, exact, "synthetic"))
    _assert_values_close(approx, exact)


# ------------------------------------------------------------------------------ unit values


def test_contrast_is_exact_moments_over_each_window() -> None:
    cfg = FeatureConfig()
    grey = _smooth_image(72, 88, seed=1)
    con = tamura_features(grey, cfg)[0, 1].numpy()
    g = grey[0, 0].double().numpy() * 255.0
    n, s = cfg.window // cfg.stride, cfg.stride
    a = (n - 1) // 2
    checked = 0
    for i in range(a, con.shape[0] - n // 2):  # cells whose window lies inside the image
        for j in range(a, con.shape[1] - n // 2):
            win = g[s * (i - a) : s * (i - a) + cfg.window, s * (j - a) : s * (j - a) + cfg.window]
            assert con[i, j] == pytest.approx(ref.contrast(win, cfg.contrast_power), rel=2e-4, abs=2e-3)
            checked += 1
    assert checked >= 20
    # A 40x40 patch's own contrast sits at its centre cell.
    patch = grey[:, :, 10:50, 20:60]
    c = patch_cell_index(cfg.window, cfg.stride)
    value = tamura_features(patch, cfg)[0, 1, c, c].item()
    assert value == pytest.approx(ref.contrast(patch[0, 0].double().numpy() * 255.0), rel=2e-4)


def test_prewitt_samples_match_opencv_filter2d() -> None:
    grey = _smooth_image(36, 44, seed=2)
    g = grey[0, 0].double().numpy()
    dh_a, dv_a, dh_b, dv_b = (t[0, 0].numpy() for t in _prewitt_diagonal(grey.double()))
    kh = np.array([[-1.0, 0.0, 1.0]] * 3)
    kv = np.array([[1.0, 1.0, 1.0], [0.0, 0.0, 0.0], [-1.0, -1.0, -1.0]])
    cv_h = cv2.filter2D(g, -1, kh, borderType=cv2.BORDER_CONSTANT)  # correlation, as the reference
    cv_v = cv2.filter2D(g, -1, kv, borderType=cv2.BORDER_CONSTANT)
    h2, w2 = dh_a.shape
    # A = (2i+1, 2j+1) for i < h/2 - 1; B = (2i, 2j) for i >= 1; elsewhere zero (no full neighbourhood).
    np.testing.assert_allclose(dh_a[:-1, :-1], cv_h[1:-1:2, 1:-1:2][: h2 - 1, : w2 - 1], atol=1e-12)
    np.testing.assert_allclose(dv_a[:-1, :-1], cv_v[1:-1:2, 1:-1:2][: h2 - 1, : w2 - 1], atol=1e-12)
    np.testing.assert_allclose(dh_b[1:, 1:], cv_h[2::2, 2::2][: h2 - 1, : w2 - 1], atol=1e-12)
    np.testing.assert_allclose(dv_b[1:, 1:], cv_v[2::2, 2::2][: h2 - 1, : w2 - 1], atol=1e-12)
    assert not dh_a[-1].any() and not dv_b[0].any() and not dh_b[:, 0].any()
    # And the reference's own Prewitt is the same correlation.
    rh, rv = ref.prewitt(g)
    np.testing.assert_allclose(rh, cv_h[1:-1, 1:-1], atol=1e-12)
    np.testing.assert_allclose(rv, cv_v[1:-1, 1:-1], atol=1e-12)


def test_doubled_angle_and_edge_weight_match_the_reference_angle() -> None:
    cfg = FeatureConfig()
    rng = np.random.default_rng(3)
    dh = torch.tensor(rng.normal(scale=0.2, size=(1, 1, 20, 20)))
    dv = torch.tensor(rng.normal(scale=0.2, size=(1, 1, 20, 20)))
    w, c2, s2 = (t[0, 0].numpy() for t in _edge_vectors(dh, dv, cfg))
    theta, _ = ref.direction_bins(dh[0, 0].numpy(), dv[0, 0].numpy())
    np.testing.assert_allclose(c2, np.cos(2 * theta), atol=1e-9)
    np.testing.assert_allclose(s2, np.sin(2 * theta), atol=1e-9)
    mag = (np.abs(dh[0, 0].numpy()) + np.abs(dv[0, 0].numpy())) / 2 * 255
    far = np.abs(mag - cfg.edge_threshold) > 10 * cfg.edge_softness
    np.testing.assert_allclose(w[far], (mag >= cfg.edge_threshold)[far].astype(float), atol=1e-4)  # sigmoid(10)


def test_reference_on_known_textures() -> None:
    y, x = np.mgrid[0:40, 0:40]
    stripes = 128 + 60 * np.sign(np.sin(2 * np.pi * x / 8 + 0.3))  # vertical edges only
    r = ref.tamura_reference(stripes)
    assert r["directionality"] == pytest.approx(1.0)
    assert r["line_likeness"] == pytest.approx(1.0)
    assert r["contrast"] == pytest.approx(60.0)  # two levels: sigma 60, kurtosis 1
    assert r["roughness"] == pytest.approx(r["coarseness"] + r["contrast"])
    flat = np.full((40, 40), 90.0)
    assert ref.contrast(flat) == 0.0 and ref.directionality(flat) == 0.0 and ref.line_likeness(flat) == 0.0
    assert ref.coarseness(flat) == 2.0  # all E = 0: ties keep the smallest scale
    noise = np.random.default_rng(0).uniform(0, 255, (40, 40))
    assert ref.directionality(noise) < 0.3
    # A coarse checkerboard (16 px squares) is coarser than a fine one (2 px squares).
    assert ref.coarseness(
        128 + 60 * np.sign(np.sin(np.pi * x / 16 + 0.1) * np.sin(np.pi * y / 16 + 0.1))
    ) > ref.coarseness(128 + 60 * np.sign(np.sin(np.pi * x / 2 + 0.1) * np.sin(np.pi * y / 2 + 0.1)))


def test_grid_and_alignment_are_those_of_window_mean() -> None:
    cfg = FeatureConfig()
    grey = _smooth_image(70, 93, seed=4)
    out = tamura_features(grey, cfg)
    assert out.shape == (1, 6, *grid_size(70, 93, cfg.stride))
    assert out.shape[-2:] == window_mean(grey, cfg.window, cfg.stride).shape[-2:]
    assert torch.isfinite(out).all()
    torch.testing.assert_close(out[:, 5], out[:, 0] + out[:, 1])
    # Contrast from window_mean of the moments: same cells, border cells included.
    g = grey.double() * 255.0
    m = [window_mean((g - g.mean()) ** p, cfg.window, cfg.stride) for p in (1, 2, 3, 4)]
    var = m[1] - m[0] ** 2
    mu4 = m[3] - 4 * m[0] * m[2] + 6 * m[0] ** 2 * m[1] - 3 * m[0] ** 4
    torch.testing.assert_close(out[:, 1].double(), (var.sqrt() * (var**2 / mu4) ** 0.25)[:, 0], rtol=1e-3, atol=1e-2)
    # Other strides and a window that the sub-windows do not tile still give the window_mean grid.
    for stride in (1, 2, 8):
        c = dataclasses.replace(cfg, stride=stride)
        assert tamura_features(grey, c).shape == (1, 6, *grid_size(70, 93, stride))


def test_module_and_batch() -> None:
    grey = torch.cat([_smooth_image(48, 56, seed=5), _smooth_image(48, 56, seed=6)])
    out = TamuraTexture()(grey)
    torch.testing.assert_close(out[1:], tamura_features(grey[1:]))
    assert out.shape == (2, 6, 12, 14)


@pytest.mark.parametrize(
    "bad, message",
    [
        (torch.rand(1, 3, 48, 48), "shape"),
        (torch.rand(48, 48), "shape"),
        (torch.rand(1, 1, 32, 48), "smaller"),
        (torch.full((1, 1, 48, 48), float("nan")), "NaN"),
        (torch.rand(1, 1, 48, 48) * 2, "[0, 1]"),
        (torch.zeros(1, 1, 48, 48, dtype=torch.uint8), "floating"),
        (np.zeros((48, 48)), "torch.Tensor"),
    ],
)
def test_bad_input_raises_input_error(bad: object, message: str) -> None:
    with pytest.raises(InputError, match=message.replace("[", r"\[").replace("]", r"\]")):
        tamura_features(bad)  # type: ignore[arg-type]


def test_window_smaller_than_the_subwindows_is_a_config_error() -> None:
    with pytest.raises(ConfigError, match="regularity_subwindows"):
        TamuraTexture(dataclasses.replace(FeatureConfig(), window=8, stride=8))


def test_gradcheck() -> None:
    cfg = dataclasses.replace(FeatureConfig(), window=16, stride=4, coarseness_max_k=3)
    grey = (_smooth_image(24, 24, seed=7).double() * 0.8 + 0.1).requires_grad_()
    assert torch.autograd.gradcheck(lambda t: tamura_features(t, cfg), (grey,), eps=1e-6, atol=1e-4, rtol=1e-3)


def test_onnx_parity_on_two_sizes(tmp_path: Path) -> None:
    module = TamuraTexture(FeatureConfig()).eval()
    data = export_onnx(module, _smooth_image(96, 128), tmp_path / "texture.onnx", input_name="grey", min_size=40)
    session = make_session(data)
    for h, w in [(96, 128), (120, 160), (101, 133)]:
        grey = _smooth_image(h, w, seed=h)
        with torch.no_grad():
            expected = module(grey).numpy()
        got = session.run(None, {"grey": grey.numpy()})[0]
        assert got.shape == expected.shape == (1, 6, *grid_size(h, w, 4))
        np.testing.assert_allclose(got, expected, rtol=1e-4, atol=1e-4)
