"""The images NCC compares: grey and the colour differences, with their blur."""

from __future__ import annotations

import numpy as np
import pytest

from litchi_torch.errors import InputError
from litchi_torch.stereo.channels import matching_channel


def test_matching_channel_values_and_errors() -> None:
    rgb = np.array([[[255, 0, 0], [0, 255, 0], [30, 60, 90]]], np.uint8)
    np.testing.assert_allclose(matching_channel(rgb, "grey")[0], [1 / 3, 1 / 3, 60 / 255], atol=1e-6)
    np.testing.assert_allclose(matching_channel(rgb, "r_minus_g")[0], [1.0, 0.0, 0.5 - 15 / 255], atol=1e-6)
    np.testing.assert_allclose(matching_channel(rgb, "r_minus_b")[0], [1.0, 0.5, 0.5 - 30 / 255], atol=1e-6)
    with pytest.raises(InputError, match="match channel"):
        matching_channel(rgb, "blue")
    with pytest.raises(InputError, match="uint8"):
        matching_channel(rgb.astype(np.float32), "grey")
    # The blur is a Gaussian of the given sigma with replicated borders (a numpy reference).
    img = np.random.default_rng(3).integers(0, 256, (24, 30, 3), dtype=np.uint8)
    sigma, radius = 2.0, 8  # cv2 takes 2 * ceil(4 sigma) + 1 taps for float images
    k = np.exp(-0.5 * (np.arange(-radius, radius + 1) / sigma) ** 2)
    k /= k.sum()
    ref = np.pad(matching_channel(img, "r_minus_g").astype(np.float64), radius, mode="edge")
    ref = np.apply_along_axis(lambda v: np.convolve(v, k, mode="valid"), 0, ref)
    ref = np.apply_along_axis(lambda v: np.convolve(v, k, mode="valid"), 1, ref)
    np.testing.assert_allclose(matching_channel(img, "r_minus_g", sigma), ref, atol=1e-5)
