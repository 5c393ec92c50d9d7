"""The matcher's check on real stereo pairs: box placement, the truth it reads, and the real pairs."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from litchi_torch.config import load_config
from litchi_torch.config.loading import with_overrides
from litchi_torch.errors import DataError, InputError
from litchi_torch.stereo.real_pairs import (
    REAL_PAIRS,
    check_matcher,
    load_real_pair,
    place_boxes,
    summarise,
    visible_in_right,
)

#: Disparities of the two layers of the made pair (px).
BACK, FRONT = 6, 15


def _layered_pair(seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A textured back plane at disparity BACK and a textured square in front at FRONT, the right
    view made by shifting each layer (x_right = x_left - d), with the left view's true disparity."""
    rng = np.random.default_rng(seed)
    h, w = 160, 260
    back = cv2.GaussianBlur(rng.integers(0, 256, (h, w + 40, 3)).astype(np.uint8), (0, 0), 1.2)
    front = cv2.GaussianBlur(rng.integers(0, 256, (h, w + 40, 3)).astype(np.uint8), (0, 0), 1.2)
    inside = np.zeros((h, w + 40), bool)
    inside[40:120, 120:200] = True
    left = np.where(inside[..., None], front, back)[:, 20 : 20 + w]
    truth = np.where(inside, FRONT, BACK).astype(np.float32)[:, 20 : 20 + w]
    # Right view: each layer moved left by its disparity, the front layer over the back one.
    right = back[:, 20 + BACK : 20 + BACK + w].copy()
    moved = inside[:, 20 + FRONT : 20 + FRONT + w]
    right[moved] = front[:, 20 + FRONT : 20 + FRONT + w][moved]
    return np.ascontiguousarray(left), np.ascontiguousarray(right), truth


def _grey_cfg():
    return with_overrides(load_config(), {"stereo": {"matching": {"channel": "grey", "blur_sigma_px": 0.0}}})


def test_boxes_read_the_truth_and_their_kind() -> None:
    left, _, truth = _layered_pair()
    scored = np.ones(truth.shape, bool)
    boxes = place_boxes(left, truth, scored, (21, 31), 12, max_disparity=20)
    kinds = {b.kind for b in boxes}
    assert kinds == {"flat", "edge", "any"}
    for b in boxes:
        x1, y1, x2, y2 = (int(v) for v in b.box)
        inside = truth[y1 : y2 + 1, x1 : x2 + 1]
        cx, cy = (x1 + x2) // 2, (y1 + y2) // 2
        assert b.truth == truth[cy, cx] or np.isclose(b.truth, np.median(truth[cy - 2 : cy + 3, cx - 2 : cx + 3]))
        spread = float(np.percentile(inside, 90) - np.percentile(inside, 10))
        assert b.spread == pytest.approx(spread)
        assert (b.kind != "flat" or spread <= 1.0) and (b.kind != "edge" or spread >= 4.0)
        assert x1 - 20 - 10 >= 0  # the whole search (and its margin) lies inside the view
        assert x2 - x1 + 1 in (21, 31)
    # An odd search limit: the matcher's margin (half the window, rounded up) still fits.
    for b in place_boxes(left, truth, scored, (21,), 12, max_disparity=19):
        assert b.box[0] - 19 - 10 >= 0
    assert place_boxes(left, truth, scored, (21, 31), 12, 20) == boxes  # seeded
    assert place_boxes(left, truth, scored, (21, 31), 12, 20, seed=1) != boxes


def test_flat_boxes_match_their_layer() -> None:
    left, right, truth = _layered_pair()
    boxes = [b for b in place_boxes(left, truth, np.ones(truth.shape, bool), (21, 31), 12, 20) if b.kind == "flat"]
    records = check_matcher(left, right, boxes, _grey_cfg(), max_disparity=20)
    assert {b.truth for b in boxes} == {float(BACK), float(FRONT)}
    assert all(r["status"] == "matched" and r["error_px"] < 0.5 for r in records)
    s = summarise(records)
    assert s == {"boxes": len(boxes), "matched": 1.0, "within_1px": 1.0, "within_2px": 1.0, "wrong": 0.0}


def test_summary_counts_against_a_plain_recount() -> None:
    records = [
        {"error_px": 0.4},
        {"error_px": 1.5},
        {"error_px": 3.0},
        {"error_px": None},
    ]
    assert summarise(records) == {"boxes": 4, "matched": 0.75, "within_1px": 0.25, "within_2px": 0.5, "wrong": 0.25}
    assert summarise([])["boxes"] == 0


def test_unknown_or_missing_pair(tmp_path) -> None:
    with pytest.raises(InputError, match="unknown real stereo pair 'bunny'"):
        load_real_pair(tmp_path, "bunny")
    with pytest.raises(DataError, match="no ground-truth disparity"):
        load_real_pair(tmp_path, "cones")


@pytest.mark.realdata
@pytest.mark.parametrize("name", sorted(REAL_PAIRS))
def test_real_pairs_load_with_their_truth(shared_set, name) -> None:
    left, right, truth, scored = load_real_pair(shared_set("stereo"), name)
    assert left.shape == right.shape and left.shape[:2] == truth.shape == scored.shape
    known = truth[truth > 0]
    # Disparity ranges of the sets' notes (MANIFEST): tsukuba 5-14, venus 3-19.75, cones 5.5-55,
    # teddy 12.5-52.75, KITTI 000070 (non-occluded) 4.7-123 px.
    lo, hi = {
        "tsukuba": (5, 14),
        "venus": (3, 19.75),
        "cones": (5.5, 55),
        "teddy": (12.5, 52.75),
        "kitti": (4.6, 123.1),
    }[name]
    assert known.min() >= lo - 0.01 and known.max() <= hi + 0.01
    # The truth is aligned with the left view: the left pixel moved by d matches the right view
    # far better than the unshifted one (the MANIFEST's photometric check).
    ys, xs = np.nonzero(truth > 0)
    xr = np.round(xs - truth[ys, xs]).astype(int)
    keep = xr >= 0
    g_l, g_r = left.mean(axis=2), right.mean(axis=2)
    shifted = np.abs(g_l[ys[keep], xs[keep]] - g_r[ys[keep], xr[keep]]).mean()
    unshifted = np.abs(g_l[ys[keep], xs[keep]] - g_r[ys[keep], xs[keep]]).mean()
    assert shifted < 0.5 * unshifted
    # Where the right view's truth is given, the points it cannot see are a few percent (3-8%).
    seen = load_real_pair(shared_set("stereo"), name, visible_only=True)[2]
    assert ((seen > 0) <= (truth > 0)).all() and np.array_equal(seen[seen > 0], truth[seen > 0])
    hidden = ((truth > 0) & (seen == 0))[scored].mean()
    assert (0.03 <= hidden <= 0.08) if REAL_PAIRS[name].right_truth else hidden == 0


@pytest.mark.realdata
@pytest.mark.parametrize("name", ["cones", "teddy"])
def test_matcher_on_middlebury_2003_flat_boxes(shared_set, name) -> None:
    left, right, truth, scored = load_real_pair(shared_set("stereo"), name)
    boxes = place_boxes(left, truth, scored, (41,), 40, max_disparity=64)
    assert {b.kind for b in boxes} == {"flat", "edge", "any"} and len(boxes) == 120
    records = check_matcher(left, right, boxes, load_config(), max_disparity=64)
    flat = summarise(r for r in records if r["kind"] == "flat")
    print(f"\n{name}: 41 px flat boxes, default matcher: {flat}")
    # The packaged settings on fruit-sized boxes at one depth (docs/results.md, real stereo pairs).
    assert flat["within_1px"] >= 0.75 and flat["wrong"] <= 0.15
    assert check_matcher(left, right, boxes, load_config(), max_disparity=64) == records  # deterministic


def test_support_weights_match_edge_boxes_at_their_centre_s_layer() -> None:
    """Boxes across the square's edge: plain NCC often takes the layer that fills most of the box,
    NCC under support weights the layer at its centre (the truth of a placed box) more often. Both
    layers are random colours here, so the gain is the spatial term's (0.60 -> 0.77)."""
    left, right, truth = _layered_pair()
    boxes = [b for b in place_boxes(left, truth, np.ones(truth.shape, bool), (31,), 30, 20) if b.kind == "edge"]
    support = with_overrides(_grey_cfg(), {"stereo": {"matching": {"support_colour_lab": 5.0}}})
    plain = summarise(check_matcher(left, right, boxes, _grey_cfg(), max_disparity=20))
    weighted = summarise(check_matcher(left, right, boxes, support, max_disparity=20))
    assert len(boxes) == 30 and weighted["within_1px"] >= plain["within_1px"] + 0.15 and weighted["wrong"] <= 0.1


#: The support-weighted point matcher chosen on tsukuba, venus and KITTI (docs/results.md).
POINT_MATCHER = {"channel": "grey", "support_colour_lab": 5.0, "support_spatial_share": 0.25}


@pytest.mark.realdata
@pytest.mark.parametrize("name", ["cones", "teddy"])
def test_support_weights_on_middlebury_2003_any_boxes(shared_set, name) -> None:
    left, right, truth, scored = load_real_pair(shared_set("stereo"), name)
    boxes = [b for b in place_boxes(left, truth, scored, (41,), 40, max_disparity=64) if b.kind == "any"]
    plain = with_overrides(load_config(), {"stereo": {"matching": {"channel": "grey"}}})
    weighted = with_overrides(load_config(), {"stereo": {"matching": POINT_MATCHER}})
    before = summarise(check_matcher(left, right, boxes, plain, max_disparity=64))
    after = summarise(check_matcher(left, right, boxes, weighted, max_disparity=64))
    print(f"\n{name}: 41 px boxes anywhere textured, grey plain {before} / under support weights {after}")
    assert after["within_1px"] >= before["within_1px"] + 0.1 and after["wrong"] <= 0.1


def test_visible_in_right_against_a_loop() -> None:
    """The layered pair's right truth: the back plane at BACK, the square at FRONT where it moved.
    Back pixels just left of the square land under it in the right view: not visible."""
    left, right, truth = _layered_pair()
    h, w = truth.shape
    right_truth = np.full(truth.shape, float(BACK), np.float32)
    for y in range(h):
        for x in range(w):
            if truth[y, min(w - 1, x + FRONT)] == FRONT and x + FRONT < w:
                right_truth[y, x] = FRONT
    seen = visible_in_right(truth, right_truth)
    for y in range(0, h, 7):
        for x in range(w):
            xr = int(round(x - truth[y, x]))
            want = 0 <= xr < w and abs(right_truth[y, xr] - truth[y, x]) <= 1.0
            assert seen[y, x] == want
    hidden = ~seen & (np.arange(w)[None, :] >= BACK)
    assert 0 < hidden.sum() <= 80 * (FRONT - BACK) + 10  # a strip (FRONT - BACK) px wide beside the square
