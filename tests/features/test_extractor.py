"""The feature extractor: shapes, the patch contract, standardisation, gradients and ONNX parity."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from litchi_torch.config import Config, FeatureConfig
from litchi_torch.errors import ConfigError, InputError
from litchi_torch.feature_maps import FEATURE_NAMES
from litchi_torch.features.colour import colour_window_means
from litchi_torch.features.extractor import FeatureExtractor
from litchi_torch.features.pooling import cell_centre, patch_cell_index
from litchi_torch.features.texture import tamura_features
from litchi_torch.sessions import make_session
from litchi_torch.training.export import export_onnx


def _image(h: int, w: int, seed: int = 0) -> torch.Tensor:
    """A smooth, textured test image (random noise would make every texture feature trivial)."""
    g = torch.Generator().manual_seed(seed)
    coarse = torch.rand(1, 3, h // 8 + 1, w // 8 + 1, generator=g)
    smooth = torch.nn.functional.interpolate(coarse, size=(h, w), mode="bilinear", align_corners=False)
    return (0.8 * smooth + 0.2 * torch.rand(1, 3, h, w, generator=g)).clamp(0, 1)


def test_output_is_the_ten_named_channels_on_the_strided_grid() -> None:
    fx = FeatureExtractor(FeatureConfig())
    rgb = _image(96, 130)
    out = fx.raw(rgb)
    assert out.shape == (1, len(FEATURE_NAMES), 24, 33)
    torch.testing.assert_close(out[:, :4], colour_window_means(rgb, fx.cfg.colour_window, 4))
    torch.testing.assert_close(out[:, 4:], tamura_features(rgb.mean(1, keepdim=True), fx.cfg))


def test_patch_feature_is_the_map_value_at_the_patch_centre() -> None:
    """Training (patches) and inference (whole images) share one operator."""
    fx = FeatureExtractor(FeatureConfig())
    rgb = _image(120, 160, seed=3)
    patches = torch.stack([rgb[0, :, 20:60, 40:80], rgb[0, :, 64:104, 100:140]])
    feats = fx.patch_features(patches, raw=True)
    for k, patch in enumerate(patches):
        c = patch_cell_index(40, 4)
        assert cell_centre(c, 40, 4) == 19.5  # the patch's own centre pixel
        torch.testing.assert_close(feats[k], fx.raw(patch[None])[0, :, c, c])
    # On the whole image, the colour of the cell centred on a block-aligned patch is the patch's colour
    # exactly (texture differs by its context beyond the patch border).
    whole = fx.raw(rgb)
    # Patch 0 spans rows 20..59, cols 40..79: its centre (39.5, 59.5) is cell (9, 14) of the image grid.
    assert cell_centre(9, 40, 4) == 39.5 and cell_centre(14, 40, 4) == 59.5
    torch.testing.assert_close(whole[0, :4, 9, 14], feats[0, :4], atol=1e-4, rtol=1e-5)
    nb = fx.patch_features(patches, neighbourhood=True)
    assert nb.shape == (2, 10, 3, 3)
    torch.testing.assert_close(nb[:, :, 1, 1], fx.patch_features(patches))


@pytest.mark.parametrize("colour_window", [8, 16, 40])
def test_colour_is_the_mean_of_the_centred_colour_window(colour_window: int) -> None:
    """A plain numpy loop: R - B and I of a cell are the means over the colour_window x colour_window
    pixels centred on the cell centre, which is also the texture window's centre."""
    fx = FeatureExtractor(FeatureConfig(colour_window=colour_window))
    rgb = _image(64, 80, seed=5)
    out = fx.raw(rgb)[0].numpy()
    img = rgb[0].numpy()
    half = colour_window // 2
    for i, j in [(6, 8), (9, 10), (7, 12)]:
        cy, cx = cell_centre(i, 40, 4), cell_centre(j, 40, 4)
        y0, x0 = int(cy + 0.5) - half, int(cx + 0.5) - half
        win = img[:, y0 : y0 + colour_window, x0 : x0 + colour_window]
        assert abs(out[0, i, j] - (win[0] - win[2]).mean()) < 1e-5
        assert abs(out[1, i, j] - win.mean()) < 1e-5


@pytest.mark.parametrize("colour_window", [12, 44])
def test_colour_window_must_share_the_texture_window_centre(colour_window: int) -> None:
    with pytest.raises(ConfigError, match="colour_window"):
        Config(features=FeatureConfig(colour_window=colour_window))


def test_standardisation_buffers() -> None:
    fx = FeatureExtractor(FeatureConfig())
    raw = torch.randn(50, 10) * 3 + 7
    fx.fit_standardisation(raw)
    z = fx.standardise(raw)
    torch.testing.assert_close(z.mean(0), torch.zeros(10), atol=1e-5, rtol=0)
    torch.testing.assert_close(z.std(0), torch.ones(10), atol=1e-5, rtol=0)
    assert {"mean", "std"} <= set(dict(fx.named_buffers()))
    restored = FeatureExtractor(FeatureConfig())
    restored.load_state_dict(fx.state_dict())
    rgb = _image(48, 48)
    torch.testing.assert_close(restored(rgb), fx(rgb))


def test_gradcheck_small_image() -> None:
    cfg = dataclasses.replace(FeatureConfig(), window=8, stride=2, coarseness_max_k=2)
    fx = FeatureExtractor(cfg).double()
    rgb = _image(16, 16, seed=5).double().requires_grad_()
    assert torch.autograd.gradcheck(lambda x: fx(x), (rgb,), eps=1e-6, atol=1e-4)


def test_onnx_parity_on_two_sizes(tmp_path) -> None:
    fx = FeatureExtractor(FeatureConfig())
    fx.fit_standardisation(torch.randn(20, 10) + 1)
    data = export_onnx(fx, _image(96, 128), tmp_path / "fx.onnx", output_names=["features"], min_size=40)
    sess = make_session(data, threads=1)
    for h, w in [(96, 128), (121, 166)]:
        rgb = _image(h, w, seed=h)
        (got,) = sess.run(None, {"rgb": rgb.numpy()})
        want = fx(rgb).detach().numpy()
        assert got.shape == want.shape
        np.testing.assert_allclose(got, want, atol=1e-4, rtol=1e-4)


@pytest.mark.parametrize(
    "bad, message",
    [
        (torch.rand(1, 1, 64, 64), r"\(B, 3, H, W\)"),
        (torch.rand(1, 3, 32, 64), "smaller than the 40x40 window"),
        (torch.full((1, 3, 48, 48), float("inf")), "NaN or inf"),
        (torch.rand(1, 3, 48, 48).double() * 255, r"\[0, 1\]"),
    ],
)
def test_bad_input(bad: torch.Tensor, message: str) -> None:
    with pytest.raises(InputError, match=message):
        FeatureExtractor(FeatureConfig())(bad)


def test_patch_size_must_match_window() -> None:
    with pytest.raises(InputError, match="40x40"):
        FeatureExtractor(FeatureConfig()).patch_features(torch.rand(2, 3, 48, 48))


def test_patch_with_context_gives_exactly_the_whole_image_feature() -> None:
    """With `context_px` of surroundings, a training patch's feature is the whole-image map value."""
    fx = FeatureExtractor(FeatureConfig())
    m = fx.context_px
    assert m == 32 and m % fx.stride == 0
    rgb = _image(160, 200, seed=7)
    whole = fx.raw(rgb)
    for y0, x0 in [(40, 48), (36, 100)]:  # core patch top-left corners, multiples of the stride
        crop = rgb[:, :, y0 - m : y0 + 40 + m, x0 - m : x0 + 40 + m]
        got = fx.patch_features(crop, raw=True, context=m)[0]
        i, j = y0 // 4 + 4, x0 // 4 + 4
        torch.testing.assert_close(got, whole[0, :, i, j], atol=1e-4, rtol=1e-4)
    with pytest.raises(InputError, match="multiple of the stride"):
        fx.patch_features(crop, context=3)
