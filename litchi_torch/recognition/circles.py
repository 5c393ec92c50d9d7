"""Fruit circles from a fruit mask (paper section 2.4.3), numpy / OpenCV only (no torch import).

Three detectors, chosen by ``cfg.recognition.circle_method``:

- ``image`` (default, ours): the image's own circles, kept where the mask says fruit; see
  :mod:`litchi_torch.recognition.candidates`. The two below look at the mask alone.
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

Radii are searched over ``[cfg.px(hough_radius_min_px) / radius_widen, cfg.px(hough_radius_max_px) *
radius_widen]``: the paper's 15-25 px range (at a 40 px fruit), widened because real fruit sizes vary
about 2x within one image; ``radius_widen = 1`` is the paper's range.

Every circle gets the same score, its **support**: the share of its outline (64 samples inside the
image) that lies within ``max(1.5, 0.1 r)`` px of the mask boundary. A fruit alone scores ~1, one
half-hidden in a cluster ~0.5, a ghost between fruit ~0.

Same-circle merge (section 2.4.3, centres closer than 15 px are one circle): see :func:`merge_circles`.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import cv2
import numpy as np

from litchi_torch.errors import InputError
from litchi_torch.recognition.masks import fruit_mask

if TYPE_CHECKING:  # pragma: no cover
    from litchi_torch.config import Config

__all__ = [
    "Circle",
    "circles_to_array",
    "radius_range",
    "signed_distance",
    "circle_support",
    "circle_fill",
    "select_in_mask",
    "hough_params",
    "detect_circles_distance",
    "detect_circles_hough",
    "merge_circles",
    "mask_extents",
    "find_circles",
]

_SUPPORT_SAMPLES = 64


@dataclass(frozen=True)
class Circle:
    """One fruit circle in image pixels (x right, y down, origin at the top-left pixel centre).

    Attributes:
        x, y: centre (px).
        r: radius (px), > 0.
        score: support in [0, 1] (see the module docstring); after fusion the best member's.
        sources: names of the classifiers that found it (empty for an unnamed map).
        extent: ``(x1, y1, x2, y2)`` box of the mask pixels the circle owns (``label_source: mask``,
            see :func:`mask_extents`), or None: the label is then the circle's box (below).
        aspect: width / height of the circle's box, > 0: a CNN judge's estimate of the fruit's
            outline as seen (:mod:`~litchi_torch.recognition.judge.cnn`); 1 is the square.
    """

    x: float
    y: float
    r: float
    score: float = 1.0
    sources: frozenset[str] = field(default_factory=frozenset)
    extent: tuple[float, float, float, float] | None = None
    aspect: float = 1.0

    @property
    def box(self) -> tuple[float, float, float, float]:
        """The fruit label ``(x1, y1, x2, y2)``, not clipped: the mask ``extent`` when set, else the
        circle's box: its minimum bounding box (the paper's label) at aspect 1, else the box of
        that aspect around the centre whose mean half-side is ``r``."""
        if self.extent is not None:
            return self.extent
        half_w = 2.0 * self.r * self.aspect / (1.0 + self.aspect)
        half_h = 2.0 * self.r / (1.0 + self.aspect)
        return (self.x - half_w, self.y - half_h, self.x + half_w, self.y + half_h)

    def to_dict(self) -> dict[str, object]:
        """JSON-able form: ``{"x", "y", "r", "score", "sources"}`` (sources sorted)."""
        return {"x": self.x, "y": self.y, "r": self.r, "score": self.score, "sources": sorted(self.sources)}


def circles_to_array(circles: Iterable[Circle]) -> np.ndarray:
    """``float64 (N, 4)`` rows ``(x, y, r, score)``."""
    rows = [(c.x, c.y, c.r, c.score) for c in circles]
    return np.asarray(rows, np.float64).reshape(-1, 4)


def radius_range(cfg: Config) -> tuple[float, float]:
    """The searched fruit radii ``(r_min, r_max)`` in px at the configured fruit diameter.

    Raises:
        InputError: the range is empty (``r_min > r_max``) or below 1 px.
    """
    rc = cfg.recognition
    lo = cfg.px(rc.hough_radius_min_px) / rc.radius_widen
    hi = cfg.px(rc.hough_radius_max_px) * rc.radius_widen
    _check_range(lo, hi)
    return lo, hi


def _check_range(r_min: float, r_max: float) -> None:
    if not (math.isfinite(r_min) and math.isfinite(r_max)) or r_min > r_max or r_max < 1:
        raise InputError(f"circle radius range [{r_min}, {r_max}] px is empty; need 0 < r_min <= r_max, r_max >= 1")


def _check_mask(mask: object) -> np.ndarray:
    if not isinstance(mask, np.ndarray) or mask.ndim != 2 or min(mask.shape) < 1:
        shape = getattr(mask, "shape", type(mask).__name__)
        raise InputError(f"mask must be a non-empty numpy (H, W) array, got {shape}")
    if mask.dtype.kind == "f" and not np.isfinite(mask).all():
        raise InputError("mask contains NaN or inf values")
    return mask.astype(bool).astype(np.uint8)


def _distances(m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(inside, outside)`` distance maps of a 0/1 mask: each pixel's distance to the nearest pixel
    of the other kind (OpenCV's 5x5 chamfer L2: close to Euclidean, and faster than the exact one)."""
    inside = cv2.distanceTransform(m, cv2.DIST_L2, 5)
    outside = cv2.distanceTransform(1 - m, cv2.DIST_L2, 5)
    return inside, outside


def signed_distance(mask: np.ndarray) -> np.ndarray:
    """Distance to the mask boundary (px): positive inside, negative outside.

    ``float32 (H, W)``: each pixel's distance to the nearest pixel of the other kind, so magnitudes
    are ``>= 1`` and the boundary lies between +1 and -1.
    """
    inside, outside = _distances(_check_mask(mask))
    return inside - outside


def _sample(xyr: np.ndarray, ux: np.ndarray, uy: np.ndarray, shape: tuple[int, int]) -> tuple[np.ndarray, ...]:
    """Pixel indices of unit-pattern points ``(ux, uy)`` scaled onto each circle, and which are in the image."""
    h, w = shape
    px = np.rint(xyr[:, :1] + xyr[:, 2:3] * ux).astype(np.int64)
    py = np.rint(xyr[:, 1:2] + xyr[:, 2:3] * uy).astype(np.int64)
    valid = (px >= 0) & (px < w) & (py >= 0) & (py < h)
    return py.clip(0, h - 1), px.clip(0, w - 1), valid


_T = np.linspace(0.0, 2 * np.pi, _SUPPORT_SAMPLES, endpoint=False)
_RING = (np.cos(_T), np.sin(_T))
# A uniform sampling of the unit disk (Vogel's sunflower spiral).
_K = np.arange(_SUPPORT_SAMPLES) + 0.5
_FILL = (
    np.sqrt(_K / _SUPPORT_SAMPLES) * np.cos(_K * 2.39996323),
    np.sqrt(_K / _SUPPORT_SAMPLES) * np.sin(_K * 2.39996323),
)


def circle_support(xyr: np.ndarray, sdist: np.ndarray) -> np.ndarray:
    """Share of each circle's outline that lies on the mask boundary.

    Args:
        xyr: ``(N, >=3)`` circles ``(x, y, r, ...)``.
        sdist: :func:`signed_distance` of the mask.

    Returns:
        ``float64 (N,)`` in [0, 1]: of the 64 outline samples inside the image, the share within
        ``max(1.5, 0.1 r)`` px of the boundary (``|sdist| - 0.5`` is the distance to the boundary).
        A circle with no sample inside the image scores 0.
    """
    if len(xyr) == 0:
        return np.zeros(0)
    py, px, valid = _sample(xyr, *_RING, sdist.shape)
    near = (np.abs(sdist[py, px]) - 0.5 <= np.maximum(1.5, 0.1 * xyr[:, 2:3])) & valid
    n = valid.sum(1)
    return np.where(n > 0, near.sum(1) / np.maximum(n, 1), 0.0)


def circle_fill(xyr: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """Share of each circle's disk (64 uniform samples inside the image) that is in the mask.

    Args:
        xyr: ``(N, >=3)`` circles.
        mask: ``(H, W)`` 0/1 mask.

    Returns:
        ``float64 (N,)`` in [0, 1]; 0 for a circle entirely outside the image.
    """
    if len(xyr) == 0:
        return np.zeros(0)
    py, px, valid = _sample(xyr, *_FILL, mask.shape)
    n = valid.sum(1)
    return np.where(n > 0, ((mask[py, px] > 0) & valid).sum(1) / np.maximum(n, 1), 0.0)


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


def mask_extents(xyr: np.ndarray, mask: np.ndarray, reach: float, growth: float = 0.0) -> np.ndarray:
    """The box of the mask pixels each circle owns: a fruit label that follows the visible fruit.

    A mask pixel belongs to the circle of smallest normalised distance ``|p - c| / r`` (a weighted
    Voronoi split of the blob, so a large fruit keeps its share of a blob it shares with a small one)
    and counts only within ``reach * r`` of that centre, so a blob whose other fruit were not found
    gives no blob-sized label.

    Args:
        xyr: ``(N, >=3)`` circles ``(x, y, r, ...)`` in the mask's pixels.
        mask: ``(H, W)`` 0/1 fruit mask the circles were found in.
        reach: owned pixels lie within ``reach * r`` of the centre (>= 1; an elongated fruit needs
            its semi-major over semi-minor axis).
        growth: px the mask morphology grew each outline (:func:`~.masks.fruit_mask`), taken off.

    Returns:
        ``float64 (N, 4)`` boxes ``(x1, y1, x2, y2)`` over the owned pixel centres (px), shrunk by
        ``growth``; a circle owning no pixel keeps its square.
    """
    m = _check_mask(mask)
    c = np.asarray(xyr, np.float64).reshape(-1, xyr.shape[-1] if len(xyr) else 3)[:, :3]
    h, w = m.shape
    out = np.column_stack([c[:, 0] - c[:, 2], c[:, 1] - c[:, 2], c[:, 0] + c[:, 2], c[:, 1] + c[:, 2]])
    # Only circles with |c_i - c_j| < reach (r_i + r_j) can claim a pixel within reach of circle i.
    d = np.hypot(c[:, None, 0] - c[None, :, 0], c[:, None, 1] - c[None, :, 1])
    rivals = d < reach * (c[:, None, 2] + c[None, :, 2])
    for i, (x, y, r) in enumerate(c):
        x0, x1 = max(0, int(x - reach * r)), min(w, int(x + reach * r) + 2)
        y0, y1 = max(0, int(y - reach * r)), min(h, int(y + reach * r) + 2)
        if x0 >= x1 or y0 >= y1:
            continue
        gy, gx = np.ogrid[y0:y1, x0:x1]
        own_d = np.hypot(gx - x, gy - y) / r
        owned = (m[y0:y1, x0:x1] > 0) & (own_d <= reach)
        for j in np.nonzero(rivals[i])[0]:
            if j != i:
                owned &= np.hypot(gx - c[j, 0], gy - c[j, 1]) / c[j, 2] >= own_d
        ys, xs = np.nonzero(owned)
        if len(xs):
            out[i] = (x0 + xs.min() + growth, y0 + ys.min() + growth, x0 + xs.max() - growth, y0 + ys.max() - growth)
    return out


def merge_circles(circles: Sequence[Circle], distance: float) -> list[Circle]:
    """Same-circle merge (section 2.4.3): circles whose centres are closer than ``distance`` are one.

    Greedy, not transitive (a chain of circles 10 px apart does not collapse into one): the best
    remaining circle (highest score, then most sources, then largest radius) takes every remaining
    circle whose centre is closer than ``distance`` to it. The merged circle has the score-weighted
    mean centre and radius of its group (the members are noisy estimates of one fruit), the best
    member's score, and the union of the members' sources; its aspect is their score-weighted
    geometric mean. When any member has a mask ``extent``, the merged extent is the score-weighted
    mean of the members' labels (:attr:`Circle.box`).

    Args:
        circles: any circles (one classifier's, or the union of several).
        distance: merge distance (px), ``cfg.px(cfg.recognition.merge_distance_px)``.

    Returns:
        the merged circles, best first.
    """
    if not circles:
        return []
    arr = circles_to_array(circles)
    order = sorted(range(len(circles)), key=lambda i: (-arr[i, 3], -len(circles[i].sources), -arr[i, 2], i))
    free = np.ones(len(circles), bool)
    d2 = (arr[:, None, 0] - arr[None, :, 0]) ** 2 + (arr[:, None, 1] - arr[None, :, 1]) ** 2
    boxes = np.array([c.box for c in circles], np.float64)
    out: list[Circle] = []
    for i in order:
        if not free[i]:
            continue
        group = np.nonzero(free & (d2[i] < distance * distance))[0]
        free[group] = False
        wts = np.maximum(arr[group, 3], 1e-6)
        x, y, r = (arr[group, :3] * wts[:, None]).sum(0) / wts.sum()
        sources = frozenset().union(*(circles[j].sources for j in group))
        extent = None
        if any(circles[j].extent is not None for j in group):
            extent = tuple(float(v) for v in (boxes[group] * wts[:, None]).sum(0) / wts.sum())
        aspect = math.exp(sum(w * math.log(circles[j].aspect) for j, w in zip(group, wts)) / wts.sum())
        out.append(Circle(float(x), float(y), float(r), float(arr[i, 3]), sources, extent, aspect))
    return out


def select_in_mask(candidates: np.ndarray, mask: np.ndarray, min_fill: float, nms: float) -> np.ndarray:
    """The candidates that a mask confirms, best first.

    Args:
        candidates: ``(N, 3)`` circles ``(x, y, r)``, best first
            (:func:`~litchi_torch.recognition.candidates.image_circle_candidates`),
            or ``(N, 4)`` with a score each (a judge's probability) as the fourth column,
            or ``(N, 5)`` with the aspect of each one's box as the fifth (a CNN judge's).
        mask: ``(H, W)`` 0/1 fruit mask of one classifier, same pixels as the candidates.
        min_fill: share of a disk that must lie in the mask, in [0, 1].
        nms: a candidate whose centre is closer than ``nms * max(r, r_accepted)`` to an accepted
            circle's is the same fruit.

    Returns:
        ``float64 (K, 4)`` rows ``(x, y, r, score)`` of the accepted circles (``(K, 5)`` with the
        aspect, when given); the score is the candidate's own where given, else its fill.
    """
    if not isinstance(mask, np.ndarray) or mask.ndim != 2:
        raise InputError(f"mask must be a numpy (H, W) array, got {getattr(mask, 'shape', type(mask).__name__)}")
    rows = np.asarray(candidates, np.float64)
    if rows.size == 0:
        rows = rows.reshape(0, 3)
    if rows.ndim != 2 or rows.shape[1] not in (3, 4, 5):
        raise InputError(f"candidates must be (N, 3), (N, 4) or (N, 5), got {rows.shape}")
    xyr = rows[:, :3]
    fill = circle_fill(xyr, mask)
    if rows.shape[1] == 3:
        rows = np.column_stack([xyr, fill])
    kept: list[int] = []
    circles: list[tuple[float, float, float]] = []  # the kept ones, as plain floats: the loop is hot
    for i, ((x, y, r), f) in enumerate(zip(xyr.tolist(), fill.tolist())):
        if f < min_fill or any(math.hypot(x - kx, y - ky) < nms * max(r, kr) for kx, ky, kr in circles):
            continue
        kept.append(i)
        circles.append((x, y, r))
    return rows[kept].reshape(-1, rows.shape[1])


def find_circles(
    prob: np.ndarray,
    cfg: Config,
    source: str | None = None,
    method: str | None = None,
    candidates: np.ndarray | None = None,
    merge: bool = True,
) -> list[Circle]:
    """The per-classifier recognition chain: probability map -> mask -> circles -> merged circles.

    Args:
        prob: ``float (H, W)`` fruit probability at image resolution, in [0, 1].
        cfg: configuration (``recognition.*``, ``classifiers.probability_threshold``, fruit diameter).
        source: classifier name stored in each circle's ``sources``.
        method: ``"distance"``, ``"hough"`` or ``"image"``; default ``cfg.recognition.circle_method``.
        candidates: for ``"image"``, the image's circles ``(N, 3)`` best first
            (:func:`~litchi_torch.recognition.candidates.image_circle_candidates`, one search per
            image shared by the classifiers), or ``(N, 4)`` with a score each, or ``(N, 5)`` with a
            score and the aspect of each one's box (a CNN judge's); the mask selects
            among them (:func:`select_in_mask`).
        merge: apply the same-circle merge (:func:`merge_circles`); ``False`` leaves the centre
            rule of the ``image`` method (``image_nms``) alone to tell the same fruit.

    Returns:
        merged circles, best first, radii of the fruit (the dilation growth, if any, taken off); when
        fruit or cluster labels come from the mask, each carries the box of the mask pixels it owns
        (:func:`mask_extents`).
    """
    rc = cfg.recognition
    method = method or rc.circle_method
    mask, growth = fruit_mask(prob, cfg)
    r_min, r_max = radius_range(cfg)
    merge_px = cfg.px(rc.merge_distance_px)
    if method == "distance":
        found = detect_circles_distance(
            mask,
            r_min + growth,
            r_max + growth,
            min_dist=merge_px,
            min_new_fraction=rc.min_new_fraction,
            min_support=rc.min_support,
            min_fill=rc.min_fill,
            hough_candidates=rc.hough_candidates,
        )
    elif method == "hough":
        found = detect_circles_hough(
            mask, r_min + growth, r_max + growth, sensitivity=rc.hough_sensitivity, min_dist=merge_px
        )
    elif method == "image":
        if candidates is None:
            raise InputError("circle method 'image' needs the image's candidate circles")
        # The image's circles have the fruit's own radii: no dilation growth to take off.
        growth = 0.0
        found = select_in_mask(candidates, mask, rc.image_min_fill, rc.image_nms)
    else:
        raise InputError(f"circle method must be 'distance', 'hough' or 'image', got {method!r}")
    names = frozenset([source]) if source else frozenset()
    rows = np.asarray(found, np.float64)
    rows = rows.reshape(0, 4) if rows.size == 0 else rows
    # A CNN judge's candidates come with their boxes' aspects (a fifth column).
    aspects = rows[:, 4] if rows.shape[1] > 4 else np.ones(len(rows))
    circles = [
        Circle(float(x), float(y), float(r - growth), float(s), names, aspect=float(a))
        for (x, y, r, s), a in zip(rows[:, :4], aspects)
    ]
    if merge:
        circles = merge_circles(circles, merge_px)
    if (rc.label_source, rc.cluster_label_source) == ("circle", "circle") or not circles:
        return circles
    extents = mask_extents(circles_to_array(circles), mask, rc.label_reach, growth)
    return [dataclasses.replace(c, extent=tuple(float(v) for v in e)) for c, e in zip(circles, extents)]
