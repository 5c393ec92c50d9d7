"""The working image's coordinates: its scale, the way back to input px by pixel centres, and the
aspect limits, against hand-computed values."""

from __future__ import annotations

import numpy as np
import pytest

from litchi_torch.config import load_config
from litchi_torch.recognition import Circle, Cluster
from litchi_torch.runtime.coordinates import (
    aspect_limits,
    circle_to_input,
    cluster_to_input,
    px_to_input,
    rescale_circles,
    working_image,
    working_scale,
)


def test_working_scale_fits_the_image_and_makes_the_fruit_a_window_across() -> None:
    cfg = load_config()  # 640x480 working size, a 40 px window and fruit
    assert working_scale(1280, 960, cfg) == (0.5, 0.5)
    assert working_scale(1280, 960, cfg.with_fruit_diameter(20.0)) == (1.0, 1.0)  # smaller fruit: enlarged
    # Fruit twice as high as wide: the height is fitted unstretched (960 / 2 into 480), then halved.
    assert working_scale(1280, 960, cfg.with_fruit_aspect(2.0)) == (0.5, 0.25)
    work, scales = working_image(np.zeros((960, 1280, 3), np.uint8), cfg.with_fruit_aspect(2.0))
    assert work.shape == (240, 640, 3) and scales == (0.5, 0.25)


def test_pixel_centres_map_back_to_the_input() -> None:
    # Halved, working pixel 0 averages input pixels 0 and 1: its centre is at 0.5 there.
    assert px_to_input(0.0, 0.5) == 0.5 and px_to_input(3.0, 2.0) == pytest.approx(1.25)
    # At scales (0.5, 0.25) a working circle's box maps to a rectangle twice as high as wide.
    got = circle_to_input(Circle(10.0, 10.0, 5.0, score=0.9), 0.5, 0.25)
    assert (got.x, got.y, got.r, got.score) == (20.5, 41.5, 10.0, 0.9)
    assert got.box == pytest.approx((10.5, 21.5, 30.5, 61.5))
    round_one = circle_to_input(Circle(10.0, 10.0, 5.0), 0.5, 0.5)
    assert round_one.extent is None and round_one.box == pytest.approx((10.5, 10.5, 30.5, 30.5))
    cluster = cluster_to_input(Cluster("B", (0, 1), (-2.0, 1.0, 50.0, 20.0), (0.0, 1.0, 8.0, 9.0)), 0.5, 0.5, 80, 60)
    assert cluster.box == (0.0, 2.5, 79.0, 40.5) and cluster.seen_box == (0.5, 2.5, 16.5, 18.5)
    assert cluster.members == (0, 1)


def test_rescale_circles_passes_through_the_input_px() -> None:
    rows = np.array([[10.0, 4.0, 3.0, 0.7], [0.0, 0.0, 1.0, 0.2]])
    s_a, ratio = 0.8, 1 / 0.6
    got = rescale_circles(rows, ratio)
    # Into input px by the pixel-centre rule, then into the image ``ratio`` times as large.
    xy_in = (rows[:, :2] + 0.5) / s_a - 0.5
    want_xy = (xy_in + 0.5) * (s_a * ratio) - 0.5
    np.testing.assert_allclose(got[:, :2], want_xy)
    np.testing.assert_allclose(got[:, 2], rows[:, 2] * ratio)
    np.testing.assert_array_equal(got[:, 3], rows[:, 3])
    assert rows[0, 0] == 10.0  # the input is not changed


def test_aspect_limits_keep_the_working_image_a_window_high_and_wide() -> None:
    cfg = load_config()
    for w, h in ((1000, 100), (100, 1000)):
        lo, hi = aspect_limits(w, h, cfg)
        for aspect in (lo, hi):
            if aspect in (0.25, 4.0):
                continue  # the range's own bounds
            sx, sy = working_scale(w, h, cfg.with_fruit_aspect(aspect))
            assert min(w * sx, h * sy) == pytest.approx(cfg.features.window)
    assert aspect_limits(640, 480, cfg) == (0.25, 4.0)
