"""Circles from the image's edges (recognition/image_circles.py), checked against drawn fruit."""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np
import pytest

from litchi_torch.config import load_config
from litchi_torch.errors import InputError
from litchi_torch.recognition.candidates import (
    blob_candidates,
    edge_channel,
    image_circle_candidates,
    rim_support,
)
from litchi_torch.recognition.circles import select_in_mask

CFG = load_config()
#: Hough searches only (no blob candidates appended).
HOUGH_CFG = dataclasses.replace(
    CFG,
    recognition=dataclasses.replace(
        CFG.recognition, candidates=dataclasses.replace(CFG.recognition.candidates, blob_scales=0)
    ),
)


def _drawn(fruit: list[tuple[int, int, int]], size: tuple[int, int] = (240, 320)) -> np.ndarray:
    """Red fruit with a shaded rim on a noisy green background, uint8 RGB."""
    rng = np.random.default_rng(0)
    img = np.empty(size + (3,), np.uint8)
    img[...] = (40, 110, 40)
    img = np.clip(img + rng.normal(0, 6, img.shape), 0, 255).astype(np.uint8)
    for x, y, r in fruit:
        cv2.circle(img, (x, y), r, (120, 30, 40), -1, cv2.LINE_AA)  # the shaded rim / seam
        cv2.circle(img, (x, y), r - 3, (220, 60, 70), -1, cv2.LINE_AA)
    return img


def test_edge_channel_against_numpy() -> None:
    img = np.random.default_rng(1).integers(0, 256, (20, 30, 3), dtype=np.uint8)
    f = img[..., 0].astype(np.float64) - 0.5 * img[..., 2]
    ref = np.rint((f - f.min()) * 255.0 / (f.max() - f.min()))
    np.testing.assert_array_equal(edge_channel(img, 0.0), ref.astype(np.uint8))
    assert edge_channel(np.full((8, 8, 3), 7, np.uint8), 1.0).max() == 0  # flat: no stretch by zero
    with pytest.raises(InputError, match="uint8"):
        edge_channel(img.astype(np.float32), 1.0)


def test_touching_fruit_are_separate_circles() -> None:
    # Two touching fruit (centres 38 px apart, radii 20) and one alone; 40 px fruit scale.
    fruit = [(100, 120, 20), (138, 120, 20), (240, 80, 16)]
    img = _drawn(fruit)
    found = image_circle_candidates(img, CFG)
    mask = np.zeros(img.shape[:2], np.uint8)
    for x, y, r in fruit:
        cv2.circle(mask, (x, y), r, 1, -1)
    kept = select_in_mask(found, mask, CFG.recognition.candidates.min_fill, CFG.recognition.candidates.nms)
    assert kept.shape == (3, 4)
    for x, y, r in fruit:
        bx, by, br, fill = min(kept, key=lambda c: np.hypot(c[0] - x, c[1] - y))
        assert np.hypot(bx - x, by - y) < 2.0 and abs(br - r) < 0.15 * r and fill >= CFG.recognition.candidates.min_fill


def test_region_search_finds_the_same_fruit() -> None:
    fruit = [(100, 120, 20), (138, 120, 20), (240, 80, 16)]
    img = _drawn(fruit)
    region = np.zeros(img.shape[:2], np.uint8)
    for x, y, r in fruit[:2]:
        cv2.circle(region, (x, y), r, 1, -1)
    full, inside = image_circle_candidates(img, CFG), image_circle_candidates(img, CFG, region)
    # Within the region both searches keep the two touching fruit; the third, away from it, is gone.
    for x, y, r in fruit[:2]:
        for found in (full, inside):
            assert np.hypot(found[:, 0] - x, found[:, 1] - y).min() < 2.0
    assert np.hypot(inside[:, 0] - 240, inside[:, 1] - 80).min() > 20 and len(inside) < len(full)
    with pytest.raises(InputError, match="region"):
        image_circle_candidates(img, CFG, region[:-1])


def test_select_in_mask_fill_and_suppression() -> None:
    mask = np.zeros((100, 200), np.uint8)
    mask[20:80, 20:80] = 1  # a 60 px square of fruit
    cands = np.array(
        [
            [50.0, 50.0, 20.0],  # inside: fill 1
            [55.0, 50.0, 18.0],  # centre 5 px from the first: the same fruit (0.7 * 20 = 14)
            [80.0, 50.0, 20.0],  # half outside: fill ~0.5 < 0.6
            [150.0, 50.0, 15.0],  # on background: fill 0
        ]
    )
    kept = select_in_mask(cands, mask, 0.6, 0.7)
    assert kept.tolist() == [[50.0, 50.0, 20.0, 1.0]]
    # Without suppression, the second is kept too; with a low fill bar, the half-outside one as well.
    assert len(select_in_mask(cands, mask, 0.6, 0.0)) == 2
    assert len(select_in_mask(cands, mask, 0.4, 0.0)) == 3
    assert select_in_mask(np.zeros((0, 3)), mask, 0.6, 0.7).shape == (0, 4)
    with pytest.raises(InputError, match="mask"):
        select_in_mask(cands, mask[None], 0.6, 0.7)


def test_find_circles_image_method_uses_the_candidates() -> None:
    from litchi_torch.recognition.circles import find_circles

    fruit = [(100, 120, 20), (138, 120, 20)]
    img = _drawn(fruit)
    prob = np.zeros(img.shape[:2], np.float32)
    for x, y, r in fruit:
        cv2.circle(prob, (x, y), r + 3, 1.0, -1)  # a mask that bleeds 3 px, as the classifiers' do
    found = find_circles(prob, CFG, source="svm", method="image", candidates=image_circle_candidates(img, CFG))
    assert len(found) == 2 and all(c.sources == frozenset({"svm"}) for c in found)
    for x, y, r in fruit:
        best = min(found, key=lambda c: np.hypot(c.x - x, c.y - y))
        # The image gives the fruit's own radius, not the bled mask's.
        assert np.hypot(best.x - x, best.y - y) < 2.0 and abs(best.r - r) < 0.1 * r
    with pytest.raises(InputError, match="candidate circles"):
        find_circles(prob, CFG, method="image")


def test_region_weight_lets_the_region_outline_cast_votes() -> None:
    """A fruit whose outline the image hides (drawn in the background's own colour, as under a
    crossing twig or in deep shade) is found only when the searched channel is weighted by the
    region the classifiers call fruit."""
    img = _drawn([(240, 80, 16)])  # a visible fruit keeps the channel's stretch realistic
    region = np.zeros(img.shape[:2], np.uint8)
    cv2.circle(region, (240, 80), 16, 1, -1)
    cv2.circle(region, (100, 120), 20, 1, -1)  # the hidden fruit: in the region, not in the image
    plain = image_circle_candidates(img, CFG, region.astype(bool))
    assert not any(np.hypot(x - 100, y - 120) < 5 for x, y, _ in plain)
    on = dataclasses.replace(
        CFG,
        recognition=dataclasses.replace(
            CFG.recognition, candidates=dataclasses.replace(CFG.recognition.candidates, mask_weight=1.0)
        ),
    )
    weighted = image_circle_candidates(img, on, region.astype(bool))
    (x, y, r), *_ = sorted(weighted, key=lambda c: np.hypot(c[0] - 100, c[1] - 120))
    assert np.hypot(x - 100, y - 120) < 2.0 and abs(r - 20) < 3.0
    # The visible fruit is still found, where it was.
    assert any(np.hypot(x - 240, y - 80) < 2.0 for x, y, _ in weighted)


def test_region_weight_against_numpy() -> None:
    """channel * ((1 - w) + w * blur(region)): unchanged deep inside the region, scaled by 1 - w far outside."""
    from litchi_torch.recognition.candidates import _weight_by_region

    channel = np.full((60, 60), 200, np.uint8)
    region = np.zeros((60, 60), bool)
    region[10:50, 10:50] = True
    out = _weight_by_region(channel, region, 0.75, 1.5)
    soft = cv2.GaussianBlur(region.astype(np.float32), (0, 0), 1.5)
    np.testing.assert_array_equal(out, np.rint(200 * (0.25 + 0.75 * soft)).astype(np.uint8))
    assert out[30, 30] == 200 and out[0, 0] == 50


def test_fine_search_finds_small_fruit() -> None:
    """Fruit half the expected size (radius ~10 px at a 40 px fruit scale): the 2x second search
    finds them within a pixel, from crops around the region's parts, and appends them after the
    first search's circles."""
    fruit = [(80, 80, 10), (101, 80, 10), (200, 150, 11), (260, 60, 20)]
    img = _drawn(fruit)
    region = np.zeros(img.shape[:2], bool)
    for x, y, r in fruit:
        cv2.circle(region.view(np.uint8), (x, y), r + 3, 1, -1)
    coarse_cfg = dataclasses.replace(
        HOUGH_CFG,
        recognition=dataclasses.replace(
            HOUGH_CFG.recognition,
            candidates=dataclasses.replace(HOUGH_CFG.recognition.candidates, fine_radius_max_px=0.0),
        ),
    )
    coarse = image_circle_candidates(img, coarse_cfg, region)
    both = image_circle_candidates(img, HOUGH_CFG, region)
    assert not any(np.hypot(c[0] - 80, c[1] - 80) < 3 for c in coarse)  # the first search misses the touching pair
    np.testing.assert_array_equal(both[: len(coarse)], coarse)  # the first search's come first, unchanged
    fine = both[len(coarse) :]
    assert len(fine) and fine[:, 2].max() <= CFG.recognition.candidates.fine_radius_max_px + 0.5
    for x, y, r in fruit[:3]:
        bx, by, br = min(fine, key=lambda c: np.hypot(c[0] - x, c[1] - y))
        assert np.hypot(bx - x, by - y) < 1.0 and abs(br - r) < 1.5
    assert len(image_circle_candidates(img, HOUGH_CFG, np.zeros_like(region))) == len(
        image_circle_candidates(img, coarse_cfg, np.zeros_like(region))
    )  # no region, no crops


def _rim_support_loop(channel: np.ndarray, circles: np.ndarray, drop: float) -> np.ndarray:
    """Plain-loop reference of rim_support: Sobel gradients, 32 directions, radii 0.85 / 1 / 1.15 r."""
    f = channel.astype(np.float32)
    gx, gy = cv2.Sobel(f, cv2.CV_32F, 1, 0) / 8, cv2.Sobel(f, cv2.CV_32F, 0, 1) / 8
    h, w = f.shape
    out = []
    for x, y, r in circles:
        counted = falls = 0
        for k in range(32):
            a = 2 * np.pi * k / 32
            ux, uy = np.cos(a), np.sin(a)
            if not (0 <= round(x + r * ux) < w and 0 <= round(y + r * uy) < h):
                continue
            counted += 1
            for s in (0.85, 1.0, 1.15):
                px, py = int(np.rint(x + s * r * ux)), int(np.rint(y + s * r * uy))
                if 0 <= px < w and 0 <= py < h and -(gx[py, px] * ux + gy[py, px] * uy) > drop:
                    falls += 1
                    break
        out.append(falls / counted if counted else 0.0)
    return np.array(out)


def test_rim_support_against_a_loop() -> None:
    rng = np.random.default_rng(3)
    channel = cv2.GaussianBlur(rng.integers(0, 256, (60, 80)).astype(np.uint8), (0, 0), 2.0)
    circles = np.column_stack([rng.uniform(-5, 85, 40), rng.uniform(-5, 65, 40), rng.uniform(3, 20, 40)])
    np.testing.assert_allclose(rim_support(channel, circles, 2.0), _rim_support_loop(channel, circles, 2.0))
    assert rim_support(channel, np.array([[-100.0, -100.0, 5.0]]), 2.0).tolist() == [0.0]  # no sample inside


def test_rim_support_of_a_drawn_fruit() -> None:
    """A bright disk's own rim falls outward all round; a circle about a point beside it, or in a
    flat channel, has no such rim."""
    img = np.full((120, 160), 40, np.uint8)
    cv2.circle(img, (60, 60), 20, 220, -1, cv2.LINE_AA)
    channel = cv2.GaussianBlur(img, (0, 0), 1.5)
    share = rim_support(channel, np.array([[60.0, 60.0, 20.0], [60.0, 60.0, 23.0], [120.0, 60.0, 20.0]]), 8.0)
    assert share[0] == 1.0 and share[1] == 1.0  # 23 px: the 0.85 r sample sits on the rim
    assert share[2] < 0.3
    assert rim_support(np.full((50, 50), 100, np.uint8), np.array([[25.0, 25.0, 10.0]]), 8.0).tolist() == [0.0]


def test_blob_candidates_find_drawn_disks_at_their_size() -> None:
    """Bright disks of radius 10, 18 and 27 on a dark channel: each is the strongest blob near its
    centre, within 2 px (the stack is computed at a third of the resolution) and 20% of its radius."""
    disks = [(50, 60, 10), (130, 70, 18), (230, 110, 27)]
    img = np.full((180, 300), 30, np.uint8)
    for x, y, r in disks:
        cv2.circle(img, (x, y), r, 220, -1, cv2.LINE_AA)
    found = blob_candidates(img, None, 9.0, 30.0, 8)
    assert found.shape[1] == 3
    for x, y, r in disks:
        near = found[np.hypot(found[:, 0] - x, found[:, 1] - y) < r]
        bx, by, br = near[0]  # the strongest blob near this disk
        assert np.hypot(bx - x, by - y) < 2.0 and abs(br - r) < 0.2 * r
    assert len(blob_candidates(np.full((60, 60), 90, np.uint8), None, 9.0, 30.0, 8)) == 0  # flat: no blob
    region = np.zeros(img.shape, bool)
    region[:, :100] = True  # only the first disk's centre
    inside = blob_candidates(img, region, 9.0, 30.0, 8)
    assert len(inside) and (inside[:, 0] < 100).all()


def test_blob_candidates_come_after_the_hough_ones() -> None:
    """The blobs that pass the rim test are appended after both Hough searches' circles, which
    stay as they were."""
    fruit = [(100, 120, 20), (138, 120, 20), (240, 80, 16)]
    img = _drawn(fruit)
    hough = image_circle_candidates(img, HOUGH_CFG)
    all_ = image_circle_candidates(img, CFG)
    np.testing.assert_array_equal(all_[: len(hough)], hough)
    blobs = all_[len(hough) :]
    assert len(blobs)
    rc = CFG.recognition.candidates
    channel = edge_channel(img, rc.blur_sigma_px)
    assert (rim_support(channel, blobs, rc.blob_rim_drop) >= rc.blob_rim_share).all()
    for x, y, r in fruit:  # every drawn fruit is among the blobs
        assert np.hypot(blobs[:, 0] - x, blobs[:, 1] - y).min() < 3.0


def test_select_in_mask_reports_a_given_score() -> None:
    """With a fourth column, the candidates' own scores (a logistic judge's probabilities) replace the fill."""
    mask = np.zeros((100, 200), np.uint8)
    mask[20:80, 20:80] = 1
    cands = np.array([[50.0, 50.0, 20.0, 0.9], [150.0, 50.0, 15.0, 0.8]])
    assert select_in_mask(cands, mask, 0.6, 0.7).tolist() == [[50.0, 50.0, 20.0, 0.9]]
    # A fifth column (a CNN judge's aspect) travels with its row.
    with_aspect = np.column_stack([cands, [1.5, 0.7]])
    assert select_in_mask(with_aspect, mask, 0.6, 0.7).tolist() == [[50.0, 50.0, 20.0, 0.9, 1.5]]
    assert select_in_mask(with_aspect, mask, 0.0, 0.7).tolist() == with_aspect.tolist()
    with pytest.raises(InputError, match=r"\(N, 3\), \(N, 4\) or \(N, 5\)"):
        select_in_mask(np.zeros((2, 6)), mask, 0.6, 0.7)
