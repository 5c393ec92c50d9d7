"""Circles: known drawn disks come back; touching fruit split; merge; the Hough mapping; bad input."""

from __future__ import annotations

import dataclasses
import math

import cv2
import numpy as np
import pytest

from litchi_torch.config import load_config
from litchi_torch.errors import InputError
from litchi_torch.recognition import circle_measures as CM
from litchi_torch.recognition import circles as C
from litchi_torch.recognition import mask_detectors as MD
from litchi_torch.recognition.circles import Circle


def _draw(disks, h=200, w=260) -> np.ndarray:
    m = np.zeros((h, w), np.uint8)
    for x, y, r in disks:
        # Sub-pixel centres and radii (4 fractional bits).
        cv2.circle(m, (round(x * 16), round(y * 16)), round(r * 16), 1, -1, lineType=cv2.LINE_8, shift=4)
    return m


def _matched(found: np.ndarray, truth) -> list[tuple[float, float]]:
    """(centre error, relative radius error) of the nearest found circle for each true disk."""
    out = []
    for x, y, r in truth:
        d = np.hypot(found[:, 0] - x, found[:, 1] - y)
        k = int(np.argmin(d))
        out.append((float(d[k]), abs(found[k, 2] - r) / r))
    return out


SINGLES = [(50.3, 60.7, 15.0), (130.0, 50.0, 25.0), (210.6, 140.2, 20.4), (60.0, 150.0, 18.0)]


@pytest.mark.parametrize("method", ["distance", "hough"])
def test_isolated_disks_recovered(method):
    m = _draw(SINGLES)
    lo, hi = C.radius_range(load_config())
    assert (lo, hi) == (12.0, 31.25)
    if method == "distance":
        found = MD.detect_circles_distance(m, lo, hi, min_dist=15)
        assert len(found) == len(SINGLES)
    else:
        found = MD.detect_circles_hough(m, lo, hi, sensitivity=0.97, min_dist=15)
        # The paper's 0.97 finds every fruit but also many weak false circles (section 2.4.3).
        assert len(found) >= len(SINGLES)
    for err, rel in _matched(found, SINGLES):
        assert err < 2.0 and rel < 0.15
    assert found[:, 3].max() <= 1.0


def _pair(r1, r2, overlap, angle, x=100.0, y=100.0):
    d = (1 - overlap) * (r1 + r2)
    return [(x, y, r1), (x + d * math.cos(angle), y + d * math.sin(angle), r2)]


@pytest.mark.parametrize("r1,r2,overlap", [(20, 20, 0.2), (20, 20, 0.4), (25, 15, 0.3), (15, 15, 0.35), (25, 25, 0.4)])
def test_touching_pairs_are_split(r1, r2, overlap):
    truth = _pair(r1, r2, overlap, 0.7)
    m = _draw(truth)
    assert cv2.connectedComponents(m)[0] == 2  # one blob
    for hough_candidates in (False, True):
        found = MD.detect_circles_distance(m, 12, 31.25, min_dist=15, hough_candidates=hough_candidates)
        assert len(found) == 2
        for err, rel in _matched(found, truth):
            assert err < 2.0 and rel < 0.15


def test_tight_triple_needs_hough_candidates():
    r, o = 20.0, 0.35
    d = (1 - o) * 2 * r
    truth = [(100, 100, r), (100 + d, 100, r), (100 + d / 2, 100 + d * math.sqrt(3) / 2, r)]
    m = _draw(truth)
    only_peaks = MD.detect_circles_distance(m, 12, 31.25, min_dist=15, hough_candidates=False)
    both = MD.detect_circles_distance(m, 12, 31.25, min_dist=15, hough_candidates=True)
    # The three centres are no distance peaks (the distance rises toward the middle of the group) ...
    assert len(only_peaks) < 3
    # ... but their outer arcs vote for them in the Hough accumulator.
    assert len(both) == 3
    for err, rel in _matched(both, truth):
        assert err < 3.0 and rel < 0.15


def test_support_and_fill_values():
    m = _draw([(100, 100, 20)])
    sd = CM.signed_distance(m)
    s = CM.circle_support(np.array([[100, 100, 20], [100, 100, 10], [200, 40, 15], [0, 0, 20]], float), sd)
    assert s[0] == 1.0 and s[1] == 0.0 and s[2] == 0.0
    f = CM.circle_fill(np.array([[100, 100, 20], [120, 100, 20], [200, 40, 10]], float), m)
    assert f[0] > 0.95 and 0.2 < f[1] < 0.6 and f[2] == 0.0
    # Outside-the-image samples do not count: a disk cut by the border is fully supported.
    edge = _draw([(0, 100, 20)])
    assert CM.circle_support(np.array([[0.0, 100, 20]]), CM.signed_distance(edge))[0] == 1.0


def test_hough_params_mapping():
    p = MD.hough_params(0.97, 12)
    assert p["param2"] == pytest.approx(0.03 * 2 * math.pi * 12)
    assert MD.hough_params(1.0, 12)["param2"] == 1.0
    with pytest.raises(InputError):
        MD.hough_params(1.5, 12)


def test_merge_circles_greedy_weighted():
    cs = [
        Circle(10, 10, 20, 0.9, frozenset({"a"})),
        Circle(20, 10, 22, 0.3, frozenset({"b"})),  # 10 px from the first: merged
        Circle(32, 10, 20, 0.8, frozenset({"c"})),  # 22 px from the first, 12 from the second: kept
        Circle(100, 100, 15, 0.5),
    ]
    out = C.merge_circles(cs, 15)
    assert len(out) == 3
    first = out[0]
    assert first.sources == {"a", "b"} and first.score == 0.9
    assert first.x == pytest.approx((10 * 0.9 + 20 * 0.3) / 1.2) and first.r == pytest.approx(
        (20 * 0.9 + 22 * 0.3) / 1.2
    )
    assert out[1].sources == {"c"} and out[2].sources == frozenset()
    assert C.merge_circles([], 15) == []
    assert first.box == (first.x - first.r, first.y - first.r, first.x + first.r, first.y + first.r)
    assert first.to_dict()["sources"] == ["a", "b"]


@pytest.mark.parametrize("method", ["distance", "hough"])
def test_find_circles_from_probability_map(method):
    cfg = load_config()
    truth = [(60.0, 60.0, 20.0), *_pair(18, 22, 0.3, 0.2, x=160, y=120)]
    prob = _draw(truth).astype(np.float32) * 0.8 + 0.1
    found = C.find_circles(prob, cfg, source="svm", method=method)
    assert all(c.sources == {"svm"} for c in found)
    errs = _matched(C.circles_to_array(found), truth)
    if method == "distance":
        assert len(found) == 3
    assert sum(e < 2.0 and r < 0.15 for e, r in errs) >= (3 if method == "distance" else 2)
    # Paper mode: dilation grows the blobs by 10 px; the radius comes back to the fruit's.
    dil = load_config(overrides={"recognition": {"masks": {"morphology": "dilate"}}})
    found = C.find_circles(prob[:, :120], dil, method="distance")
    assert len(found) == 1 and abs(found[0].r - 20) < 3 and math.hypot(found[0].x - 60, found[0].y - 60) < 2


def test_scale_with_fruit_diameter():
    cfg = load_config().with_fruit_diameter(80)
    assert C.radius_range(cfg) == (24.0, 62.5)
    prob = _draw([(120, 110, 40)], h=240, w=260).astype(np.float32)
    (c,) = C.find_circles(prob, cfg, method="distance")
    assert abs(c.r - 40) < 0.15 * 40 and math.hypot(c.x - 120, c.y - 110) < 2


def test_bad_input():
    m = _draw(SINGLES)
    with pytest.raises(InputError):
        MD.detect_circles_distance(m, 30, 20, min_dist=15)
    with pytest.raises(InputError):
        MD.detect_circles_hough(m, 0.1, 0.5, sensitivity=0.97, min_dist=15)
    with pytest.raises(InputError):
        MD.detect_circles_distance(np.zeros((2, 3, 4)), 12, 30, min_dist=15)
    with pytest.raises(InputError):
        MD.detect_circles_distance(np.full((10, 10), np.nan), 12, 30, min_dist=15)
    with pytest.raises(InputError):
        C.find_circles(np.full((20, 20), np.nan, np.float32), load_config(), method="distance")
    with pytest.raises(InputError):
        C.find_circles(m.astype(np.float32), load_config(), method="ransac")
    assert MD.detect_circles_distance(np.zeros((30, 30), np.uint8), 12, 30, min_dist=15).shape == (0, 4)
    assert MD.detect_circles_hough(np.zeros((30, 30), np.uint8), 12, 30, sensitivity=0.97, min_dist=15).shape == (0, 4)


def _extents_reference(xyr: np.ndarray, mask: np.ndarray, reach: float) -> np.ndarray:
    """Brute force over every pixel and every circle (no rival pruning, no windows)."""
    ys, xs = np.nonzero(mask)
    nd = np.hypot(xs[None, :] - xyr[:, :1], ys[None, :] - xyr[:, 1:2]) / xyr[:, 2:3]
    owner = nd.argmin(0)
    out = []
    for i, (x, y, r) in enumerate(xyr):
        own = (owner == i) & (nd[i] <= reach)
        out.append(
            (xs[own].min(), ys[own].min(), xs[own].max(), ys[own].max()) if own.any() else (x - r, y - r, x + r, y + r)
        )
    return np.array(out, np.float64)


def test_mask_extents_match_brute_force_voronoi_split():
    # A large and a small overlapping disk, an elongated blob, a lone speckle beyond every reach.
    m = _draw([(60.0, 60.0, 24.0), (98.0, 70.0, 12.0)])
    cv2.ellipse(m, (180, 100), (12, 30), 0, 0, 360, 1, -1)
    m[190, 20] = 1
    xyr = np.array([(60.0, 60.0, 24.0), (98.0, 70.0, 12.0), (180.0, 100.0, 12.0), (20.0, 20.0, 5.0)])
    for reach in (1.0, 1.5, 3.0):
        got = C.mask_extents(xyr, m, reach)
        np.testing.assert_array_equal(got, _extents_reference(xyr, m, reach))
    # The elongated fruit: its label follows the mask's 61 px height where its circle's square is 24.
    np.testing.assert_array_equal(C.mask_extents(xyr, m, 3.0)[2], (168, 70, 192, 130))
    # A morphology growth is taken off each side; a circle owning no pixel keeps its square.
    np.testing.assert_array_equal(C.mask_extents(xyr, m, 3.0, growth=2.0)[2], (170, 72, 190, 128))
    np.testing.assert_array_equal(C.mask_extents(xyr, m, 1.0)[3], (15, 15, 25, 25))


def test_merge_averages_extents_and_find_circles_sets_them():
    a = Circle(10.0, 10.0, 5.0, 1.0, extent=(4.0, 6.0, 16.0, 14.0))
    b = Circle(12.0, 10.0, 5.0, 0.5)  # no extent: its label is the square (7, 5, 17, 15)
    (m,) = C.merge_circles([a, b], 15.0)
    np.testing.assert_allclose(
        m.extent, ((4 + 0.5 * 7) / 1.5, (6 + 0.5 * 5) / 1.5, (16 + 0.5 * 17) / 1.5, (14 + 0.5 * 15) / 1.5)
    )
    assert m.box == m.extent
    assert C.merge_circles([Circle(10.0, 10.0, 5.0), Circle(12.0, 10.0, 5.0)], 15.0)[0].extent is None
    cfg = load_config()
    prob = np.zeros((120, 160), np.float32)
    cv2.ellipse(prob, (80, 60), (18, 22), 0, 0, 360, 1.0, -1)
    found = C.find_circles(prob, cfg, method="distance")
    assert cfg.recognition.clusters.label_source == "union"  # needs the mask boxes too
    assert len(found) == 1 and found[0].extent == (62.0, 38.0, 98.0, 82.0)  # the ellipse, not the circle
    rc = dataclasses.replace(
        cfg.recognition, clusters=dataclasses.replace(cfg.recognition.clusters, label_source="circle")
    )
    assert C.find_circles(prob, dataclasses.replace(cfg, recognition=rc), method="distance")[0].extent is None


def test_aspect_box_merge_and_find_circles_carry_a_judges_aspect():
    """A CNN judge's aspect shapes the circle's box around its centre, keeping the mean half-side r."""
    c = Circle(50.0, 40.0, 10.0, aspect=1.5)
    x1, y1, x2, y2 = c.box
    assert (x2 - x1) / (y2 - y1) == pytest.approx(1.5) and ((x2 - x1) + (y2 - y1)) / 4 == pytest.approx(10.0)
    assert ((x1 + x2) / 2, (y1 + y2) / 2) == (50.0, 40.0)
    assert Circle(50.0, 40.0, 10.0).box == (40.0, 30.0, 60.0, 50.0)  # aspect 1: the paper's square
    (m,) = C.merge_circles([Circle(10.0, 10.0, 5.0, 0.75, aspect=2.0), Circle(12.0, 10.0, 5.0, 0.25, aspect=0.5)], 15.0)
    assert m.aspect == pytest.approx(math.exp(0.75 * math.log(2.0) + 0.25 * math.log(0.5)))  # weighted geometric mean
    cfg = load_config()
    rc = dataclasses.replace(
        cfg.recognition, clusters=dataclasses.replace(cfg.recognition.clusters, label_source="circle")
    )
    prob = np.zeros((120, 160), np.float32)
    cv2.circle(prob, (80, 60), 20, 1.0, -1)
    cands = np.array([[80.0, 60.0, 20.0, 0.9, 1.8]])
    (found,) = C.find_circles(prob, dataclasses.replace(cfg, recognition=rc), method="image", candidates=cands)
    assert found.aspect == pytest.approx(1.8) and found.extent is None
    x1, y1, x2, y2 = found.box
    assert (x2 - x1) / (y2 - y1) == pytest.approx(1.8)


def test_find_circles_without_the_merge_keeps_small_touching_fruit_apart():
    """``merge=False`` (a judge's circles): two 14 px fruit touching stay two and unaveraged; the
    centre rule still takes a circle found twice for one."""
    cfg = load_config()
    rc = dataclasses.replace(
        cfg.recognition,
        clusters=dataclasses.replace(cfg.recognition.clusters, label_source="circle"),
        candidates=dataclasses.replace(cfg.recognition.candidates, min_fill=0.0),
    )
    cfg = dataclasses.replace(cfg, recognition=rc)
    prob = np.ones((120, 160), np.float32)
    cands = np.array([[50.0, 60.0, 7.0, 0.9], [63.0, 60.0, 7.0, 0.8], [51.0, 61.0, 7.5, 0.7]])
    assert len(C.find_circles(prob, cfg, method="image", candidates=cands)) == 1  # 13 px apart, under the 15 px merge
    kept = C.find_circles(prob, cfg, method="image", candidates=cands, merge=False)
    assert [(c.x, c.y, c.r, c.score) for c in kept] == [(50.0, 60.0, 7.0, 0.9), (63.0, 60.0, 7.0, 0.8)]
