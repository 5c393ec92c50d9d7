"""Block and window means against plain numpy loops, border cells included."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from litchi_torch.features.pooling import block_mean, window_mean


def _loop_window_mean(img: np.ndarray, window: int, stride: int) -> np.ndarray:
    """The definition, cell by cell: the image's edge pixels repeated up to a multiple of the
    stride, its ``stride`` blocks averaged, and each cell the mean of the ``n x n`` blocks around it
    (``(n - 1) // 2`` before, ``n // 2`` after, ``n = window / stride``), edge blocks repeated."""
    h, w = img.shape
    rows, cols = -(-h // stride), -(-w // stride)
    padded = np.pad(img, ((0, rows * stride - h), (0, cols * stride - w)), mode="edge")
    blocks = padded.reshape(rows, stride, cols, stride).mean(axis=(1, 3))
    n = window // stride
    a = (n - 1) // 2
    out = np.zeros((rows, cols))
    for i in range(rows):
        for j in range(cols):
            ii = np.clip(np.arange(i - a, i - a + n), 0, rows - 1)
            jj = np.clip(np.arange(j - a, j - a + n), 0, cols - 1)
            out[i, j] = blocks[np.ix_(ii, jj)].mean()
    return out


@pytest.mark.parametrize(
    "h, w, window, stride", [(37, 50, 40, 4), (48, 64, 40, 4), (23, 31, 12, 4), (20, 26, 9, 3), (11, 13, 4, 4)]
)
def test_window_mean_equals_the_loop(h: int, w: int, window: int, stride: int) -> None:
    img = np.random.default_rng(h * w).random((h, w))
    got = window_mean(torch.from_numpy(img)[None, None], window, stride)[0, 0].numpy()
    np.testing.assert_allclose(got, _loop_window_mean(img, window, stride), atol=1e-12)


def test_block_mean_repeats_the_edges() -> None:
    img = np.arange(5 * 7, dtype=np.float64).reshape(5, 7)
    got = block_mean(torch.from_numpy(img)[None, None], 4)[0, 0].numpy()
    padded = np.pad(img, ((0, 3), (0, 1)), mode="edge")
    np.testing.assert_allclose(got, padded.reshape(2, 4, 2, 4).mean(axis=(1, 3)))


def test_window_not_a_multiple_of_the_stride() -> None:
    with pytest.raises(ValueError, match="multiple of stride"):
        window_mean(torch.zeros(1, 1, 8, 8), 10, 4)
