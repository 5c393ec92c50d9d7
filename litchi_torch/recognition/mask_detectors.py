"""The two circle detectors that look at the fruit mask alone (paper section 2.4.3), numpy / OpenCV only.

:func:`~litchi_torch.recognition.circles.find_circles` picks them by ``cfg.recognition.circle_method``
(the default, ``image``, selects among the image's own circles instead):

- ``distance`` (ours): verified selection of candidate circles. Candidates are (1) the local
  maxima of the mask's Euclidean distance transform: inside a union of disks the distance to the
  background peaks at each disk centre with the disk's radius as value, also where two fruit touch
  or overlap and form one blob, the case the paper's recipe handles badly; and
  (2) with ``hough_candidates`` (default on), ``cv2.HoughCircles`` circles, because in a tight group
  of three fruit the distance rises toward the middle of the group and the fruit centres are no
  peaks, while their outer arcs still vote for them. Candidates are accepted greedily, best
  ``support * fill`` first, each only if ``min_support`` of its outline lies on the mask boundary
  (rejects the inscribed "ghost" disk between fruit), ``min_fill`` of its disk is inside the mask
  (rejects Hough circles spanning two fruit or background), and ``min_new_fraction`` of its disk is
  not yet covered by accepted circles (a ridge of maxima inside one elongated fruit gives one circle,
  while two fruit overlapping by 40% of their diameter leave ~70% of the second disk new).
- ``hough`` (the paper): ``cv2.HoughCircles(HOUGH_GRADIENT)`` on the 0/255 mask, lightly blurred; it
  runs its own Canny (``param1`` is the high threshold; every mask step is far above it). MATLAB's
  ``imfindcircles`` accepts a centre when its accumulator, normalised so that a complete circle scores
  1, exceeds ``1 - Sensitivity``; HOUGH_GRADIENT counts one vote per edge pixel whose gradient line
  passes through the centre, ~``2 pi r / dp`` for a complete circle. So sensitivity 0.97 maps to
  ``param2 = (1 - 0.97) * 2 pi r_min / dp`` votes (a complete circle of the smallest radius would
  have to be 3% present), see :func:`hough_params`. Like imfindcircles at 0.97 this finds nearly
  every fruit and many weak false circles; a lower sensitivity trades a few fruit for far fewer of them.

Both score a circle by its support (:mod:`~litchi_torch.recognition.circle_measures`).
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from litchi_torch.errors import InputError
from litchi_torch.recognition.circle_measures import (
    _check_mask,
    _distances,
    circle_fill,
    circle_support,
    signed_distance,
)

__all__ = ["hough_params", "detect_circles_distance", "detect_circles_hough"]


def _check_range(r_min: float, r_max: float) -> None:
    if not (math.isfinite(r_min) and math.isfinite(r_max)) or r_min > r_max or r_max < 1:
        raise InputError(f"circle radius range [{r_min}, {r_max}] px is empty; need 0 < r_min <= r_max, r_max >= 1")


def hough_params(sensitivity: float, r_min: float, dp: float = 1.0) -> dict[str, float]:
    """OpenCV ``HOUGH_GRADIENT`` parameters equivalent to MATLAB ``imfindcircles`` sensitivity.

    ``param2 = max(1, (1 - sensitivity) * 2 pi r_min / dp)``: the votes of a complete circle of the
    smallest radius times imfindcircles' normalised threshold ``1 - sensitivity``. ``param1 = 100``
    (Canny high threshold; a blurred 0/255 mask step has a gradient of several hundred).

    Returns:
        ``{"dp", "param1", "param2"}``.
    """
    if not 0.0 <= sensitivity <= 1.0:
        raise InputError(f"sensitivity must be within [0, 1], got {sensitivity}")
    return {"dp": dp, "param1": 100.0, "param2": max(1.0, (1.0 - sensitivity) * 2 * math.pi * r_min / dp)}


def _hough(m: np.ndarray, r_min: float, r_max: float, sensitivity: float, min_dist: float) -> np.ndarray:
    """Raw ``(N, 3)`` HoughCircles output on a 0/1 mask, strongest first, radii within range."""
    p = hough_params(sensitivity, r_min)
    img = cv2.GaussianBlur(m * 255, (5, 5), 1.0)
    found = cv2.HoughCircles(
        img,
        cv2.HOUGH_GRADIENT,
        p["dp"],
        max(1.0, min_dist),
        param1=p["param1"],
        param2=p["param2"],
        minRadius=max(1, int(math.floor(r_min))),
        maxRadius=max(1, int(math.ceil(r_max))),
    )
    if found is None:
        return np.zeros((0, 3))
    xyr = found[0, :, :3].astype(np.float64)
    # HOUGH_GRADIENT's centres sit +0.5 px off on synthetic disks (TECH_NOTES 4.2).
    xyr[:, :2] -= 0.5
    return xyr[(xyr[:, 2] >= r_min) & (xyr[:, 2] <= r_max)]


def detect_circles_hough(
    mask: np.ndarray, r_min: float, r_max: float, *, sensitivity: float, min_dist: float
) -> np.ndarray:
    """Circles by the circle Hough transform (the paper's method, via ``cv2.HoughCircles``).

    Args:
        mask: ``(H, W)`` binary fruit mask.
        r_min, r_max: searched radii (px).
        sensitivity: imfindcircles sensitivity (paper 0.97), mapped by :func:`hough_params`.
        min_dist: minimum distance between centres (px), the same-circle merge distance.

    Returns:
        ``float64 (N, 4)`` rows ``(x, y, r, support)`` in OpenCV's order (strongest first).
    """
    m = _check_mask(mask)
    _check_range(r_min, r_max)
    xyr = _hough(m, r_min, r_max, sensitivity, min_dist)
    return np.column_stack([xyr, circle_support(xyr, signed_distance(m))])


def _distance_peaks(inside: np.ndarray, r_min: float, r_max: float, min_dist: float) -> np.ndarray:
    """``(N, 3)`` maximal inscribed disks: local maxima of the inside distance, largest first."""
    # inside at a disk's centre is the distance to the first background pixel, r + 0.5 on average.
    r_map = inside - 0.5
    k = 2 * max(1, round(min_dist / 4)) + 1  # a square window: fast, and the selection dedups the rest
    peaks = (inside >= cv2.dilate(inside, np.ones((k, k), np.uint8))) & (r_map >= r_min)
    ys, xs = np.nonzero(peaks)
    order = np.argsort(-r_map[ys, xs], kind="stable")
    ys, xs = ys[order], xs[order]
    # Sub-pixel centre: the distance is a cone (slope 1) around a disk centre, so the offset is half
    # the difference of the two neighbours.
    pad = np.pad(inside, 1, mode="edge")
    dx = np.clip((pad[ys + 1, xs + 2] - pad[ys + 1, xs]) / 2, -0.5, 0.5)
    dy = np.clip((pad[ys + 2, xs + 1] - pad[ys, xs + 1]) / 2, -0.5, 0.5)
    return np.column_stack([xs + dx, ys + dy, np.minimum(r_map[ys, xs], r_max)])


def _select(
    cand: np.ndarray, m: np.ndarray, sdist: np.ndarray, min_new_fraction: float, min_support: float, min_fill: float
) -> np.ndarray:
    """Greedy verified selection of candidate circles, best ``support * fill`` first.

    A candidate is accepted when its outline support, its disk's fill and the share of its disk not
    yet covered by accepted circles all reach their minimum. Returns ``(N, 4)`` ``(x, y, r, support)``.
    """
    if len(cand) == 0:
        return np.zeros((0, 4))
    support, fill = circle_support(cand, sdist), circle_fill(cand, m)
    ok = (support >= min_support) & (fill >= min_fill)
    order = [i for i in np.argsort(-(support * fill), kind="stable") if ok[i]]
    h, w = m.shape
    covered = np.zeros((h, w), bool)
    kept: list[int] = []
    for i in order:
        x, y, r = cand[i]
        x0, x1 = max(0, int(x - r)), min(w, int(x + r) + 2)
        y0, y1 = max(0, int(y - r)), min(h, int(y + r) + 2)
        gy, gx = np.ogrid[y0:y1, x0:x1]
        disk = (gx - x) ** 2 + (gy - y) ** 2 <= r * r
        area = disk.sum()
        if area and (disk & ~covered[y0:y1, x0:x1]).sum() >= min_new_fraction * area:
            covered[y0:y1, x0:x1] |= disk
            kept.append(int(i))
    return np.column_stack([cand[kept], support[kept]])


def detect_circles_distance(
    mask: np.ndarray,
    r_min: float,
    r_max: float,
    *,
    min_dist: float,
    min_new_fraction: float = 0.4,
    min_support: float = 0.25,
    min_fill: float = 0.9,
    hough_candidates: bool = True,
) -> np.ndarray:
    """Circles by verified selection of distance-transform peaks (and Hough candidates), see module doc.

    Args:
        mask: ``(H, W)`` binary fruit mask.
        r_min, r_max: accepted radii (px); a peak above ``r_max`` (a blob wider than any fruit) is
            a candidate of radius ``r_max``.
        min_dist: the same-circle merge distance (px); sets the peak window.
        min_new_fraction: a candidate disk needs at least this share of its area not yet covered.
        min_support: a candidate needs at least this share of its outline on the mask boundary.
        min_fill: a candidate needs at least this share of its disk inside the mask.
        hough_candidates: also take ``cv2.HoughCircles`` circles as candidates (they find the fruit of
            a tight group of three, whose centres are no distance peaks). Their vote threshold is half
            the votes of a ``min_support`` share of the smallest circle's outline (votes spread over
            neighbouring accumulator cells), i.e. sensitivity ``1 - min_support / 2``.

    Returns:
        ``float64 (N, 4)`` rows ``(x, y, r, support)``, best first.
    """
    full = _check_mask(mask)
    _check_range(r_min, r_max)
    if not full.any():
        return np.zeros((0, 4))
    # Work on the mask's bounding box plus a margin wider than any circle: every mask pixel and every
    # outline sample lies inside it, so the distances and votes are those of the whole image, at a
    # fraction of the cost (fruit cover a small part of a canopy view).
    x, y, w, h = cv2.boundingRect(full)
    pad = int(math.ceil(r_max)) + 4
    x0, y0 = max(0, x - pad), max(0, y - pad)
    m = full[y0 : min(full.shape[0], y + h + pad), x0 : min(full.shape[1], x + w + pad)]
    inside, outside = _distances(m)
    cand = _distance_peaks(inside, r_min, r_max, min_dist)
    if hough_candidates:
        cand = np.concatenate([cand, _hough(m, r_min, r_max, 1.0 - min_support / 2, min_dist / 2)])
    found = _select(cand, m, inside - outside, min_new_fraction, min_support, min_fill)
    found[:, 0] += x0
    found[:, 1] += y0
    return found
