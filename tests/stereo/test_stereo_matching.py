"""Cluster matching (section 2.5): disparities, threshold, window leaving the image, ordering."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from litchi_torch.config import StereoConfig, StereoMatchingConfig, load_config
from litchi_torch.errors import InputError
from litchi_torch.nn import ncc as torch_ncc
from litchi_torch.stereo.disparity_range import disparity_range_from_depth, disparity_range_from_size
from litchi_torch.stereo.matching import back_disparity, box_centre, match_clusters, relabel

CFG = StereoConfig()  # threshold 0.6, row tolerance 2, sub-pixel on


def _texture(shape: tuple[int, int], seed: int, sigma: float = 1.5) -> np.ndarray:
    rng = np.random.default_rng(seed)
    t = cv2.GaussianBlur(rng.random(shape).astype(np.float32), (0, 0), sigma)
    return (t - t.min()) / (t.max() - t.min())


def _scene(patches, size=(160, 320), seed=0):
    """Left/right grey views: a background with its own disparity 0 and pasted patches with theirs.

    patches: (x, y, w, h, disparity, seed) with (x, y) the top-left in the left view.
    """
    h, w = size
    bg = _texture(size, 1000 + seed, sigma=3.0) * 0.3
    left, right = bg.copy(), bg.copy()
    for x, y, pw, ph, d, s in patches:
        tex = _texture((ph, pw), s) * 0.7 + 0.3
        left[y : y + ph, x : x + pw] = tex
        right[y : y + ph, x - d : x - d + pw] = tex
    return left, right


def test_matches_pasted_clusters_with_their_disparities() -> None:
    patches = [(120, 20, 40, 30, 37, 1), (200, 90, 50, 40, 64, 2), (260, 30, 30, 30, 20, 3)]
    left, right = _scene(patches)
    boxes = [(x, y, x + pw - 1, y + ph - 1) for x, y, pw, ph, _, _ in patches]
    results = match_clusters(left, right, boxes, CFG, (10, 100))
    for r, (x, y, pw, ph, d, _) in zip(results, patches):
        assert r.status == "matched", r.reason
        # Sub-pixel refinement of an integer shift: the pasted patch's edges bias the parabola a little.
        assert r.disparity == pytest.approx(d, abs=0.15) and r.ncc > 0.99 and r.row_offset == 0
        assert r.right_box == pytest.approx((x - r.disparity, y, x + pw - 1 - r.disparity, y + ph - 1))
        assert r.centre_left == box_centre(boxes[results.index(r)])
    json.dumps([r.to_dict() for r in results])  # JSON-ready


def test_row_tolerance_finds_a_slightly_misaligned_match() -> None:
    left, right = _scene([(150, 50, 40, 40, 30, 4)])
    right = np.roll(right, 1, axis=0)  # rectification one row off
    (r,) = match_clusters(left, right, [(150, 50, 189, 89)], CFG, (0, 80))
    assert r.matched and r.row_offset == 1 and r.disparity == pytest.approx(30, abs=0.05)
    (r,) = match_clusters(
        left, right, [(150, 50, 189, 89)], StereoConfig(matching=StereoMatchingConfig(row_tolerance_px=0)), (0, 80)
    )
    assert r.matched and r.ncc < 0.99  # found on the wrong row only


def test_below_threshold_is_rejected_with_reason() -> None:
    left, _ = _scene([(150, 50, 40, 40, 30, 4)])
    right = _texture(left.shape, 99)  # unrelated content
    (r,) = match_clusters(left, right, [(150, 50, 189, 89)], CFG, (0, 80))
    assert r.status == "rejected" and r.right_box is None and r.disparity is None
    assert r.reason == f"best NCC {r.ncc:.2f} below threshold 0.6"


def test_search_window_leaving_the_image_is_undetermined() -> None:
    left, right = _scene([(30, 50, 40, 40, 25, 4)])
    # d in [50, 80] would put the window at x < 0: nothing of the range is inside the right image.
    (r,) = match_clusters(left, right, [(30, 50, 69, 89)], CFG, (50, 80))
    assert r.status == "undetermined" and r.reason.startswith("search window leaves the image")
    # A cluster whose match left the right view: the visible part of the range has no good score.
    left2, right2 = _scene([(40, 50, 40, 40, 0, 4)], seed=1)[0], _texture((160, 320), 5)
    (r,) = match_clusters(left2, right2, [(40, 50, 79, 89)], CFG, (10, 100))
    assert r.status == "undetermined" and "only disparities 10..40 visible" in r.reason
    # But a match inside the visible part of a clipped range is accepted.
    (r,) = match_clusters(left, right, [(30, 50, 69, 89)], CFG, (10, 100))
    assert r.matched and r.disparity == pytest.approx(25, abs=0.05)


def test_ordering_constraint_re_search_and_rejection() -> None:
    # A and B have the same texture; B's true match is slightly degraded, so B's best score is at
    # A's match position, which would put B left of A in the right view.
    tex = _texture((30, 30), 7) * 0.7 + 0.3
    bg = _texture((120, 320), 8, sigma=3.0) * 0.3
    left, right = bg.copy(), bg.copy()
    left[40:70, 150:180] = tex  # A, d = 60 -> right x 90
    left[40:70, 220:250] = tex  # B, d = 60 -> right x 160
    right[40:70, 90:120] = tex
    noisy = np.clip(tex + np.random.default_rng(0).normal(0, 0.05, tex.shape), 0, 1)
    right[40:70, 160:190] = noisy
    boxes = [(150, 40, 179, 69), (220, 40, 249, 69)]
    # A and B look alike, so the left-right check would reject both; it is off here to test the order.
    unordered = StereoConfig(matching=StereoMatchingConfig(consistency_px=0))
    # Off (the default), B takes its best score, A's position.
    a, b = match_clusters(left, right, boxes, unordered, (20, 140))
    assert a.matched and b.matched and b.disparity == pytest.approx(130, abs=0.3)
    ordered = StereoConfig(matching=StereoMatchingConfig(ordering_constraint=True, consistency_px=0))
    a, b = match_clusters(left, right, boxes, ordered, (20, 140))
    assert a.matched and a.disparity == pytest.approx(60, abs=0.05)
    assert b.matched and b.reason == "re-searched within the ordering constraint"
    assert b.disparity == pytest.approx(60, abs=0.3) and b.ncc < a.ncc
    # Without B's true match, nothing keeps the order: B is rejected.
    right[40:70, 160:190] = bg[40:70, 160:190]
    a, b = match_clusters(left, right, boxes, ordered, (20, 140))
    assert a.matched and b.status == "rejected" and b.reason.startswith("violates ordering constraint")
    # Clusters on different rows do not constrain each other: B, moved down, takes its best score.
    left2 = bg.copy()
    left2[40:70, 150:180] = tex
    left2[80:110, 220:250] = tex
    right2 = bg.copy()
    right2[40:70, 90:120] = tex
    right2[80:110, 60:90] = tex  # B's match is left of A's: d = 160
    a, b = match_clusters(left2, right2, [(150, 40, 179, 69), (220, 80, 249, 109)], ordered, (20, 170))
    assert a.matched and b.matched and b.disparity == pytest.approx(160, abs=0.05)


def test_flat_and_tiny_boxes_are_rejected() -> None:
    left, right = _scene([(150, 50, 40, 40, 30, 4)])
    left[10:40, 10:60] = 0.5
    flat, tiny = match_clusters(left, right, [(10, 10, 59, 39), (150, 50, 151, 89)], CFG, (0, 80))
    assert flat.status == "rejected" and "no texture" in flat.reason
    assert tiny.status == "rejected" and "under 3 px" in tiny.reason


def test_bad_input() -> None:
    left, right = _scene([(150, 50, 40, 40, 30, 4)])
    with pytest.raises(InputError, match="differ in size"):
        match_clusters(left, right[:, :-4], [(150, 50, 189, 89)], CFG, (0, 80))
    with pytest.raises(InputError, match="x1 <= x2"):
        match_clusters(left, right, [(190, 50, 150, 89)], CFG, (0, 80))
    with pytest.raises(InputError, match="outside"):
        match_clusters(left, right, [(400, 50, 450, 89)], CFG, (0, 80))
    with pytest.raises(InputError, match="disparity range"):
        match_clusters(left, right, [(150, 50, 189, 89)], CFG, (80, 10))
    with pytest.raises(InputError, match="grey"):
        match_clusters(np.zeros((4, 5, 6)), right, [], CFG, (0, 80))
    assert match_clusters(left, right, [], load_config(), (0, 80)) == []


def test_size_prior_disparity_range_and_per_box_search() -> None:
    # d = 2 r B / D: a 20 px radius seen with 25-40 mm fruit under a 200 mm baseline, radii +-25%.
    assert disparity_range_from_size([20.0], 200.0, (25.0, 40.0), 0.25) == pytest.approx((150.0, 400.0))
    assert disparity_range_from_size([10.0, 20.0], 100.0, (30.0, 30.0), 0.0) == pytest.approx((200 / 3, 400 / 3))
    for bad in (([], 200.0, (25.0, 40.0), 0.25), ([0.0], 200.0, (25.0, 40.0), 0.25), ([5.0], 200.0, (40.0, 25.0), 0.2)):
        with pytest.raises(InputError):
            disparity_range_from_size(*bad)
    # Two look-alike boxes on one row; the true match (d = 30) is degraded, a twin sits at d = 80.
    tex = _texture((30, 30), 5) * 0.7 + 0.3
    bg = _texture((100, 320), 6, sigma=3.0) * 0.3
    left, right = bg.copy(), bg.copy()
    left[30:60, 200:230] = tex
    right[30:60, 120:150] = tex
    right[30:60, 170:200] = np.clip(tex + np.random.default_rng(1).normal(0, 0.08, tex.shape), 0, 1)
    box = [(200, 30, 229, 59)]
    (free,) = match_clusters(left, right, box, CFG, (10, 150))
    assert free.matched and free.disparity == pytest.approx(80, abs=0.3)
    (sized,) = match_clusters(left, right, box, CFG, (10, 150), box_ranges=[(20.0, 50.0)])
    assert sized.matched and sized.disparity == pytest.approx(30, abs=0.3)
    (none,) = match_clusters(left, right, box, CFG, (10, 150), box_ranges=[(200.0, 300.0)])
    assert none.status == "rejected" and "fruit size" in none.reason
    with pytest.raises(InputError, match="ranges"):
        match_clusters(left, right, box, CFG, (10, 150), box_ranges=[])


def test_torch_and_opencv_scoring_agree() -> None:
    """The runtime's cv2.matchTemplate scoring and the torch NCC convolution give the same matches."""
    patches = [(120, 20, 40, 30, 37, 1), (200, 90, 50, 40, 64, 2), (260, 30, 30, 30, 20, 3), (110, 110, 20, 20, 70, 4)]
    left, right = _scene(patches)
    right = np.clip(right + np.random.default_rng(9).normal(0, 0.02, right.shape).astype(np.float32), 0, 1)
    boxes = [(x, y, x + pw - 1, y + ph - 1) for x, y, pw, ph, _, _ in patches]
    a = match_clusters(left, right, boxes, CFG, (10, 100))
    b = match_clusters(left, right, boxes, CFG, (10, 100), ncc=torch_ncc.match_template)
    for ra, rb in zip(a, b):
        assert ra.status == rb.status and ra.reason == rb.reason
        if ra.matched:
            assert ra.disparity == pytest.approx(rb.disparity, abs=1e-3) and ra.ncc == pytest.approx(rb.ncc, abs=1e-4)
    with pytest.raises(InputError, match="scoring function"):
        match_clusters(left, right, boxes, CFG, (10, 100), ncc="cuda")


def test_match_by_fruit_when_the_box_fails() -> None:
    """Two fruit of one cluster at disparities 31 and 14: no shift of the whole box matches, each
    fruit does; the cluster takes their median disparity. A lone fruit whose wide box fails is
    matched by its circle's square."""
    from litchi_torch.stereo.matching import match_by_fruit

    bg = _texture((120, 320), 11, sigma=3.0) * 0.3
    left, right = bg.copy(), bg.copy()
    fruit = [(170, 60, 14, 31), (200, 60, 14, 14)]  # (x, y, r, disparity)
    for k, (x, y, r, d) in enumerate(fruit):
        tex = _texture((2 * r + 1, 2 * r + 1), 20 + k) * 0.7 + 0.3
        left[y - r : y + r + 1, x - r : x + r + 1] = tex
        right[y - r : y + r + 1, x - d - r : x - d + r + 1] = tex
    box = (156.0, 46.0, 214.0, 74.0)
    (whole,) = match_clusters(left, right, [box], CFG, (10, 100))
    assert not whole.matched
    circles = [(x, y, r) for x, y, r, _ in fruit]
    m = match_by_fruit(left, right, whole, circles, CFG, (10, 100))
    assert (
        m.matched and m.disparity == pytest.approx(22.5, abs=0.3) and m.reason.startswith("matched by 2 of its 2 fruit")
    )
    assert m.right_box == pytest.approx((box[0] - m.disparity, box[1], box[2] - m.disparity, box[3]))
    assert m.left_box == whole.left_box and m.ncc > 0.9
    # When under half of the fruit match (here: per-fruit ranges exclude both), the failure stands.
    assert match_by_fruit(left, right, whole, circles, CFG, (10, 100), [(60.0, 90.0), (60.0, 90.0)]) is whole
    # One fruit: a cluster box wide with background at another depth fails, the fruit's square matches.
    x, y, r, d = fruit[0]
    one_l, one_r = _texture((120, 320), 11, sigma=3.0), _texture((120, 320), 12, sigma=3.0)  # unrelated backgrounds
    one_l[y - r : y + r + 1, x - r : x + r + 1] = left[y - r : y + r + 1, x - r : x + r + 1]
    one_r[y - r : y + r + 1, x - d - r : x - d + r + 1] = left[y - r : y + r + 1, x - r : x + r + 1]
    (wide,) = match_clusters(one_l, one_r, [(x - 45.0, y - 45.0, x + 45.0, y + 45.0)], CFG, (10, 100))
    assert not wide.matched
    m = match_by_fruit(one_l, one_r, wide, [(x, y, r)], CFG, (10, 100))
    assert m.matched and m.disparity == pytest.approx(d, abs=0.3) and m.reason.startswith("matched by 1 of its 1 fruit")
    assert match_by_fruit(one_l, one_r, wide, [(x, y, r)], CFG, (10, 100), [(60.0, 90.0)]) is wide


def test_a_match_must_agree_in_mean() -> None:
    """NCC ignores the mean: a dim copy of the box's pattern scores 1, and is rejected unless the
    means agree within ``stereo.matching.max_mean_difference``."""
    tex = _texture((30, 30), 3) * 0.6 + 0.4  # mean ~0.7
    bg = _texture((100, 320), 4, sigma=3.0) * 0.2
    left, right = bg.copy(), bg.copy()
    left[30:60, 200:230] = tex
    right[30:60, 150:180] = (tex - 0.4) * 0.5 + 0.1  # the same pattern at d = 50, mean ~0.25
    box = [(200, 30, 229, 59)]
    (dim,) = match_clusters(left, right, box, CFG, (10, 150))
    assert dim.status == "rejected" and "mean there differs" in dim.reason and dim.ncc > 0.99
    (off,) = match_clusters(
        left, right, box, StereoConfig(matching=StereoMatchingConfig(max_mean_difference=1.0)), (10, 150)
    )
    assert off.matched and off.disparity == pytest.approx(50, abs=0.3)
    right[30:60, 150:180] = tex + 0.02  # the same pattern, 0.02 brighter: within 0.05
    (bright,) = match_clusters(left, right, box, CFG, (10, 150))
    assert bright.matched and bright.disparity == pytest.approx(50, abs=0.3)


def test_the_match_is_the_best_peak_that_agrees_in_mean() -> None:
    """A dim copy of the box's pattern has the best NCC; the bright, slightly noisy true match, a
    lower peak, is taken because its mean agrees."""
    tex = _texture((30, 30), 3) * 0.6 + 0.4
    bg = _texture((100, 320), 4, sigma=3.0) * 0.2
    left, right = bg.copy(), bg.copy()
    left[30:60, 250:280] = tex
    right[30:60, 200:230] = (tex - 0.4) * 0.5 + 0.1  # d = 50: NCC 1, mean ~0.25
    noisy = np.clip(tex + np.random.default_rng(1).normal(0, 0.05, tex.shape), 0, 1)
    right[30:60, 150:180] = noisy  # d = 100: the true match
    (m,) = match_clusters(left, right, [(250, 30, 279, 59)], CFG, (10, 150))
    assert m.matched and m.disparity == pytest.approx(100, abs=0.3)
    assert m.reason.startswith("NCC peak that passes the checks") and "at disparity 50" in m.reason
    assert 0.6 <= m.ncc < 0.99
    # Without the true match, every peak above the threshold disagrees in mean: rejected.
    right[30:60, 150:180] = bg[30:60, 150:180]
    (m,) = match_clusters(left, right, [(250, 30, 279, 59)], CFG, (10, 150))
    assert m.status == "rejected" and "no other peak above the threshold passes both checks" in m.reason


def test_back_disparity_against_a_plain_loop() -> None:
    """The backward search on the mirrored left view equals a direct loop over left windows."""
    left = _texture((60, 200), 21)
    right = _texture((60, 200), 22)
    right[20:40, 50:80] = left[20:40, 90:120] * 0.9 + 0.05  # the window's true match: d = 40
    window = right[20:40, 50:80]
    # The left window of disparity d starts at column 50 + d; rows 20 +- 2.
    scores = np.array(
        [
            [
                cv2.matchTemplate(left[20 + dy : 40 + dy, 50 + d : 80 + d], window, cv2.TM_CCOEFF_NORMED)[0, 0]
                for dy in range(-2, 3)
            ]
            for d in range(120)
        ]
    )
    best = int(scores.max(axis=1).argmax())
    flipped = np.ascontiguousarray(left[:, ::-1])
    assert best == 40 and back_disparity(flipped, window, 20, 50, 0, 119, 2) == 40
    # Without a planted match the best is wherever the textures happen to agree most: the same place.
    other = right[5:25, 10:40]
    loop = np.array(
        [cv2.matchTemplate(left[5:25, 10 + d : 40 + d], other, cv2.TM_CCOEFF_NORMED)[0, 0] for d in range(150)]
    )
    assert back_disparity(flipped, other, 5, 10, 0, 149) == int(loop.argmax())
    with pytest.raises(InputError, match="no disparity"):
        back_disparity(np.ascontiguousarray(left[:, ::-1]), window, 20, 50, 150, 160)


def test_the_left_right_check_skips_a_look_alike() -> None:
    """Fruit X looks like fruit A, and X's right view outscores A's own (noisier) one. Searched
    back into the left view, X's right window finds X, not A: that peak fails the left-right check,
    and A's true match, the lower peak, is taken."""
    tex_a = _texture((30, 30), 3) * 0.6 + 0.4
    tex_x = 0.9 * tex_a + 0.1 * (_texture((30, 30), 5) * 0.6 + 0.4)
    bg = _texture((100, 320), 4, sigma=3.0) * 0.2
    left, right = bg.copy(), bg.copy()
    left[30:60, 250:280] = tex_a  # A, true d = 100
    left[30:60, 180:210] = tex_x  # X, true d = 70
    right[30:60, 110:140] = tex_x  # d = 140 for A's box: the look-alike
    right[30:60, 150:180] = np.clip(tex_a + np.random.default_rng(1).normal(0, 0.06, tex_a.shape), 0, 1)
    box = [(250, 30, 279, 59)]
    (off,) = match_clusters(left, right, box, StereoConfig(matching=StereoMatchingConfig(consistency_px=0)), (10, 150))
    assert off.matched and off.disparity == pytest.approx(140, abs=0.3)
    (m,) = match_clusters(left, right, box, CFG, (10, 150))
    assert m.matched and m.disparity == pytest.approx(100, abs=0.3) and m.ncc < off.ncc
    assert m.reason.startswith("NCC peak that passes the checks") and "at disparity 140" in m.reason
    # Without A's true view, the look-alike alone is rejected, and the reason says why.
    right[30:60, 150:180] = bg[30:60, 150:180]
    (m,) = match_clusters(left, right, box, CFG, (10, 150))
    assert m.status == "rejected" and "matched back into the left view it finds disparity 70" in m.reason


def test_relabel_moves_the_match_to_the_label() -> None:
    """A cluster matched with its seen box, reported for its label: same disparity and rows, the
    label shifted into the right view, the label's centre to triangulate."""
    from litchi_torch.stereo.matching import MatchResult

    m = MatchResult((100.0, 50.0, 140.0, 90.0), "matched", "ok", (60.5, 52.0, 100.5, 92.0), 39.5, 0.9, 2, (120.0, 70.0))
    r = relabel(m, (95.0, 45.0, 140.0, 95.0))
    assert r.right_box == (55.5, 47.0, 100.5, 97.0) and r.centre_left == (117.5, 70.0)
    assert (r.disparity, r.row_offset, r.ncc, r.status) == (39.5, 2, 0.9, "matched")
    failed = MatchResult((100.0, 50.0, 140.0, 90.0), "rejected", "low", ncc=0.3)
    r = relabel(failed, (95.0, 45.0, 140.0, 95.0))
    assert r.right_box is None and r.left_box == (95.0, 45.0, 140.0, 95.0) and r.status == "rejected"


def _smooth_pair(disparity: int) -> tuple[np.ndarray, np.ndarray]:
    """A broad-grained texture (its NCC falls slowly with the shift, so a wrong disparity near the
    true one still scores above the threshold) and its right view at ``disparity``."""
    left = _texture((200, 400), 7, sigma=6.0)
    right = np.zeros_like(left)
    right[:, :-disparity] = left[:, disparity:]
    return left, right


@pytest.mark.parametrize("depth_mm, side", [(250.0, "nearer"), (2500.0, "farther")])
def test_a_cluster_outside_the_depth_window_is_out_of_range_not_matched(depth_mm, side) -> None:
    """A cluster at 250 mm with the window starting at 300 mm (or at 2.5 m, past 1.5 m) is reported
    out of range, naming the setting; before the margin was searched, the best score inside the
    window, at a wrong disparity, was reported as a match."""
    focal_px, baseline_mm = 400.0, 25.0
    window = disparity_range_from_depth(focal_px, baseline_mm, 300.0, 1500.0)  # (6, 34)
    left, right = _smooth_pair(round(focal_px * baseline_mm / depth_mm))  # 40 px or 4 px
    (r,) = match_clusters(left, right, [(200, 80, 240, 120)], CFG, window)
    which = "min" if side == "nearer" else "max"
    assert r.status == "undetermined" and r.disparity is None and r.right_box is None
    assert r.reason.startswith("out of range") and f"{side} than the configured depth window" in r.reason
    assert f"stereo.matching.{which}_depth_mm" in r.reason
    inside = disparity_range_from_depth(focal_px, baseline_mm, 200.0, 3000.0)
    (r,) = match_clusters(left, right, [(200, 80, 240, 120)], CFG, inside)  # the same pair, a window that holds it
    assert r.matched and r.disparity == pytest.approx(round(focal_px * baseline_mm / depth_mm), abs=0.05)


def test_no_match_lies_outside_the_window_it_was_allowed() -> None:
    """Over true disparities inside, at and past both ends of the window, with the fruit-size
    window narrower than the depth window: a match always lies within what it was allowed."""
    for true_d in range(2, 60, 3):
        left, right = _smooth_pair(true_d)
        for box_range in (None, [(18.0, 30.0)]):
            (r,) = match_clusters(left, right, [(200, 80, 240, 120)], CFG, (10, 40), box_ranges=box_range)
            lo, hi = box_range[0] if box_range else (10, 40)
            if r.matched:
                assert lo - 0.5 <= r.disparity <= hi + 0.5 and r.disparity == pytest.approx(true_d, abs=0.5)
            else:
                assert not (lo + 1 <= true_d <= hi - 1), (true_d, box_range, r.reason)


def test_a_best_score_where_the_search_cannot_look_further_is_undetermined() -> None:
    """At disparity 0 the search cannot look past the window's end: a best score there is not a
    match (the scores might rise further), it is at the search limit."""
    left, right = _smooth_pair(1)
    (r,) = match_clusters(left, right, [(200, 80, 240, 120)], CFG, (0, 30))
    assert r.matched and r.disparity == pytest.approx(1, abs=0.05)  # a true peak inside
    same = left.copy()
    (r,) = match_clusters(left, same, [(200, 80, 240, 120)], CFG, (0, 30))
    assert r.status == "undetermined" and r.reason.startswith("at the search limit")


def test_fruit_weights_are_soft_disks() -> None:
    from litchi_torch.stereo.matching import fruit_weights

    w = fruit_weights((10, 20, 69, 59), [(30.0, 40.0, 10.0), (55.0, 40.0, 8.0)], outside=0.2)
    assert w.shape == (40, 60) and w.dtype == np.float32
    assert w.min() >= 0.2 and w.max() <= 1.0
    assert w[40 - 20, 30 - 10] > 0.99 and w[40 - 20, 55 - 10] > 0.99  # the centres
    assert abs(w[0, 0] - 0.2) < 1e-3  # far from both
    # Soft edge: half way on the rim, falling monotonically outwards.
    assert w[20, 30] == pytest.approx(0.6, abs=0.01)  # (40, 40) is 10 px from the first centre
    row = w[20, 20:31]  # from the first centre (x 30) out to its rim (x 40)
    assert np.all(np.diff(row) < 0)
    assert np.array_equal(fruit_weights((10, 20, 69, 59), [], outside=0.2), np.full((40, 60), 0.2, np.float32))


def test_fruit_weighted_matching_needs_the_opencv_scorer() -> None:
    rng = np.random.default_rng(0)
    left = rng.random((60, 120)).astype(np.float32)
    right = np.roll(left, -10, axis=1)
    cfg = StereoConfig(matching=StereoMatchingConfig(outside_weight=0.3))
    plain = match_clusters(left, right, [(60, 20, 80, 40)], StereoConfig(), (0, 30))
    weighted = match_clusters(left, right, [(60, 20, 80, 40)], cfg, (0, 30), box_fruit=[[(70.0, 30.0, 8.0)]])
    assert plain[0].matched and weighted[0].matched
    assert weighted[0].disparity == pytest.approx(10.0, abs=0.1) == plain[0].disparity
    with pytest.raises(InputError, match="OpenCV's scorer only"):
        match_clusters(
            left, right, [(60, 20, 80, 40)], cfg, (0, 30), torch_ncc.match_template, box_fruit=[[(70, 30, 8)]]
        )
    with pytest.raises(InputError, match="fruit for 2 boxes, but 1 boxes"):
        match_clusters(left, right, [(60, 20, 80, 40)], cfg, (0, 30), box_fruit=[[], []])
