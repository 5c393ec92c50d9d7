"""Colour components against OpenCV's conversions and a float64 numpy reference."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
import torch

from litchi_torch.errors import InputError
from litchi_torch.features.colour import ColourComponents, colour_components, colour_window_means
from litchi_torch.features.pooling import window_mean
from litchi_torch.io import read_image


def _to_tensor(img: np.ndarray) -> torch.Tensor:
    return torch.from_numpy(np.ascontiguousarray(img)).permute(2, 0, 1)[None]


def _b_star_reference(rgb: np.ndarray) -> np.ndarray:
    """CIE b* in float64 from the definitions (sRGB curve, D65 white, 2 degree observer)."""
    lin = np.where(rgb > 0.04045, ((rgb + 0.055) / 1.055) ** 2.4, rgb / 12.92)
    y = lin @ np.array([0.2126729, 0.7151522, 0.0721750])
    z = lin @ np.array([0.0193339, 0.1191920, 0.9503041]) / 1.08883
    f = lambda t: np.where(t > (6 / 29) ** 3, np.cbrt(t), t / (3 * (6 / 29) ** 2) + 4 / 29)  # noqa: E731
    return 200.0 * (f(y) - f(z))


def _check_against_opencv(img: np.ndarray) -> None:
    ours = colour_components(_to_tensor(img))[0].permute(1, 2, 0).numpy()
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    np.testing.assert_allclose(ours[..., 0], r - b, atol=1e-6)
    np.testing.assert_allclose(ours[..., 1], (r + g + b) / 3, atol=1e-6)
    # OpenCV's float YCrCb stores Cr before Cb; full range, delta 0.5.
    np.testing.assert_allclose(ours[..., 2], cv2.cvtColor(img, cv2.COLOR_RGB2YCrCb)[..., 2], atol=1e-5)
    # OpenCV 5's float Lab goes through a quantised table (< 0.35 b* units here); the float64
    # definition is the exact reference (kornia rounds the sRGB matrix to 6 digits: < 0.01 b*).
    np.testing.assert_allclose(ours[..., 3], cv2.cvtColor(img, cv2.COLOR_RGB2Lab)[..., 2], atol=0.35)
    np.testing.assert_allclose(ours[..., 3], _b_star_reference(img.astype(np.float64)), atol=1e-2)


def test_random_image_matches_opencv() -> None:
    img = np.random.default_rng(0).random((37, 53, 3), dtype=np.float32)
    _check_against_opencv(img)


@pytest.mark.realdata
def test_real_image_matches_opencv(shared_set) -> None:
    path = sorted(shared_set("litchi", "hope_diamond").rglob("*.jpg"))[0]
    img = read_image(path)[:200, :200].astype(np.float32) / 255.0
    _check_against_opencv(img)


def test_known_values() -> None:
    red = torch.tensor([1.0, 0.0, 0.0]).view(1, 3, 1, 1)
    green = torch.tensor([0.0, 1.0, 0.0]).view(1, 3, 1, 1)
    # b* of sRGB's primaries, the textbook values (D65): red (53.24, 80.09, 67.20), green (87.73, -86.18, 83.18).
    np.testing.assert_allclose(
        colour_components(red).flatten().numpy(), [1.0, 1 / 3, 0.5 - 0.564 * 0.299, 67.20], atol=0.01
    )
    np.testing.assert_allclose(
        colour_components(green).flatten().numpy(), [0.0, 1 / 3, 0.5 - 0.564 * 0.587, 83.18], atol=0.01
    )
    # Red fruit and green leaves are both yellow-ish in b* (positive): R-B tells them apart, so the
    # classifiers need both.


def test_window_means_of_affine_components_are_exact() -> None:
    rgb = torch.rand(2, 3, 50, 61, generator=torch.Generator().manual_seed(1))
    fast = colour_window_means(rgb, 40, 4)[:, :3]
    slow = window_mean(colour_components(rgb), 40, 4)[:, :3]
    torch.testing.assert_close(fast, slow, atol=1e-5, rtol=1e-5)


@pytest.mark.realdata
def test_block_b_star_is_close_to_the_per_pixel_mean(shared_set) -> None:
    path = sorted(shared_set("litchi", "hope_diamond").rglob("*.jpg"))[1]
    rgb = _to_tensor(read_image(path).astype(np.float32) / 255.0)
    fast = colour_window_means(rgb, 40, 4)[:, 3]
    slow = window_mean(colour_components(rgb), 40, 4)[:, 3]
    err = (fast - slow).abs()
    print(
        f"\nb* block approximation on {path.name}: mean |err| {err.mean():.3f}, max {err.max():.3f}, "
        f"spread {slow.std():.2f}"
    )
    assert err.mean() < 0.02 * slow.std() and err.max() < 0.1 * slow.std()


def test_module_and_gradcheck() -> None:
    rgb = torch.rand(1, 3, 6, 7, dtype=torch.float64, generator=torch.Generator().manual_seed(2)) * 0.9 + 0.05
    torch.testing.assert_close(ColourComponents()(rgb), colour_components(rgb))
    assert torch.autograd.gradcheck(colour_components, (rgb.requires_grad_(),))


@pytest.mark.parametrize(
    "bad, message",
    [
        (torch.rand(1, 4, 8, 8), "shape"),
        (torch.rand(3, 8, 8), "shape"),
        (torch.randint(0, 255, (1, 3, 8, 8)), "floating"),
        (torch.full((1, 3, 8, 8), float("nan")), "NaN"),
        (torch.full((1, 3, 8, 8), 2.0), r"\[0, 1\]"),
    ],
)
def test_bad_input(bad: torch.Tensor, message: str) -> None:
    with pytest.raises(InputError, match=message):
        colour_components(bad)
