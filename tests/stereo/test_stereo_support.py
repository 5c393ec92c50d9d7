"""NCC under adaptive support weights: against a loop of its definition, its limits, and the matcher."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from litchi_torch.config import load_config
from litchi_torch.config.loading import with_overrides
from litchi_torch.errors import InputError
from litchi_torch.nn import ncc as torch_ncc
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
    for level in (0.05, 0.5, 0.95):
        flat = view.copy()
        flat[:, 30:, 0] = level
        scores = support_ncc(flat, view[2:13, 2:13], 10.0, centre_weights(11, 11, 5.0))
        assert (scores[:, 30:] == -1.0).all() and (scores[:, :10] > -1.0).all()
    with pytest.raises(InputError, match="colour planes"):
        support_ncc(view[..., 0], view[2:13, 2:13, 0], 10.0, centre_weights(11, 11, 5.0))
    with pytest.raises(InputError, match="RGB view of the same size"):
        with_colour(view[..., 0], rgb[:10])


def test_windows_of_another_colour_score_minus_one_not_rounding() -> None:
    """A red box searched along a strip that turns green: at a tight colour scale the green
    windows' weights are a millionth of the box's own, below float32 rounding of the sums. They
    score -1; where the box's colour is, the scores are the float64 loop's."""
    rng = np.random.default_rng(5)
    grey = cv2.GaussianBlur(rng.integers(0, 256, (14, 60)).astype(np.uint8), (0, 0), 1.0)
    rgb = np.zeros((14, 60, 3), np.uint8)
    rgb[..., 0], rgb[..., 2] = grey // 2 + 100, 40
    rgb[:, 30:, 0], rgb[:, 30:, 1] = 40, grey[:, 30:] // 2 + 100  # the right half green
    view = with_colour(matching_channel(rgb, "grey"), rgb)
    template = view[1:13, 4:16]  # an even side: the colour reference is the 3x3 at h // 2
    spatial = centre_weights(12, 12, 6.0)
    got = support_ncc(view, template, 5.0, spatial)
    want = _loop(view, template, 5.0, 6.0, None)
    assert got.shape == want.shape == (3, 49)
    assert (got[:, 30:] == -1.0).all()  # every window wholly green
    np.testing.assert_allclose(got[:, :12], want[:, :12], atol=1e-3)  # wholly red
    assert got[1, 4] == pytest.approx(1.0, abs=1e-5)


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


def test_a_cluster_box_is_weighted_about_its_fruit_not_its_centre() -> None:
    """A box whose centre lies on the wall but which holds the square, given as its fruit: about
    its centre it takes the wall's disparity, about its fruit the square's."""
    left, right = _edge_pair()
    box = [(85.0, 25.0, 165.0, 95.0)]  # centre (125, 60) on the wall; the square fills columns 85-109
    cfg = with_overrides(
        load_config(),
        {"stereo": {"matching": {"channel": "grey", "blur_sigma_px": 0.0, "support_colour_lab": 5.0}}},
    )
    views = matching_views(left, right, cfg.stereo.matching, 0.0)
    about_centre = match_clusters(*views, box, cfg, (0.0, 30.0))[0]
    about_fruit = match_clusters(*views, box, cfg, (0.0, 30.0), box_fruit=[[(95.0, 60.0, 15.0)]])[0]
    assert about_centre.matched and abs(about_centre.disparity - 4) < 0.5
    assert about_fruit.matched and abs(about_fruit.disparity - 14) < 0.5
    with pytest.raises(InputError, match="have their own scorer"):
        match_clusters(*views, box, cfg, (0.0, 30.0), ncc=torch_ncc.match_template)
    rgba = np.dstack([left, np.full(left.shape[:2], 255, np.uint8)])  # four planes, but an image
    with pytest.raises(InputError, match="grey \\(H, W\\) or RGB"):
        match_clusters(rgba, rgba, box, cfg, (0.0, 30.0))
