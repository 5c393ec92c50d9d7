"""Illumination normalisation (off by default): grey world against a numpy loop, the local
contrast against OpenCV's box filter, gradcheck and onnxruntime parity."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
import torch

from litchi_torch.errors import InputError
from litchi_torch.features.normalise import IlluminationNorm, grey_world, local_contrast
from litchi_torch.sessions import make_session
from litchi_torch.training.export import export_onnx


def _scene(h: int, w: int, seed: int = 0) -> torch.Tensor:
    """``(2, 3, h, w)`` smooth coloured images in [0, 1] with a cast and a light gradient."""
    g = torch.Generator().manual_seed(seed)
    coarse = torch.rand(2, 3, h // 16 + 2, w // 16 + 2, generator=g)
    smooth = torch.nn.functional.interpolate(coarse, size=(h, w), mode="bilinear", align_corners=False)
    ramp = torch.linspace(0.4, 1.0, w).view(1, 1, 1, w)
    cast = torch.tensor([1.0, 0.8, 0.5]).view(1, 3, 1, 1)
    return (0.15 + 0.6 * smooth * ramp * cast).clamp(0, 1)


def test_grey_world_equals_a_per_image_loop() -> None:
    rgb = _scene(48, 64)
    got = grey_world(rgb).numpy()
    for n, img in enumerate(rgb.double().numpy()):
        means = [img[c].mean() for c in range(3)]
        grey = sum(means) / 3
        for c in range(3):
            np.testing.assert_allclose(got[n, c], np.clip(img[c] * grey / (means[c] + 1e-4), 0, 1), atol=1e-6)
    # The cast is gone: the channel means are equal (no pixel clipped here).
    assert got.max() < 1.0
    np.testing.assert_allclose(got.mean(axis=(2, 3)), got.mean(axis=(1, 2, 3))[:, None].repeat(3, 1), rtol=1e-3)


def test_local_contrast_is_division_by_the_box_mean() -> None:
    """The box mean is taken on a grid 8x coarser (cheap for a 160 px box); against OpenCV's exact
    box filter (edges replicated) the output stays within a few grey levels on a smooth image."""
    rgb, size = _scene(120, 200, seed=1), 160
    got = local_contrast(rgb, size).numpy()
    for n, img in enumerate(rgb.double().numpy()):
        intensity = img.mean(axis=0)
        local = cv2.blur(intensity, (size, size), borderType=cv2.BORDER_REPLICATE)
        want = np.clip(img * (0.5 / (local + 1e-4)), 0, 1)
        err = np.abs(got[n] - want)
        assert np.median(err) < 0.02 and err.max() < 0.12, (np.median(err), err.max())
    # A flat image is mapped to 0.5 exactly, whatever its brightness.
    for level in (0.1, 0.7):
        flat = local_contrast(torch.full((1, 3, 40, 56), level), size)
        torch.testing.assert_close(flat, torch.full_like(flat, 0.5 * level / (level + 1e-4)))


@pytest.mark.parametrize("mode", ["grey_world", "local_contrast"])
def test_gradcheck(mode: str) -> None:
    # Dim values, so that no output reaches the clip at 1 (where the gradient is not defined).
    rgb = (
        0.05 + 0.1 * torch.rand(1, 3, 12, 16, dtype=torch.float64, generator=torch.Generator().manual_seed(2))
    ).requires_grad_()
    norm = IlluminationNorm(mode, window=8)
    assert float(norm(rgb).max()) < 1.0
    assert torch.autograd.gradcheck(norm, (rgb,), eps=1e-6, atol=1e-5)


@pytest.mark.parametrize("mode", ["grey_world", "local_contrast"])
def test_onnx_parity(mode: str, tmp_path) -> None:
    norm = IlluminationNorm(mode, window=40).eval()
    path = tmp_path / f"{mode}.onnx"
    export_onnx(norm, _scene(96, 128), path)
    session = make_session(path)
    for h, w in [(96, 128), (130, 172)]:
        rgb = _scene(h, w, seed=h)
        got = session.run(None, {"rgb": rgb.numpy()})[0]
        np.testing.assert_allclose(got, norm(rgb).numpy(), atol=1e-5)


def test_unknown_mode() -> None:
    with pytest.raises(InputError, match="unknown illumination normalisation 'retinex'"):
        IlluminationNorm("retinex")
