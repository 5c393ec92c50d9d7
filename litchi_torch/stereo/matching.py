"""Matching clustered litchi fruit between rectified views by NCC of their boxes (section 2.5).

Each left cluster box (the minimum bounding rectangle of the cluster, section 2.5.2) is the template.
It is correlated (:func:`~litchi_torch.stereo.ncc.search_band`) along its own rows of the right
image, with ``row_tolerance_px`` rows of slack for imperfect rectification (the epipolar
constraint), over the disparities that a depth range allows. The best score must reach the
threshold (0.6 in the paper), and the matches must keep the clusters' left-to-right order (the
ordering constraint). The feature point of a cluster is its box centre, the intersection of the
box's diagonals (section 2.5.1); disparity is that point's column difference. The scoring function
is a parameter: ``cv2.matchTemplate`` (:func:`~litchi_torch.stereo.ncc.match_template`) in the
runtime, or the torch convolution of :mod:`litchi_torch.nn.ncc`, which gives the same scores.

Beyond the paper, a peak is only a match when it passes two checks (else the next lower peak above
the threshold is tried): its right window agrees with the box in mean (``max_mean_difference``;
NCC ignores the mean), and the window, searched back along the same rows of the left view, peaks
within ``consistency_px`` of the box (the left-right check: a window on a look-alike fruit finds
that fruit's own left view).

Outcomes (:class:`MatchResult.status`):

- ``matched``: best NCC >= threshold (and order kept, when enforced); ``disparity`` is sub-pixel when configured.
- ``undetermined``: the search window leaves the right image, so the match cannot be decided
  (paper: "the corresponding position of the litchi could not be determined ... should be
  ignored"): either no disparity of the range fits inside the image, or the image edge cut the
  range and the visible part holds no score above the threshold.
- ``rejected``: the whole range was searched and the best NCC is below the threshold, no peak
  above it passes the mean and left-right checks, the box is too small or has no texture, its
  fruit size allows no searched disparity, or no match satisfies the ordering constraint.

Ordering constraint (``stereo.matching.ordering_constraint``, off by default), as resolved here: it only
binds clusters that share image rows (it is a statement about points on one epipolar line).
Clusters are accepted in order of decreasing NCC; a cluster whose best disparity would put it on the
wrong side of an accepted cluster is re-searched among the local maxima of its NCC profile within
the disparities that keep the order (a shoulder of the forbidden peak is no match), and is rejected
when none reaches the threshold. It is off by default because, under the paper's 200 mm baseline at
0.4-1.5 m, the disparities of two clusters can differ by more than their distance apart, and then
their order really does flip between the views (a disparity gradient above 2).

The disparities searched come from :mod:`~litchi_torch.stereo.disparity_range`, the compared images
from :mod:`~litchi_torch.stereo.channels`; :mod:`~litchi_torch.stereo.real_pairs` checks the matcher on
real pairs with ground-truth disparity.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from typing import Any, Literal

import numpy as np

from litchi_torch.config import Config, StereoConfig
from litchi_torch.errors import InputError
from litchi_torch.stereo.channels import to_grey
from litchi_torch.stereo.ncc import BandScores, NccFunction, match_template, refine_peak, search_band
from litchi_torch.stereo.support import centre_weights, fruit_support, support_ncc

__all__ = [
    "MatchResult",
    "match_clusters",
    "match_by_fruit",
    "relabel",
    "back_disparity",
    "box_centre",
    "fruit_weights",
]


Box = tuple[float, float, float, float]
#: Templates whose grey standard deviation is below this (on 0..255) have nothing to correlate.
_MIN_TEMPLATE_STD = 1.0
_MIN_TEMPLATE_SIDE = 3
#: The search looks this share of the window's width past each end (at least _MIN_MARGIN_PX), so
#: that a cluster whose best score lies outside the window is told apart from one inside it.
_MARGIN_SHARE = 0.5
_MIN_MARGIN_PX = 8


@dataclass(frozen=True)
class MatchResult:
    """The match of one left cluster box in the right view (rectified pixel coordinates).

    Attributes:
        left_box: (x1, y1, x2, y2) in the rectified left image (px).
        status: ``'matched'``, ``'undetermined'`` or ``'rejected'`` (see the module notes).
        reason: why, in words (e.g. ``'best NCC 0.43 below threshold 0.6'``).
        right_box: (x1, y1, x2, y2) of the match in the rectified right image, or ``None``.
        disparity: ``x_left - x_right`` of the box centres (px, sub-pixel when enabled), or ``None``.
        ncc: the best score found (also for a rejected cluster, when one was computed), or ``None``.
        row_offset: rows the match lies below the left box (within the row tolerance).
        centre_left: the left box's diagonal intersection (u, v) (px).
        xyz_mm: the centre's (X, Y, Z) in the rectified left camera frame (mm), once triangulated.
    """

    left_box: Box
    status: Literal["matched", "undetermined", "rejected"]
    reason: str
    right_box: Box | None = None
    disparity: float | None = None
    ncc: float | None = None
    row_offset: int = 0
    centre_left: tuple[float, float] = (math.nan, math.nan)
    xyz_mm: tuple[float, float, float] | None = None

    @property
    def matched(self) -> bool:
        return self.status == "matched"

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready record (tuples become lists)."""
        return {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(self).items()}


def box_centre(box: Sequence[float]) -> tuple[float, float]:
    """The intersection of a box's diagonals (section 2.5.1): ((x1 + x2) / 2, (y1 + y2) / 2)."""
    x1, y1, x2, y2 = (float(v) for v in box)
    return 0.5 * (x1 + x2), 0.5 * (y1 + y2)


def _template_bounds(box: Sequence[float], width: int, height: int, index: int) -> tuple[int, int, int, int]:
    """Integer pixel bounds (c0, r0, c1, r1), inclusive, of a box clipped to the image."""
    try:
        x1, y1, x2, y2 = (float(v) for v in box)
    except (TypeError, ValueError):
        raise InputError(f"box {index} must be four numbers (x1, y1, x2, y2), got {box!r}") from None
    if not all(math.isfinite(v) for v in (x1, y1, x2, y2)) or x2 < x1 or y2 < y1:
        raise InputError(f"box {index} must be finite with x1 <= x2 and y1 <= y2, got {tuple(box)}")
    c0, r0 = max(0, round(x1)), max(0, round(y1))
    c1, r1 = min(width - 1, round(x2)), min(height - 1, round(y2))
    if c0 > c1 or r0 > r1:
        raise InputError(f"box {index} {tuple(box)} lies outside the {width}x{height} left image")
    return c0, r0, c1, r1


def fruit_weights(bounds: tuple[int, int, int, int], circles: Sequence[Sequence[float]], outside: float) -> np.ndarray:
    """Weights of a template's pixels for the fruit-weighted NCC: 1 inside the recognised fruit disks,
    ``outside`` away from them, with a soft edge of about a tenth of the radius (the silhouette
    carries signal, and recognised radii are off by a few px).

    Args:
        bounds: the template's ``(c0, r0, c1, r1)`` in the left view (px, inclusive).
        circles: its fruit ``(x, y, r)`` in the left view (px).
        outside: the weight away from every disk, in (0, 1].

    Returns:
        ``float32 (r1 - r0 + 1, c1 - c0 + 1)`` in ``[outside, 1]``.
    """
    c0, r0, c1, r1 = bounds
    ys, xs = np.mgrid[r0 : r1 + 1, c0 : c1 + 1].astype(np.float32)
    inside = np.zeros(ys.shape, np.float32)
    for x, y, r in (tuple(float(v) for v in c[:3]) for c in circles):
        edge = 0.1 * r + 1.0
        z = np.clip((r - np.hypot(xs - x, ys - y)) / edge, -30.0, 30.0)
        inside = np.maximum(inside, 1.0 / (1.0 + np.exp(-z)))
    return (outside + (1.0 - outside) * inside).astype(np.float32)


def _views(left: np.ndarray, right: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The matcher's views: both float32 (H, W, 4) with colour planes
    (:func:`~litchi_torch.stereo.channels.matching_views`), or both grey (:func:`to_grey`)."""
    coloured = [
        isinstance(v, np.ndarray) and v.ndim == 3 and v.shape[2] == 4 and v.dtype == np.float32 for v in (left, right)
    ]
    if coloured[0] != coloured[1]:
        raise InputError("give both views with colour planes (H, W, 4), or neither")
    if coloured[0]:
        return np.asarray(left, np.float32), np.asarray(right, np.float32)
    return to_grey(left, "left image"), to_grey(right, "right image")


def _plane(view: np.ndarray) -> np.ndarray:
    """The NCC channel of a view or window, (H, W), with or without colour planes."""
    return view[..., 0] if view.ndim == 3 else view


def _scorers(
    ncc: NccFunction,
    weights: np.ndarray | None,
    stereo: StereoConfig,
    template: np.ndarray,
    bounds: tuple[int, int, int, int],
    fruit: Sequence[Sequence[float]] | None,
) -> tuple[NccFunction, NccFunction]:
    """The scorers of a box and of its left-right check (mirrored weights): plain, fruit-weighted,
    or under adaptive support weights (``stereo.matching.support_colour_lab`` > 0, on views with
    colour planes: about the box's ``fruit`` when it has any, else about its centre)."""
    m = stereo.matching
    if m.support_colour_lab > 0:
        if template.ndim != 3:
            raise InputError(
                "adaptive support weights (stereo.matching.support_colour_lab > 0) need views with colour "
                "planes; prepare them with litchi_torch.stereo.channels.matching_views"
            )
        if ncc is not match_template:
            raise InputError(
                "adaptive support weights (stereo.matching.support_colour_lab > 0) have their own scorer; "
                "set stereo.matching.support_colour_lab=0 for another scoring function"
            )
        h, w = template.shape[:2]
        spatial = m.support_spatial_share * math.sqrt(h * w)
        if fruit is not None and len(fruit):
            near, reference = fruit_support(template, bounds, fruit, spatial)
        else:
            near, reference = centre_weights(h, w, spatial), None
        if weights is not None:
            near = near * weights
        sup = functools.partial(support_ncc, colour_scale=m.support_colour_lab, reference=reference)
        return functools.partial(sup, weights=near), functools.partial(sup, weights=np.ascontiguousarray(near[:, ::-1]))
    if template.ndim == 3:
        raise InputError(
            "views with colour planes are for adaptive support weights (stereo.matching.support_colour_lab > 0)"
        )
    if weights is None:
        return ncc, ncc
    if ncc is not match_template:
        raise InputError(
            "the fruit-weighted NCC (stereo.matching.outside_weight < 1) runs on OpenCV's scorer only; "
            "set stereo.matching.outside_weight=1 for another scoring function"
        )
    flipped = np.ascontiguousarray(weights[:, ::-1])
    return functools.partial(match_template, weights=weights), functools.partial(match_template, weights=flipped)


@dataclass
class _Candidate:
    """A cluster under consideration: its scores, and the integer disparity chosen so far."""

    index: int
    box: Box
    centre_x: float
    rows: tuple[int, int]
    band: BandScores
    best: np.ndarray  # (D,) best score over rows per disparity
    best_row: np.ndarray  # (D,) row index giving it
    k: int  # chosen disparity index
    cols: tuple[int, int]  # the template's columns (c0, c1), inclusive
    mean: float  # the template's mean value
    wide: BandScores  # the search past the window's ends (its margins)
    back: NccFunction  # the scorer of its left-right check

    @property
    def disparity(self) -> int:
        return self.band.d_lo + self.k

    @property
    def score(self) -> float:
        return float(self.best[self.k])


def _allowed(cand: _Candidate, accepted: list[_Candidate]) -> np.ndarray:
    """(D,) bool: disparities of ``cand`` that keep its order with every accepted cluster on its rows."""
    d = np.arange(cand.band.d_lo, cand.band.d_hi + 1, dtype=np.float64)
    ok = np.ones(d.shape, dtype=bool)
    for other in accepted:
        if other.rows[1] < cand.rows[0] or other.rows[0] > cand.rows[1] or other.centre_x == cand.centre_x:
            continue
        right_other = other.centre_x - other.disparity
        right_cand = cand.centre_x - d
        ok &= right_cand > right_other if cand.centre_x > other.centre_x else right_cand < right_other
    return ok


def _local_maxima(profile: np.ndarray) -> np.ndarray:
    """(D,) bool: entries at least as high as both neighbours (the ends compare with one)."""
    pad = np.pad(profile, 1, constant_values=-math.inf)
    return (profile >= pad[:-2]) & (profile >= pad[2:])


def match_clusters(
    left_grey: np.ndarray,
    right_grey: np.ndarray,
    boxes_left: Sequence[Sequence[float]],
    cfg: StereoConfig | Config,
    disparity_range: tuple[float, float],
    ncc: NccFunction = match_template,
    box_ranges: Sequence[tuple[float, float]] | None = None,
    box_fruit: Sequence[Sequence[Sequence[float]]] | None = None,
) -> list[MatchResult]:
    """Match left cluster boxes in the right view by NCC (sections 2.5.1-2.5.2).

    Args:
        left_grey, right_grey: the rectified views, same size: uint8 RGB / grey arrays or float grey
            (H, W) in [0, 1] (see :func:`to_grey`), or both float32 (H, W, 4) with colour planes
            for adaptive support weights (:func:`~litchi_torch.stereo.channels.matching_views`).
        boxes_left: N boxes (x1, y1, x2, y2) in the rectified left image (px, inclusive pixel centres).
        cfg: the stereo configuration (its ``matching``: ``ncc_threshold``, ``row_tolerance_px``, ``subpixel``).
        disparity_range: (d_min, d_max) searched (px); see :func:`disparity_range_from_depth`.
        ncc: the NCC scoring function: ``cv2.matchTemplate`` (:func:`~litchi_torch.stereo.ncc.match_template`,
            the runtime's) or the torch convolution of :func:`litchi_torch.nn.ncc.match_template`.
        box_ranges: optional (d_min, d_max) per box, e.g. from :func:`disparity_range_from_size`;
            each box is searched only where its range meets ``disparity_range``.
        box_fruit: optional fruit circles ``(x, y, r)`` per box (left view, px); with
            ``stereo.matching.outside_weight`` < 1 the NCC weights each box's pixels by them
            (:func:`fruit_weights`), so leaves in front or behind count less than the fruit.

    Returns:
        One :class:`MatchResult` per box, in the order of ``boxes_left``.

    Raises:
        InputError: the views differ in size, a box is malformed or outside the image, or the
            disparity range is invalid.
    """
    stereo = cfg.stereo if isinstance(cfg, Config) else cfg
    left, right = _views(left_grey, right_grey)
    if left.shape != right.shape:
        raise InputError(
            f"left and right images differ in size: {left.shape[1]}x{left.shape[0]} vs "
            f"{right.shape[1]}x{right.shape[0]} px (rectify both with one calibration)"
        )
    if not callable(ncc):
        raise InputError(f"ncc must be a scoring function (image, template) -> scores, got {ncc!r}")
    # The left-right check searches the mirrored left view (see _check).
    left_back = np.ascontiguousarray(left[:, ::-1]) if stereo.matching.consistency_px else None
    d_min, d_max = float(disparity_range[0]), float(disparity_range[1])
    if not (math.isfinite(d_min) and math.isfinite(d_max)) or d_min > d_max or d_max < 0:
        raise InputError(
            f"disparity range must be (d_min, d_max) with d_min <= d_max and d_max >= 0, got {disparity_range}"
        )
    d_lo, d_hi = max(0, math.floor(d_min)), math.ceil(d_max)
    if box_ranges is not None and len(box_ranges) != len(boxes_left):
        raise InputError(f"got {len(box_ranges)} disparity ranges for {len(boxes_left)} boxes")
    if box_fruit is not None and len(box_fruit) != len(boxes_left):
        raise InputError(f"got fruit for {len(box_fruit)} boxes, but {len(boxes_left)} boxes")
    outside_weight = float(stereo.matching.outside_weight)
    H, W = int(left.shape[0]), int(left.shape[1])
    threshold, tol = float(stereo.matching.ncc_threshold), int(stereo.matching.row_tolerance_px)

    results: dict[int, MatchResult] = {}
    candidates: list[_Candidate] = []
    for i, box in enumerate(boxes_left):
        c0, r0, c1, r1 = _template_bounds(box, W, H, i)
        lbox: Box = tuple(float(v) for v in box)  # type: ignore[assignment]
        centre = box_centre(lbox)
        base = {"left_box": lbox, "centre_left": centre}
        template = left[r0 : r1 + 1, c0 : c1 + 1]
        plane = _plane(template)
        if min(plane.shape) < _MIN_TEMPLATE_SIDE:
            results[i] = MatchResult(**base, status="rejected", reason=f"box under {_MIN_TEMPLATE_SIDE} px on a side")
            continue
        if float(plane.std()) * 255.0 < _MIN_TEMPLATE_STD:
            results[i] = MatchResult(**base, status="rejected", reason="box has no texture (flat grey template)")
            continue
        lo, hi = d_lo, d_hi
        if box_ranges is not None:
            lo, hi = max(lo, math.floor(box_ranges[i][0])), min(hi, math.ceil(box_ranges[i][1]))
            if lo > hi:
                results[i] = MatchResult(
                    **base,
                    status="rejected",
                    reason=f"its fruit size allows disparities {box_ranges[i][0]:.0f}..{box_ranges[i][1]:.0f}, "
                    f"outside the searched [{d_lo}, {d_hi}]",
                )
                continue
        weights = None
        if box_fruit is not None and len(box_fruit[i]) and outside_weight < 1:
            weights = fruit_weights((c0, r0, c1, r1), box_fruit[i], outside_weight)
        fruit = None if box_fruit is None else box_fruit[i]
        scorer, back = _scorers(ncc, weights, stereo, template, (c0, r0, c1, r1), fruit)
        margin = max(_MIN_MARGIN_PX, math.ceil(_MARGIN_SHARE * (hi - lo)))
        wide = search_band(right, template, r0, c0, max(0, lo - margin), hi + margin, tol, scorer)
        band = _inside(wide, lo, hi)
        if band is None:
            results[i] = MatchResult(
                **base,
                status="undetermined",
                reason=f"search window leaves the image (no disparity in [{lo}, {hi}] keeps it inside)",
            )
            continue
        best, best_row = band.profile()
        k = int(best.argmax())
        score = float(best[k])
        outside = _outside(wide, band, score, threshold, (d_lo, d_hi))
        if outside is not None:
            results[i] = MatchResult(**base, status="undetermined", reason=outside, ncc=score)
            continue
        if score < threshold:
            if band.clipped:
                reason = (
                    f"search window leaves the image (only disparities {band.d_lo}..{band.d_hi} visible) "
                    f"and best NCC {score:.2f} there is below threshold {threshold:g}"
                )
                results[i] = MatchResult(**base, status="undetermined", reason=reason, ncc=score)
            else:
                reason = f"best NCC {score:.2f} below threshold {threshold:g}"
                results[i] = MatchResult(**base, status="rejected", reason=reason, ncc=score)
            continue
        candidates.append(
            _Candidate(i, lbox, centre[0], (r0, r1), band, best, best_row, k, (c0, c1), float(plane.mean()), wide, back)
        )

    accepted: list[_Candidate] = []
    for cand in sorted(candidates, key=lambda c: -c.score):
        base = {"left_box": cand.box, "centre_left": box_centre(cand.box)}
        top = cand.k
        allowed = (
            _allowed(cand, accepted) if stereo.matching.ordering_constraint else np.ones(cand.best.shape, dtype=bool)
        )
        # Only true peaks: the shoulder of a peak, a pixel away, is no other match.
        peaks = np.flatnonzero(allowed & _local_maxima(cand.best) & (cand.best >= threshold))
        if not len(peaks):
            results[cand.index] = MatchResult(
                **base,
                status="rejected",
                ncc=cand.score,
                reason=f"violates ordering constraint (best NCC {cand.score:.2f} at disparity {cand.disparity} "
                "puts it on the wrong side of a cluster matched with a higher score)",
            )
            continue
        # NCC ignores the mean: a bright fruit's best NCC can lie on a dim patch of leaves of the same
        # shape. And a look-alike fruit on the same rows can outscore the true match. So the match is
        # the best peak whose window agrees with the box in mean and, matched back into the left view,
        # finds the box again (the left-right check).
        first_failure = None
        for k in peaks[np.argsort(-cand.best[peaks], kind="stable")]:
            cand.k = int(k)
            failure = _check(left_back, right, cand, stereo)
            first_failure = failure if first_failure is None else first_failure
            if failure is None:
                break
        else:
            cand.k = int(peaks[np.argmax(cand.best[peaks])])
            results[cand.index] = MatchResult(
                **base,
                status="rejected",
                ncc=cand.score,
                reason=f"best NCC {cand.score:.2f} at disparity {cand.disparity}, but {first_failure}, "
                "and no other peak above the threshold passes both checks",
            )
            continue
        limit = _at_limit(cand, (d_lo, d_hi))
        if limit is not None:
            results[cand.index] = MatchResult(**base, status="undetermined", ncc=cand.score, reason=limit)
            continue
        if not allowed[top]:
            reason = "re-searched within the ordering constraint"
        elif cand.k != top:
            reason = (
                f"NCC peak that passes the checks (the best, {float(cand.best[top]):.2f} "
                f"at disparity {cand.band.d_lo + top}, does not)"
            )
        else:
            reason = "best NCC above threshold"
        accepted.append(cand)
        results[cand.index] = _matched(cand, base, reason, bool(stereo.matching.subpixel))
    return [results[i] for i in range(len(boxes_left))]


def _inside(wide: BandScores | None, lo: int, hi: int) -> BandScores | None:
    """The part of a search band within the window ``[lo, hi]`` (and the image), or None;
    ``clipped`` when the image edge cut the window."""
    if wide is None or wide.d_hi < lo or wide.d_lo > hi:
        return None
    a, b = max(lo, wide.d_lo), min(hi, wide.d_hi)
    scores = wide.scores[:, a - wide.d_lo : b - wide.d_lo + 1]
    return BandScores(scores, wide.row_lo, a, b, clipped=(a, b) != (lo, hi))


def _side(near: bool, end: int, window: tuple[int, int]) -> str:
    """What lies past one end of a cluster's window: the depth window's limit or its fruit size's."""
    if end == (window[1] if near else window[0]):
        which = "min" if near else "max"
        return f"{'nearer' if near else 'farther'} than the configured depth window (stereo.matching.{which}_depth_mm)"
    return "outside the disparities its fruit size allows"


def _outside(
    wide: BandScores, band: BandScores, inside_best: float, threshold: float, window: tuple[int, int]
) -> str | None:
    """Why a cluster is out of range, when the best score of the search, margins included, lies
    past an end of its window, reaches the threshold and beats every score inside; else None."""
    profile = wide.profile()[0]
    k = int(profile.argmax())
    d, score = wide.d_lo + k, float(profile[k])
    if band.d_lo <= d <= band.d_hi or score < threshold or score <= inside_best:
        return None
    near = d > band.d_hi
    return (
        f"out of range: best NCC {score:.2f} at disparity {d}, past the {band.d_lo}..{band.d_hi} allowed "
        f"(the cluster lies {_side(near, band.d_hi if near else band.d_lo, window)})"
    )


def _at_limit(cand: _Candidate, window: tuple[int, int]) -> str | None:
    """Why the chosen disparity cannot be trusted: it lies at an end of the window where the search
    could not look past it (the image edge, or disparity 0), so the scores may still rise there;
    None when it lies inside, or the margin past that end scored lower."""
    if 0 < cand.k < len(cand.best) - 1:
        return None
    near = cand.k == len(cand.best) - 1
    if (cand.wide.d_hi > cand.band.d_hi) if near else (cand.wide.d_lo < cand.band.d_lo):
        return None  # the margin was searched, and held no better score
    return (
        f"at the search limit: best NCC {cand.score:.2f} at disparity {cand.disparity}, the "
        f"{'largest' if near else 'smallest'} of {cand.band.d_lo}..{cand.band.d_hi} searched, and the search "
        "cannot look past it (the image edge or disparity 0)"
    )


def _window(right: np.ndarray, cand: _Candidate) -> tuple[np.ndarray, int, int]:
    """The right window at the candidate's chosen disparity and row, with its top row and left column."""
    dy = cand.band.row_lo + int(cand.best_row[cand.k])
    (r0, r1), (c0, c1), d = cand.rows, cand.cols, cand.disparity
    return right[r0 + dy : r1 + dy + 1, c0 - d : c1 - d + 1], r0 + dy, c0 - d


def _check(left_flipped: np.ndarray | None, right: np.ndarray, cand: _Candidate, stereo: StereoConfig) -> str | None:
    """Why the candidate's chosen peak is no match, or ``None`` when it passes both checks.

    Mean: the two cameras are alike, so a true match has nearly the template's mean (NCC ignores it).
    Left-right: the right window, searched back along the same rows of the left view over the same
    disparities, must peak within ``stereo.matching.consistency_px`` of the template. A window on a
    look-alike fruit finds that fruit's own left view instead (:func:`back_disparity`, on the
    mirrored left view ``left_flipped``).
    """
    m = stereo.matching
    window, top, col = _window(right, cand)
    difference = abs(float(_plane(window).mean()) - cand.mean)
    if difference > m.max_mean_difference:
        return f"the mean there differs from the box's by {difference:.3f} (more than {m.max_mean_difference:g})"
    if not m.consistency_px:
        return None
    back = back_disparity(
        left_flipped, window, top, col, cand.band.d_lo, cand.band.d_hi, int(m.row_tolerance_px), cand.back
    )
    if abs(back - cand.disparity) > m.consistency_px:
        return f"matched back into the left view it finds disparity {back} (more than {m.consistency_px} px off)"
    return None


def back_disparity(
    left_flipped: np.ndarray,
    window: np.ndarray,
    top: int,
    col: int,
    d_lo: int,
    d_hi: int,
    row_tolerance: int = 0,
    ncc: NccFunction = match_template,
) -> int:
    """The disparity at which a right-view window best matches the left view (the left-right check).

    The left pixel of right column x at disparity d is x + d, so the search runs on the mirrored
    left view, where it is an ordinary :func:`~litchi_torch.stereo.ncc.search_band`.

    Args:
        left_flipped: the left view mirrored left-right (``left[:, ::-1]``), float32 (H, W).
        window: (h, w) float32 right-view window, its top-left pixel at row ``top``, column ``col``.
        d_lo, d_hi: disparities searched (px, integers); row_tolerance: rows above and below.
        ncc: the scoring function, as for :func:`~litchi_torch.stereo.ncc.search_band`.

    Returns:
        The integer disparity whose left window has the best NCC over the rows (the range
        clipped to the image).

    Raises:
        InputError: no disparity of the range keeps the left window inside the image.
    """
    h, w = window.shape[:2]
    mirrored = np.ascontiguousarray(window[:, ::-1])
    width = int(left_flipped.shape[1])
    band = search_band(left_flipped, mirrored, top, width - col - w, d_lo, d_hi, row_tolerance, ncc)
    if band is None:
        raise InputError(
            f"a {w}x{h} window at ({col}, {top}) has no disparity in [{d_lo}, {d_hi}] inside the left view"
        )
    profile, _ = band.profile()
    return band.d_lo + int(profile.argmax())


def match_by_fruit(
    left: np.ndarray,
    right: np.ndarray,
    failed: MatchResult,
    circles: Sequence[Sequence[float]],
    cfg: StereoConfig | Config,
    disparity_range: tuple[float, float],
    fruit_ranges: Sequence[tuple[float, float]] | None = None,
) -> MatchResult:
    """A second chance for a cluster whose box found no match: match its fruit one by one (ours).

    The fruit of one cluster can lie 60 mm apart in depth, 20 px of disparity at 0.5 m, and one
    can hide behind a leaf in one view only: then no shift of the whole box reaches the threshold.
    Each fruit's box (its circle's square) is matched with :func:`match_clusters`. When at least
    half of them match, the cluster's disparity is the median of theirs, and its right box is its
    left box shifted by it. A single fruit gets the second chance too: its cluster's box also holds
    the mask pixels the fruit owns, and the leaves or sky there lie at other depths, so its
    circle's square is the tighter template.

    Args:
        left, right: the views, as for :func:`match_clusters`.
        failed: the cluster's unmatched result (returned unchanged when the fruit do not match).
        circles: the cluster's fruit ``(x, y, r)`` in the left view (px), one or more.
        cfg, disparity_range: as for :func:`match_clusters`.
        fruit_ranges: optional disparity range per fruit (:func:`disparity_range_from_size`).

    Returns:
        A ``matched`` result (reason names the fruit that matched), or ``failed``.
    """
    boxes = [(x - r, y - r, x + r, y + r) for x, y, r in (tuple(float(v) for v in c[:3]) for c in circles)]
    left, right = _views(left, right)  # once, not again per box search
    h, w = left.shape[:2]
    inside = [k for k, b in enumerate(boxes) if b[0] < w - 1 and b[1] < h - 1 and b[2] > 0 and b[3] > 0]
    if not inside:
        return failed
    ranges = None if fruit_ranges is None else [fruit_ranges[k] for k in inside]
    own = [[circles[k]] for k in inside]  # each square weighted by its own fruit
    found = [
        m
        for m in match_clusters(
            left, right, [boxes[k] for k in inside], cfg, disparity_range, box_ranges=ranges, box_fruit=own
        )
        if m.matched
    ]
    if 2 * len(found) < len(circles):
        return failed
    d = float(np.median([m.disparity for m in found]))
    dy = int(np.median([m.row_offset for m in found]))
    return dataclasses.replace(
        failed,
        status="matched",
        right_box=_shifted(failed.left_box, d, dy),
        disparity=d,
        ncc=float(np.mean([m.ncc for m in found])),
        row_offset=dy,
        reason=f"matched by {len(found)} of its {len(circles)} fruit (the whole box: {failed.reason})",
    )


def _matched(cand: _Candidate, base: dict[str, Any], reason: str, subpixel: bool) -> MatchResult:
    """The matched record: sub-pixel disparity from the parabola on the best row."""
    row = int(cand.best_row[cand.k])
    k = refine_peak(cand.band.scores[row], cand.k) if subpixel else float(cand.k)
    d = cand.band.d_lo + k
    dy = cand.band.row_lo + row
    return MatchResult(
        **base,
        status="matched",
        reason=reason,
        right_box=_shifted(base["left_box"], d, dy),
        disparity=float(d),
        ncc=cand.score,
        row_offset=dy,
    )


def _shifted(box: Box, disparity: float, row_offset: int) -> Box:
    """A left box moved into the right view by a disparity and a row offset (px)."""
    x1, y1, x2, y2 = box
    return (x1 - disparity, y1 + row_offset, x2 - disparity, y2 + row_offset)


def relabel(match: MatchResult, box: Box) -> MatchResult:
    """The match of a cluster found with one of its boxes, reported for another (ours).

    The stereo stage matches what is seen of a cluster (its mask boxes: the part a leaf hides in
    the left view looks different in the right one) but reports its label, which also covers the
    hidden part: same disparity and row offset, the label moved into the right view, and the
    label's centre as the point to triangulate (section 2.5).
    """
    right = None if not match.matched or match.disparity is None else _shifted(box, match.disparity, match.row_offset)
    return dataclasses.replace(
        match, left_box=tuple(float(v) for v in box), right_box=right, centre_left=box_centre(box)
    )
