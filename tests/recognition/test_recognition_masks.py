"""Masks (numpy and torch): threshold, disk morphology and Canny against OpenCV, upsampling, gradients."""

from __future__ import annotations

import subprocess
import sys

import cv2
import numpy as np
import pytest
import torch

from litchi_torch.config import load_config
from litchi_torch.errors import InputError
from litchi_torch.features.pooling import cell_centre
from litchi_torch.nn import masks as T
from litchi_torch.recognition import masks as M


def _random_mask(seed: int, h: int = 72, w: int = 96) -> np.ndarray:
    rng = np.random.default_rng(seed)
    m = np.zeros((h, w), np.uint8)
    for _ in range(5):
        cv2.circle(m, (int(rng.integers(-5, w + 5)), int(rng.integers(-5, h + 5))), int(rng.integers(4, 18)), 1, -1)
    m[rng.random(m.shape) < 0.01] = 1  # speckle, also on the border
    return m


def _dilate_loop(m: np.ndarray, radius: float) -> np.ndarray:
    """Reference: OR of the mask shifted by every disk offset (outside = background)."""
    h, w = m.shape
    r = int(np.floor(radius))
    out = np.zeros((h, w), bool)
    for dy in range(-r, r + 1):
        for dx in range(-r, r + 1):
            if dx * dx + dy * dy <= radius * radius:
                shifted = np.zeros((h + 2 * r, w + 2 * r), bool)
                shifted[r + dy : r + dy + h, r + dx : r + dx + w] = m > 0
                out |= shifted[r : r + h, r : r + w]
    return out


def test_disk_kernel_is_euclidean_and_not_ellipse():
    k = M.disk_kernel(10)
    yy, xx = np.mgrid[-10:11, -10:11]
    np.testing.assert_array_equal(k, (xx**2 + yy**2 <= 100).astype(np.uint8))
    assert k.sum() == 317  # lattice points in a radius-10 disk
    assert (k != cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (21, 21))).any()
    assert M.disk_kernel(0).tolist() == [[1]]
    with pytest.raises(InputError):
        M.disk_kernel(-1)


@pytest.mark.parametrize("radius", [1, 2.5, 10])
def test_dilate_numpy_matches_shift_reference(radius):
    m = _random_mask(1)
    np.testing.assert_array_equal(M.dilate(m, radius), _dilate_loop(m, radius))


@pytest.mark.parametrize("engine", ["kornia", "conv"])
@pytest.mark.parametrize("radius", [1, 3, 10, 10.5])
def test_dilate_torch_equals_cv2_exactly(engine, radius):
    m = _random_mask(2)
    ref = cv2.dilate(m, M.disk_kernel(radius)).astype(bool)
    out = T.dilate(torch.from_numpy(m).float()[None, None], radius, engine=engine)
    assert out.shape == (1, 1, *m.shape)
    np.testing.assert_array_equal(out[0, 0].numpy() > 0.5, ref)


@pytest.mark.parametrize("radius", [2, 10])
def test_close_torch_equals_cv2_and_keeps_size(radius):
    m = _random_mask(3)
    ref = cv2.morphologyEx(m, cv2.MORPH_CLOSE, M.disk_kernel(radius)).astype(bool)
    np.testing.assert_array_equal(M.close(m, radius), ref)
    np.testing.assert_array_equal(T.close(torch.from_numpy(m).float()[None, None], radius)[0, 0].numpy() > 0.5, ref)
    # A disk with a small hole: the hole fills, the outline stays where it was.
    disk = np.zeros((80, 80), np.uint8)
    cv2.circle(disk, (40, 40), 20, 1, -1)
    holed = disk.copy()
    cv2.circle(holed, (44, 36), 3, 0, -1)
    np.testing.assert_array_equal(M.close(holed, 10), disk.astype(bool))


def test_soft_dilate_equals_binary_dilate_and_gradcheck():
    m = torch.from_numpy(_random_mask(4, 32, 40)).double()[None, None]
    np.testing.assert_array_equal(T.soft_dilate(m, 3).numpy() > 0.5, T.dilate(m, 3).numpy() > 0.5)
    np.testing.assert_array_equal(T.dilate(m, 3)[0, 0].numpy() > 0.5, M.dilate(m[0, 0].numpy(), 3))
    assert torch.allclose(T.soft_dilate(m, 3), T.dilate(m, 3))
    p = torch.rand(1, 1, 7, 8, dtype=torch.float64).mul(0.8).add(0.1).requires_grad_()
    assert torch.autograd.gradcheck(lambda x: T.soft_dilate(x, 1.5), (p,))
    assert torch.autograd.gradcheck(lambda x: T.soft_mask(x, 0.5, 0.1), (p,))
    # kornia's max dilation of a soft mask: gradient of a max with distinct values.
    assert torch.autograd.gradcheck(lambda x: T.dilate(x, 1), (p,))


def test_binary_and_soft_mask_values():
    p = np.array([[0.2, 0.5, 0.51], [0.0, 1.0, 0.49]], np.float32)
    np.testing.assert_array_equal(M.binary_mask(p, 0.5), [[False, False, True], [False, True, False]])
    t = torch.from_numpy(p)[None, None]
    np.testing.assert_array_equal(T.binary_mask(t, 0.5)[0, 0].numpy(), M.binary_mask(p, 0.5))
    s = T.soft_mask(t.double(), 0.5, 0.01)[0, 0].numpy()
    np.testing.assert_allclose(s, 1 / (1 + np.exp(-(p.astype(np.float64) - 0.5) / 0.01)), rtol=1e-6)


def test_canny_kornia_agrees_with_cv2_on_masks():
    for seed in range(3):
        m = _random_mask(10 + seed)
        ref = cv2.Canny(m * 255, 100, 200, L2gradient=True) > 0
        np.testing.assert_array_equal(M.mask_edges(m), ref)
        ours = T.mask_edges(torch.from_numpy(m).float()[None, None])[0, 0].numpy() > 0
        # On a 0/1 mask every step is far above both thresholds and the 3x3 Sobel + NMS tie rules
        # are the same, so the two agree pixel for pixel; allow 1% for OpenCV version drift.
        assert ref.sum() > 100
        assert (ours ^ ref).sum() <= 0.01 * ref.sum()


def test_grid_origin_matches_pooling_cell_centre():
    for window, stride in [(40, 4), (40, 8), (40, 40), (36, 4), (8, 1), (12, 3)]:
        for i in range(4):
            assert M.grid_origin(window, stride) + stride * i == cell_centre(i, window, stride)
    with pytest.raises(InputError):
        M.grid_origin(10, 4)


def test_upsample_to_is_bilinear_between_cell_centres():
    rng = np.random.default_rng(0)
    grid = rng.random((6, 9)).astype(np.float32)
    window, stride, size = 40, 4, (23, 37)
    out = M.upsample_to(grid, size, window=window, stride=stride)
    c = [cell_centre(i, window, stride) for i in range(9)]
    r = [cell_centre(i, window, stride) for i in range(6)]
    # Reference: separable np.interp (which repeats the edge values beyond the end centres).
    rows = np.stack([np.interp(np.arange(size[0]), r, grid[:, j]) for j in range(9)], 1)
    ref = np.stack([np.interp(np.arange(size[1]), c, rows[i]) for i in range(size[0])])
    np.testing.assert_allclose(out, ref, atol=1e-6)
    t = T.upsample_to(torch.from_numpy(grid)[None, None].double(), size, window=window, stride=stride)
    np.testing.assert_allclose(t[0, 0].numpy(), ref, atol=1e-9)
    g = torch.rand(1, 1, 3, 4, dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(lambda x: T.upsample_to(x, (9, 11), window=8, stride=4), (g,))
    with pytest.raises(InputError):
        M.upsample_to(grid, (0, 5), window=window, stride=stride)


def test_upsample_to_hits_cell_values_at_cell_centres():
    grid = np.arange(12, dtype=np.float32).reshape(3, 4)
    # window 9, stride 3: cell i is centred on pixel 1 + 3 i (an odd stride puts centres on pixels).
    assert M.grid_origin(9, 3) == cell_centre(0, 9, 3) == 1.0
    out = M.upsample_to(grid, (9, 12), window=9, stride=3)
    np.testing.assert_array_equal(out[1::3, 1::3], grid)
    np.testing.assert_array_equal(out[0], out[1])  # replicated before the first centre
    np.testing.assert_allclose(out[1, 2], grid[0, 0] + (grid[0, 1] - grid[0, 0]) / 3)


def test_blob_removal_and_hole_filling_match_scipy():
    from scipy import ndimage

    m = _random_mask(5)
    lab, n = ndimage.label(m, structure=np.ones((3, 3)))
    sizes = ndimage.sum(m, lab, range(1, n + 1))
    ref = np.isin(lab, 1 + np.nonzero(sizes >= 30)[0])
    np.testing.assert_array_equal(M.remove_small_blobs(m, 30), ref)
    np.testing.assert_array_equal(M.fill_holes(m), ndimage.binary_fill_holes(m))


def test_fruit_mask_growth_and_options():
    cfg = load_config()
    prob = np.zeros((100, 120), np.float32)
    cv2.circle(prob, (60, 50), 20, 0.9, -1)
    prob[5:8, 5:8] = 0.9  # 9 px speckle: under 10% of a 40 px fruit's area
    mask, growth = M.fruit_mask(prob, cfg)
    assert growth == 0 and not mask[5:8, 5:8].any()
    assert abs(int(mask.sum()) - int((prob > 0.5).sum()) + 9) <= 4  # closing keeps the size
    dil_cfg = load_config(overrides={"recognition": {"masks": {"morphology": "dilate"}}})
    dmask, growth = M.fruit_mask(prob, dil_cfg)
    assert growth == 10.0 and dmask.sum() > np.pi * 29**2
    big = load_config().with_fruit_diameter(80)
    assert M.fruit_mask(prob, big)[1] == 0


@pytest.mark.parametrize(
    "bad",
    [np.zeros((3, 4, 5)), np.full((4, 4), np.nan), np.full((4, 4), 1.5), torch.zeros(1, 2, 4, 4), "mask"],
)
def test_bad_maps_raise(bad):
    with pytest.raises(InputError):
        M.binary_mask(bad, 0.5)


@pytest.mark.parametrize(
    "bad",
    [torch.zeros(4, 4), torch.full((1, 1, 4, 4), torch.nan), torch.full((1, 1, 4, 4), 1.5), torch.zeros(1, 2, 4, 4)],
)
def test_bad_tensor_maps_raise(bad):
    with pytest.raises(InputError):
        T.binary_mask(bad, 0.5)
    with pytest.raises(InputError):
        T.binary_mask(bad.numpy(), 0.5)


def test_runtime_import_without_torch():
    code = (
        "import sys; sys.modules['torch'] = None; sys.modules['kornia'] = None\n"
        "import numpy as np, litchi_torch.recognition as r\n"
        "from litchi_torch.config import load_config\n"
        "p = np.zeros((60, 80), np.float32); p[10:40, 20:50] = 0.9\n"
        'print(len(r.find_circles(p, load_config(), method="distance")))\n'
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    assert int(done.stdout.strip()) >= 1
