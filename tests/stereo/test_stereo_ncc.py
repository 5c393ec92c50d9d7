"""NCC: the torch convolution against cv2.matchTemplate(TM_CCOEFF_NORMED), degenerate cases, band search, sub-pixel."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
import torch

from litchi_torch.errors import InputError
from litchi_torch.nn import ncc as torch_ncc
from litchi_torch.nn.ncc import ncc_map
from litchi_torch.stereo.ncc import match_template, parabola_peak, refine_peak, search_band

#: The two scoring functions of the band search: OpenCV's (the runtime's) and the torch convolution.
SCORERS = pytest.mark.parametrize("ncc", [match_template, torch_ncc.match_template], ids=["opencv", "torch"])


def _t(a: np.ndarray, dtype=torch.float32) -> torch.Tensor:
    return torch.from_numpy(np.ascontiguousarray(a)).to(dtype)


def _loop_ncc(img: np.ndarray, tpl: np.ndarray) -> np.ndarray:
    """Plain-loop float64 Pearson correlation (the definition of eq. 10)."""
    h, w = tpl.shape
    t = tpl - tpl.mean()
    out = np.zeros((img.shape[0] - h + 1, img.shape[1] - w + 1))
    for y in range(out.shape[0]):
        for x in range(out.shape[1]):
            win = img[y : y + h, x : x + w]
            win = win - win.mean()
            out[y, x] = (win * t).sum() / np.sqrt((win**2).sum() * (t**2).sum())
    return out


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
@pytest.mark.parametrize("shape, tshape", [((40, 60), (9, 13)), ((31, 50), (1, 20)), ((25, 25), (25, 25))])
def test_parity_with_opencv_random(dtype, shape, tshape) -> None:
    rng = np.random.default_rng(0)
    img = rng.integers(0, 256, shape).astype(np.uint8)
    # A noisy copy of a window: a clear but imperfect peak among random scores.
    noise = rng.normal(0, 40, tshape)
    tpl = np.clip(img[: tshape[0], : tshape[1]] + noise, 0, 255).astype(np.uint8)
    ref = cv2.matchTemplate(img, tpl, cv2.TM_CCOEFF_NORMED)
    out = ncc_map(_t(img / 255.0, dtype)[None, None], _t(tpl / 255.0, dtype))
    assert out.dtype == dtype and out.shape == (1, 1, *ref.shape)
    np.testing.assert_allclose(out[0, 0].numpy(), ref, atol=1e-4)
    if tshape == (9, 13):
        np.testing.assert_allclose(out[0, 0].numpy(), _loop_ncc(img / 255.0, tpl / 255.0), atol=1e-5)


def _exact_ncc(img: np.ndarray, tpl: np.ndarray) -> np.ndarray:
    """Eq. 10 in float64, one output row at a time (vectorised over the windows of the row)."""
    h, w = tpl.shape
    t = (tpl - tpl.mean()).ravel()
    rows = []
    for y in range(img.shape[0] - h + 1):
        win = np.lib.stride_tricks.sliding_window_view(img[y : y + h], (h, w))[0].reshape(-1, h * w)
        win = win - win.mean(axis=1, keepdims=True)
        rows.append(win @ t / np.sqrt((win**2).sum(axis=1) * (t @ t)))
    return np.stack(rows)


@pytest.mark.realdata
def test_parity_with_opencv_real(shared_set) -> None:
    folder = shared_set("stereo", "middlebury2003_teddy")
    left = cv2.imread(str(folder / "im2.png")).mean(axis=2).astype(np.float32) / 255
    right = cv2.imread(str(folder / "im6.png")).mean(axis=2).astype(np.float32) / 255
    for y, x in ((100, 200), (250, 80), (30, 330)):
        tpl = left[y : y + 41, x : x + 41]
        ref = cv2.matchTemplate(right, tpl, cv2.TM_CCOEFF_NORMED)
        out = ncc_map(_t(right)[None, None], _t(tpl))[0, 0].numpy()
        err = np.abs(out - ref)
        # OpenCV's own float32 result strays up to ~2e-4 from the exact value in a band at the
        # right edge (66 of 137k positions for the first template); everywhere else they agree.
        assert np.mean(err < 1e-4) > 0.999 and err.max() < 5e-4
        crop = right[:110, 300:]  # includes that band
        exact = _exact_ncc(crop.astype(np.float64), tpl.astype(np.float64))
        sub = ncc_map(_t(crop)[None, None], _t(tpl))[0, 0].numpy()
        sub64 = ncc_map(_t(crop, torch.float64)[None, None], _t(tpl, torch.float64))[0, 0].numpy()
        assert np.abs(sub - exact).max() < 1e-4 and np.abs(sub64 - exact).max() < 1e-9


def test_batch_and_template_forms() -> None:
    img = torch.rand(3, 1, 20, 24)
    tpl = img[1, 0, 4:10, 5:12]
    a, b = ncc_map(img, tpl), ncc_map(img, tpl[None, None])
    assert torch.equal(a, b) and a.shape == (3, 1, 15, 18)
    assert float(a[1, 0, 4, 5]) == pytest.approx(1.0, abs=1e-6)
    assert float(a.max()) <= 1.0 and float(a.min()) >= -1.0


def test_flat_window_and_constant_template_like_opencv() -> None:
    rng = np.random.default_rng(3)
    img = rng.integers(0, 256, (50, 70)).astype(np.uint8)
    img[10:40, 20:60] = 77  # flat region: windows inside it have no variance
    tpl = rng.integers(0, 256, (8, 9)).astype(np.uint8)
    ref = cv2.matchTemplate(img, tpl, cv2.TM_CCOEFF_NORMED)
    out = ncc_map(_t(img / 255.0)[None, None], _t(tpl / 255.0))[0, 0].numpy()
    assert ref[15, 25] == 0 and out[15, 25] == 0
    np.testing.assert_allclose(out, ref, atol=1e-4)
    const = np.full((8, 9), 120, np.uint8)  # OpenCV: a constant template scores 1 everywhere
    ref = cv2.matchTemplate(img, const, cv2.TM_CCOEFF_NORMED)
    out = ncc_map(_t(img / 255.0)[None, None], _t(const / 255.0))[0, 0].numpy()
    assert (ref == 1).all() and (out == 1).all()
    # Negated template: -1 at the source position (linear illumination invariance of eq. 10).
    win = img[2:10, 3:12]
    out = ncc_map(_t(img / 255.0)[None, None], _t(0.2 + 0.5 * (255 - win) / 255.0))[0, 0]
    assert float(out[2, 3]) == pytest.approx(-1.0, abs=1e-6)


def test_gradcheck() -> None:
    img = torch.rand(1, 1, 7, 9, dtype=torch.float64, requires_grad=True)
    tpl = torch.rand(3, 4, dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(ncc_map, (img, tpl))


def test_bad_input() -> None:
    with pytest.raises(InputError, match="fit in the 5x5 image"):
        ncc_map(torch.rand(1, 1, 5, 5), torch.rand(6, 3))
    with pytest.raises(InputError, match="grey tensor"):
        ncc_map(torch.rand(1, 3, 5, 5), torch.rand(2, 2))
    with pytest.raises(InputError, match="floating"):
        ncc_map(torch.zeros(1, 1, 5, 5, dtype=torch.uint8), torch.rand(2, 2))


@SCORERS
def test_search_band_is_the_strip_of_the_full_map(ncc) -> None:
    rng = np.random.default_rng(5)
    right = rng.random((60, 120)).astype(np.float32)
    left = np.roll(right, 17, axis=1)  # x_right = x_left - 17
    top, lft, h, w = 20, 50, 11, 15
    tpl = left[top : top + h, lft : lft + w]
    band = search_band(right, tpl, top, lft, 3, 40, row_tolerance=2, ncc=ncc)
    full = cv2.matchTemplate(right, tpl, cv2.TM_CCOEFF_NORMED)
    assert band is not None and not band.clipped and band.row_lo == -2 and band.scores.shape == (5, 38)
    for r in range(5):
        for k in range(38):
            assert float(band.scores[r, k]) == pytest.approx(full[top - 2 + r, lft - (3 + k)], abs=1e-4)
    best, row = band.profile()
    assert band.d_lo + int(best.argmax()) == 17 and int(row[best.argmax()]) == 2
    # The image edge clips the range: only d <= lft keeps the window inside.
    clipped = search_band(right, tpl, top, lft, 3, 80, row_tolerance=2, ncc=ncc)
    assert clipped.clipped and clipped.d_hi == lft and clipped.d_lo == 3
    assert search_band(right, tpl, top, 5, 10, 20, ncc=ncc) is None  # entirely beyond the edge


def test_parabola_peak_values() -> None:
    # Samples of -(x - 0.3)^2 at -1, 0, 1: the vertex is at 0.3.
    f = lambda x: -((x - 0.3) ** 2)  # noqa: E731
    assert parabola_peak(f(-1), f(0), f(1)) == pytest.approx(0.3)
    assert parabola_peak(1.0, 1.0, 1.0) == 0.0  # no curvature: no refinement
    assert parabola_peak(0.0, 1.0, 1.5) == 0.5  # clamped to half a pixel
    assert parabola_peak(0.0, 1.0, 5.0) == 0.0  # convex: not a peak
    assert refine_peak(np.array([0.9, 0.5, 0.1]), 0) == 0.0


@SCORERS
def test_subpixel_disparity_of_shifted_smooth_image(ncc) -> None:
    rng = np.random.default_rng(7)
    base = cv2.GaussianBlur(rng.random((80, 200)).astype(np.float32), (0, 0), 2.0)
    base = (base - base.min()) / (base.max() - base.min())
    errors_sub, errors_int = [], []
    for shift in (10.0, 12.25, 13.5, 15.7, 18.9, 20.35):
        m = np.float32([[1, 0, -shift], [0, 1, 0]])  # right(x) = left(x + shift): disparity = shift
        right = cv2.warpAffine(base, m, (200, 80), flags=cv2.INTER_CUBIC, borderMode=cv2.BORDER_REFLECT)
        for top, lft in ((20, 90), (30, 120), (10, 150)):
            tpl = base[top : top + 31, lft : lft + 31]
            band = search_band(right, tpl, top, lft, 0, 40, ncc=ncc)
            scores = band.scores[0]
            k = int(scores.argmax())
            errors_sub.append(abs(band.d_lo + refine_peak(scores, k) - shift))
            errors_int.append(abs(band.d_lo + k - shift))
    print(
        f"\nsub-pixel: mean |error| {np.mean(errors_sub):.3f} px (integer peak {np.mean(errors_int):.3f}), "
        f"max {np.max(errors_sub):.3f} px"
    )
    assert np.max(errors_sub) < 0.15 and np.mean(errors_sub) < 0.5 * np.mean(errors_int)


def _loop_weighted_ncc(img: np.ndarray, tpl: np.ndarray, wts: np.ndarray) -> np.ndarray:
    """OpenCV's documented masked TM_CCOEFF_NORMED, one window at a time (float64): T' = M (T - mean_M T),
    I' = M (I - mean_M I), R = sum T' I' / sqrt(sum T'^2 sum I'^2), means weighted by M."""
    h, w = tpl.shape
    wn = wts / wts.sum()
    t = wts * (tpl - (wn * tpl).sum())
    out = np.zeros((img.shape[0] - h + 1, img.shape[1] - w + 1))
    for y in range(out.shape[0]):
        for x in range(out.shape[1]):
            win = img[y : y + h, x : x + w]
            win = wts * (win - (wn * win).sum())
            out[y, x] = (t * win).sum() / np.sqrt((t * t).sum() * (win * win).sum())
    return out


def test_weighted_ncc_equals_a_weighted_correlation_loop() -> None:
    rng = np.random.default_rng(4)
    img = rng.random((30, 45)).astype(np.float32)
    tpl = np.clip(img[5:16, 9:22] + rng.normal(0, 0.2, (11, 13)), 0, 1).astype(np.float32)
    wts = rng.uniform(0.1, 1.0, tpl.shape).astype(np.float32)
    np.testing.assert_allclose(match_template(img, tpl, wts), _loop_weighted_ncc(img, tpl, wts), atol=2e-5)
    # Equal weights are the plain NCC.
    np.testing.assert_allclose(
        match_template(img, tpl, np.full(tpl.shape, 0.3, np.float32)), match_template(img, tpl), atol=1e-5
    )
