"""Zero-mean normalised cross-correlation (the paper's eq. 10) along the epipolar rows, numpy / OpenCV.

Eq. 10 scores a shift d of the left cluster's box (the template T, grey) against the right image I:

    NCC = sum T'(i,j) I'(i,j) / sqrt(sum T'^2 * sum I'^2),   T' = T - mean T,   I' = W - mean W

over each template-sized window W of I: OpenCV's ``TM_CCOEFF_NORMED`` (:func:`match_template`).
:func:`search_band` correlates a template only over the strip the epipolar and disparity constraints
allow (section 2.5.2), not the whole image, and :func:`parabola_peak` refines the best disparity to
sub-pixel precision (beyond the paper). The scoring function is a parameter, so the same search runs
with the differentiable torch NCC of :mod:`litchi_torch.nn.ncc`, which gives the same scores.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import cv2
import numpy as np

from litchi_torch.errors import InputError

__all__ = ["NccFunction", "match_template", "BandScores", "search_band", "parabola_peak", "refine_peak"]

#: Scores a float32 (h, w) template at every valid position of a float32 (H, W) image: the
#: (H-h+1, W-w+1) float64 NCC, entry (y, x) for the window whose top-left pixel is (x, y).
NccFunction = Callable[[np.ndarray, np.ndarray], np.ndarray]


def match_template(image: np.ndarray, template: np.ndarray, weights: np.ndarray | None = None) -> np.ndarray:
    """Eq. 10 at every valid position of an image: ``cv2.matchTemplate(..., TM_CCOEFF_NORMED)``.

    Args:
        image: (H, W) float grey image.
        template: (h, w) float grey template, h <= H, w <= W.
        weights: optional (h, w) weights M of the template's pixels, > 0: OpenCV's masked
            ``TM_CCOEFF_NORMED``, eq. 10 of ``M (T - mean_M T)`` and ``M (W - mean_M W)`` (means
            weighted by M, so products by M^2).

    Returns:
        (H-h+1, W-w+1) float64 scores in [-1, 1]; entry (y, x) scores the window whose top-left
        pixel is (x, y). A window without variance under the weights scores -1.
    """
    img, tpl = np.ascontiguousarray(image, np.float32), np.ascontiguousarray(template, np.float32)
    if weights is None:
        return cv2.matchTemplate(img, tpl, cv2.TM_CCOEFF_NORMED).astype(np.float64)
    scores = cv2.matchTemplate(img, tpl, cv2.TM_CCOEFF_NORMED, mask=np.ascontiguousarray(weights, np.float32))
    return np.nan_to_num(scores.astype(np.float64), nan=-1.0, posinf=-1.0, neginf=-1.0)


@dataclass(frozen=True)
class BandScores:
    """NCC of one template over its search strip.

    Attributes:
        scores: (R, D) numpy NCC; row r is the row offset ``row_lo + r`` from the template's own rows,
            column k the disparity ``d_lo + k`` (increasing).
        row_lo: the smallest row offset searched (<= 0).
        d_lo, d_hi: the disparities searched (px), after clipping to the image.
        clipped: whether the image edge cut the requested disparity range.
    """

    scores: np.ndarray
    row_lo: int
    d_lo: int
    d_hi: int
    clipped: bool

    def profile(self) -> tuple[np.ndarray, np.ndarray]:
        """Best score over the rows for each disparity, and the row index that gives it: (D,), (D,)."""
        return self.scores.max(axis=0), self.scores.argmax(axis=0)


def search_band(
    right: np.ndarray,
    template: np.ndarray,
    top: int,
    left: int,
    d_lo: int,
    d_hi: int,
    row_tolerance: int = 0,
    ncc: NccFunction = match_template,
) -> BandScores | None:
    """Correlate a left-image template along its epipolar rows of the right image (section 2.5.2).

    The template's top-left pixel is at column ``left``, row ``top`` of the left image. With
    disparity d (``x_right = x_left - d``) it is compared with the right window at column
    ``left - d``, rows ``top - row_tolerance .. top + row_tolerance``. Only that strip
    ``[top - tol, top + h - 1 + tol] x [left - d_hi, left + w - 1 - d_lo]`` is correlated. Rows
    and disparities whose window would leave the image are dropped.

    Args:
        right: float32 (H, W) grey right image, or (H, W, C) with planes the scorer reads.
        template: float32 (h, w) grey template from the left image (or (h, w, C), as ``right``).
        top, left: template position in the left image (px, integers).
        d_lo, d_hi: disparity range (px, integers, d_lo <= d_hi).
        row_tolerance: rows searched above and below (rectification slack).
        ncc: the scoring function (:func:`match_template`, or the torch one of :mod:`litchi_torch.nn.ncc`).

    Returns:
        The scores, or ``None`` when no disparity of the range keeps the window inside the image.
    """
    H, W = int(right.shape[0]), int(right.shape[1])
    h, w = int(template.shape[0]), int(template.shape[1])
    if d_lo > d_hi:
        raise InputError(f"disparity range must have d_lo <= d_hi, got [{d_lo}, {d_hi}]")
    r0, r1 = max(0, top - row_tolerance), min(H - h, top + row_tolerance)
    lo, hi = max(d_lo, left + w - W), min(d_hi, left)
    if r0 > r1 or lo > hi:
        return None
    scores = ncc(right[r0 : r1 + h, left - hi : left - lo + w], template)
    # Column j of the map is the right window starting at left - hi + j, i.e. disparity hi - j.
    return BandScores(np.ascontiguousarray(scores[:, ::-1]), r0 - top, lo, hi, clipped=(lo, hi) != (d_lo, d_hi))


def parabola_peak(left: float, centre: float, right: float) -> float:
    """Offset in [-0.5, 0.5] of the vertex of the parabola through three equally spaced scores.

    Args:
        left, centre, right: scores at positions -1, 0, +1, with ``centre`` the discrete maximum.

    Returns:
        The sub-pixel offset of the peak from the centre position (0 when the three are not a peak).
    """
    curvature = left - 2.0 * centre + right
    if not math.isfinite(curvature) or curvature >= 0:
        return 0.0
    return float(min(0.5, max(-0.5, 0.5 * (left - right) / curvature)))


def refine_peak(scores: np.ndarray, k: int) -> float:
    """Sub-pixel position of the discrete peak ``k`` of a 1-D score profile (``k`` at the ends: ``k``)."""
    if 0 < k < scores.shape[0] - 1:
        return k + parabola_peak(float(scores[k - 1]), float(scores[k]), float(scores[k + 1]))
    return float(k)
