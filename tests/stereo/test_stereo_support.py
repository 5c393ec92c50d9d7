"""NCC under adaptive support weights: against a loop of its definition, its limits, and the matcher."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from litchi_torch.config import load_config
from litchi_torch.config.loading import with_overrides
from litchi_torch.errors import InputError
from litchi_torch.stereo.channels import matching_channel, matching_views
from litchi_torch.stereo.matching import match_clusters
from litchi_torch.stereo.ncc import match_template
from litchi_torch.stereo.support import centre_weights, fruit_support, support_ncc, with_colour


def _view(seed: int = 0, shape: tuple[int, int] = (30, 52)) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    rgb = cv2.GaussianBlur(rng.integers(0, 256, (*shape, 3)).astype(np.uint8), (0, 0), 1.5)
    return rgb, with_colour(matching_channel(rgb, "grey"), rgb)


def _loop(strip: np.ndarray, template: np.ndarray, c: float, s: float, extra: np.ndarray | None) -> np.ndarray:
    """The module's definition, window by window and pixel by pixel, in float64."""
    strip, template = strip.astype(np.float64), template.astype(np.float64)
    h, w = template.shape[:2]
    cy, cx = h // 2, w // 2
    centre = template[cy - 1 : cy + 2, cx - 1 : cx + 2, 1:].reshape(-1, 3).mean(axis=0)
    out = np.zeros((strip.shape[0] - h + 1, strip.shape[1] - w + 1))
    for y in range(out.shape[0]):
        for x in range(out.shape[1]):
            win = strip[y : y + h, x : x + w]
            wt = np.zeros((h, w))
            for i in range(h):
                for j in range(w):
                    d_l = np.linalg.norm(template[i, j, 1:] - centre)
                    d_r = np.linalg.norm(win[i, j, 1:] - centre)
                    near = np.hypot(i - (h - 1) / 2, j - (w - 1) / 2)
                    wt[i, j] = np.exp(-d_l / c - d_r / c - 2 * near / s) * (1.0 if extra is None else extra[i, j])
            t = template[..., 0] - (wt * template[..., 0]).sum() / wt.sum()
            v = win[..., 0] - (wt * win[..., 0]).sum() / wt.sum()
            out[y, x] = (wt * t * v).sum() / np.sqrt((wt * t * t).sum() * (wt * v * v).sum())
    return out


@pytest.mark.parametrize("extra", [False, True])
def test_support_ncc_equals_a_loop_of_its_definition(extra) -> None:
    _, view = _view()
    template = view[5:16, 20:31]
    weights = np.linspace(0.2, 1.0, template.shape[0] * template.shape[1]).reshape(template.shape[:2])
    weights = weights.astype(np.float32) if extra else None
    spatial = centre_weights(*template.shape[:2], 6.0)
    got = support_ncc(view[3:20], template, 8.0, spatial if weights is None else spatial * weights)
    want = _loop(view[3:20], template, 8.0, 6.0, weights)
    assert got.shape == want.shape == (7, 42)
    np.testing.assert_allclose(got, want, atol=1e-4)
    assert got[2, 20] == pytest.approx(1.0, abs=1e-5)  # the template's own place


def test_wide_scales_give_the_plain_ncc() -> None:
    _, view = _view(1)
    template = view[4:17, 10:23]
    plain = match_template(view[..., 0], template[..., 0])
    np.testing.assert_allclose(support_ncc(view, template, 1e6, centre_weights(13, 13, 1e6)), plain, atol=2e-4)


def test_a_flat_window_scores_minus_one_and_bad_input_is_refused() -> None:
    rgb, view = _view(2)
    flat = view.copy()
    flat[:, 30:, 0] = 0.5
    scores = support_ncc(flat, view[2:13, 2:13], 10.0, centre_weights(11, 11, 5.0))
    assert (scores[:, 30:] == -1.0).all() and (scores[:, :10] > -1.0).all()
    with pytest.raises(InputError, match="colour planes"):
        support_ncc(view[..., 0], view[2:13, 2:13, 0], 10.0, centre_weights(11, 11, 5.0))
    with pytest.raises(InputError, match="RGB view of the same size"):
        with_colour(view[..., 0], rgb[:10])


def test_fruit_support_is_about_the_fruit() -> None:
    """Spatial term 1 inside the disks, falling with the distance from them; reference colour the
    disks' mean colour (a loop over the pixels)."""
    _, view = _view(4, (40, 60))
    bounds, circles = (10, 5, 40, 30), [(20.0, 15.0, 4.0), (33.0, 22.0, 3.0)]
    template = view[5:31, 10:41]
    near, reference = fruit_support(template, bounds, circles, 8.0)
    inside = []
    for i in range(template.shape[0]):
        for j in range(template.shape[1]):
            gap = min(np.hypot(10 + j - x, 5 + i - y) - r for x, y, r in circles)
            assert near[i, j] == pytest.approx(np.exp(-2 * max(gap, 0) / 8.0), rel=1e-5)
            if gap <= 0:
                inside.append(template[i, j, 1:])
    np.testing.assert_allclose(reference, np.mean(inside, axis=0), rtol=1e-5)
    # Reference given: the pixels compare with it, not with the centre.
    ref = template[0, 0, 1:]
    got = support_ncc(view[3:35], template, 8.0, near, ref)
    assert got.shape == (32 - 26 + 1, 60 - 31 + 1) and got[2, 10] == pytest.approx(1.0, abs=1e-5)


def _edge_pair() -> tuple[np.ndarray, np.ndarray]:
    """A red textured square at disparity 14 in front of a green textured wall at disparity 4."""
    rng = np.random.default_rng(3)
    h, w = 120, 200
    wall = rng.integers(0, 256, (h, w + 40)).astype(np.uint8)
    fruit = rng.integers(0, 256, (h, w + 40)).astype(np.uint8)
    colour = lambda g, rgb: (g[..., None] * np.array(rgb, np.float32) / 255 + 30).clip(0, 255).astype(np.uint8)  # noqa: E731
    wall, fruit = (
        colour(cv2.GaussianBlur(wall, (0, 0), 1.0), (60, 200, 60)),
        colour(cv2.GaussianBlur(fruit, (0, 0), 1.0), (220, 60, 40)),
    )
    inside = np.zeros((h, w + 40), bool)
    inside[40:80, 100:130] = True
    left = np.where(inside[..., None], fruit, wall)[:, 20 : 20 + w]
    right = wall[:, 24 : 24 + w].copy()
    moved = inside[:, 34 : 34 + w]
    right[moved] = fruit[:, 34 : 34 + w][moved]
    return np.ascontiguousarray(left), np.ascontiguousarray(right)


def test_a_box_across_a_depth_edge_takes_its_centre_s_disparity() -> None:
    """A 61 px box centred on a 30 x 40 px square in front of a wall: two thirds wall, so plain NCC
    finds no shift that fits both; under support weights it finds the square's, its centre's."""
    left, right = _edge_pair()
    box = [(65.0, 30.0, 125.0, 90.0)]  # centre (95, 60): on the square (left view columns 80-109)
    base = {"channel": "grey", "blur_sigma_px": 0.0, "consistency_px": 0, "max_mean_difference": 1.0}
    plain = with_overrides(load_config(), {"stereo": {"matching": base}})
    weighted = with_overrides(load_config(), {"stereo": {"matching": {**base, "support_colour_lab": 5.0}}})
    views = {
        name: matching_views(left, right, cfg.stereo.matching, 0.0) for name, cfg in (("plain", plain), ("w", weighted))
    }
    assert views["plain"][0].shape == (120, 200) and views["w"][0].shape == (120, 200, 4)
    got_plain = match_clusters(*views["plain"], box, plain, (0.0, 30.0))[0]
    got = match_clusters(*views["w"], box, weighted, (0.0, 30.0))[0]
    assert got_plain.status == "rejected" and "below threshold" in got_plain.reason
    assert got.matched and abs(got.disparity - 14) < 0.5


def test_the_matcher_refuses_views_that_do_not_fit_its_settings() -> None:
    left, right = _edge_pair()
    box = [(85.0, 30.0, 145.0, 90.0)]
    weighted = with_overrides(load_config(), {"stereo": {"matching": {"support_colour_lab": 5.0}}})
    grey = [matching_channel(v, "grey") for v in (left, right)]
    with pytest.raises(InputError, match="need views with colour planes"):
        match_clusters(*grey, box, weighted, (0.0, 30.0))
    coloured = [with_colour(g, v) for g, v in zip(grey, (left, right))]
    with pytest.raises(InputError, match="are for adaptive support weights"):
        match_clusters(*coloured, box, load_config(), (0.0, 30.0))
    with pytest.raises(InputError, match="both views with colour planes"):
        match_clusters(coloured[0], grey[1], box, weighted, (0.0, 30.0))
