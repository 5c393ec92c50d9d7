"""Fruit circles from a fruit mask (paper section 2.4.3), numpy / OpenCV only (no torch import).

Three detectors, chosen by ``cfg.recognition.circle_method``:

- ``image`` (default, ours): the image's own circles, kept where the mask says fruit
  (:func:`select_in_mask`); see :mod:`litchi_torch.recognition.candidates`.
- ``distance`` (ours) and ``hough`` (the paper) look at the mask alone; see
  :mod:`litchi_torch.recognition.mask_detectors`.

Radii are searched over ``[cfg.px(radius_min_px) / radius_widen, cfg.px(radius_max_px) * radius_widen]``
(of ``recognition.circles``): the paper's 15-25 px range (at a 40 px fruit), widened because real fruit sizes vary
about 2x within one image; ``radius_widen = 1`` is the paper's range.

Every circle gets the same score, its support (:mod:`litchi_torch.recognition.circle_measures`).

Same-circle merge (section 2.4.3, centres closer than 15 px are one circle): see :func:`merge_circles`.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from litchi_torch.errors import InputError
from litchi_torch.recognition.circle_measures import _check_mask, circle_fill
from litchi_torch.recognition.mask_detectors import _check_range, detect_circles_distance, detect_circles_hough
from litchi_torch.recognition.masks import fruit_mask

if TYPE_CHECKING:  # pragma: no cover
    from litchi_torch.config import Config

__all__ = [
    "Circle",
    "circles_to_array",
    "radius_range",
    "select_in_mask",
    "merge_circles",
    "mask_extents",
    "find_circles",
]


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
    rc = cfg.recognition.circles
    lo = cfg.px(rc.radius_min_px) / rc.radius_widen
    hi = cfg.px(rc.radius_max_px) * rc.radius_widen
    _check_range(lo, hi)
    return lo, hi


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
            rule of the ``image`` method (``recognition.candidates.nms``) alone to tell the same fruit.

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
            min_new_fraction=rc.circles.min_new_fraction,
            min_support=rc.circles.min_support,
            min_fill=rc.circles.min_fill,
            hough_candidates=rc.circles.hough_candidates,
        )
    elif method == "hough":
        found = detect_circles_hough(
            mask, r_min + growth, r_max + growth, sensitivity=rc.circles.hough_sensitivity, min_dist=merge_px
        )
    elif method == "image":
        if candidates is None:
            raise InputError("circle method 'image' needs the image's candidate circles")
        # The image's circles have the fruit's own radii: no dilation growth to take off.
        growth = 0.0
        found = select_in_mask(candidates, mask, rc.candidates.min_fill, rc.candidates.nms)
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
    if (rc.label_source, rc.clusters.label_source) == ("circle", "circle") or not circles:
        return circles
    extents = mask_extents(circles_to_array(circles), mask, rc.label_reach, growth)
    return [dataclasses.replace(c, extent=tuple(float(v) for v in e)) for c, e in zip(circles, extents)]
