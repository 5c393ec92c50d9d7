"""Zero-mean normalised cross-correlation (the paper's eq. 10) as a convolution, and a band search.

Eq. 10 scores a shift d of the left cluster's box (the template T, grey) against the right image I:

    NCC = sum T'(i,j) I'(i,j) / sqrt(sum T'^2 * sum I'^2),   T' = T - mean T,   I' = W - mean W

over each template-sized window W of I. This is exactly OpenCV's ``TM_CCOEFF_NORMED``. Since T' sums
to zero, the numerator is one ``conv2d`` of the raw image with T' (no window mean needed), and the
window term is a box-sum identity: ``sum I'^2 = box(I^2) - box(I)^2 / n`` (TECH_NOTES 4.1), with
box sums from an integral image. The window statistics are taken in float64: in float32 the
difference of two box sums of a 41x41 window carries ~1e-4 of rounding noise, more than the whole
variance of a nearly flat window. The numerator is computed in the input's dtype.

Degenerate windows follow OpenCV (``common_matchTemplate``, verified against ``cv2.matchTemplate``):
a window whose sum of squared deviations is at most ``min(0.5/255^2, 10 eps_f32 sum W^2)`` (for
[0, 1] images: OpenCV's rule at uint8 scale) scores 0; a score that rounding pushed to within
1.125x beyond +-1 is clamped to +-1 and one further out is 0; a constant template (no variance)
scores 1 everywhere.

:func:`search_band` correlates a template only over the strip the epipolar and disparity
constraints allow (section 2.5.2), not the whole image, and :func:`parabola_peak` refines the best
disparity to sub-pixel precision (beyond the paper). It runs the torch convolution on tensors (the
differentiable research path) and ``cv2.matchTemplate`` on numpy arrays (the torch-free runtime);
the two agree to 1e-6 (see the tests), and this module imports torch only when a tensor comes in.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import cv2
import numpy as np

from litchi_torch.errors import InputError

if TYPE_CHECKING:
    import torch

__all__ = ["ncc_map", "BandScores", "search_band", "parabola_peak", "refine_peak"]

_FLT_EPSILON = 1.1920928955078125e-07
_DBL_EPSILON = 2.220446049250313e-16
#: OpenCV's absolute flat-window threshold (0.5 grey level^2 at uint8 scale), on the [0, 1] scale.
_FLAT_WINDOW = 0.5 / 255.0**2


def _box_sum(x: torch.Tensor, h: int, w: int) -> torch.Tensor:
    """Sum over every (h, w) window, valid positions only: (B,1,H,W) -> (B,1,H-h+1,W-w+1).

    An integral image (two cumulative sums, four look-ups per window), so the cost does not grow
    with the window; float64 keeps the differences of large sums exact enough.
    """
    import torch.nn.functional as F

    s = F.pad(x.cumsum(-1).cumsum(-2), (1, 0, 1, 0))
    return s[..., h:, w:] - s[..., :-h, w:] - s[..., h:, :-w] + s[..., :-h, :-w]


def ncc_map(image: torch.Tensor, template: torch.Tensor) -> torch.Tensor:
    """Zero-mean NCC of a template at every valid position of an image (eq. 10, TM_CCOEFF_NORMED).

    Args:
        image: (B, 1, H, W) float grey image (values in [0, 1] for OpenCV's flat-window rule).
        template: (1, 1, h, w) or (h, w) float grey template, h <= H, w <= W.

    Returns:
        (B, 1, H-h+1, W-w+1) scores in [-1, 1], in the image's dtype; entry (y, x) scores the
        window whose top-left pixel is (x, y). Differentiable in the image and the template.

    Raises:
        InputError: wrong ranks / channels, a non-floating tensor, or a template larger than the image.

    Example:
        >>> img = torch.rand(1, 1, 20, 30, dtype=torch.float64)
        >>> ncc_map(img, img[0, 0, 5:12, 8:17]).shape
        torch.Size([1, 1, 14, 22])
        >>> round(float(ncc_map(img, img[0, 0, 5:12, 8:17])[0, 0, 5, 8]), 6)
        1.0
    """
    import torch
    import torch.nn.functional as F

    if not isinstance(image, torch.Tensor) or image.ndim != 4 or image.shape[1] != 1:
        raise InputError(f"image must be a (B, 1, H, W) grey tensor, got {getattr(image, 'shape', type(image))}")
    if not isinstance(template, torch.Tensor) or template.ndim not in (2, 4):
        raise InputError("template must be a (1, 1, h, w) or (h, w) grey tensor")
    if not (image.is_floating_point() and template.is_floating_point()):
        raise InputError("image and template must be floating tensors (grey values in [0, 1])")
    t = template.reshape(1, 1, *template.shape[-2:]) if template.ndim == 2 else template
    if t.shape[:2] != (1, 1):
        raise InputError(f"template must have shape (1, 1, h, w), got {tuple(template.shape)}")
    h, w = int(t.shape[-2]), int(t.shape[-1])
    if h < 1 or w < 1 or h > image.shape[-2] or w > image.shape[-1]:
        raise InputError(
            f"template {w}x{h} px must be non-empty and fit in the {image.shape[-1]}x{image.shape[-2]} image"
        )
    out_dtype = image.dtype
    n = float(h * w)
    # The numerator has no cancellation (T' sums to 0): the image's dtype is precise enough, and a
    # float32 conv is an order of magnitude faster than a float64 one on CPU.
    t0 = t.double() - t.double().mean()
    t_norm2 = (t0 * t0).sum()
    # Centring the image (NCC ignores offsets) shrinks the products' magnitude, and so their rounding.
    num = F.conv2d(image - image.mean(), t0.to(out_dtype)).double()
    x = image.double()
    s1, s2 = _box_sum(x, h, w), _box_sum(x * x, h, w)
    var = s2 - s1 * s1 / n
    flat = var <= torch.clamp(10.0 * _FLT_EPSILON * s2, max=_FLAT_WINDOW)
    # sqrt and division only where they are defined, so that gradients stay finite elsewhere.
    den = torch.sqrt(torch.where(flat, torch.ones_like(var), var) * t_norm2.clamp_min(_DBL_EPSILON))
    den = torch.where(flat, torch.zeros_like(den), den)
    safe = torch.where(den > 0, den, torch.ones_like(den))
    r = torch.where(
        num.abs() < den,
        num / safe,
        torch.where(num.abs() < 1.125 * den, torch.sign(num), torch.zeros_like(num)),
    )
    constant_template = t_norm2 / n * 255.0**2 < _DBL_EPSILON
    r = torch.where(constant_template, torch.ones_like(r), r)
    return r.to(out_dtype)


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
    right: np.ndarray | torch.Tensor,
    template: np.ndarray | torch.Tensor,
    top: int,
    left: int,
    d_lo: int,
    d_hi: int,
    row_tolerance: int = 0,
) -> BandScores | None:
    """Correlate a left-image template along its epipolar rows of the right image (section 2.5.2).

    The template's top-left pixel is at column ``left``, row ``top`` of the left image. With
    disparity d (``x_right = x_left - d``) it is compared with the right window at column
    ``left - d``, rows ``top - row_tolerance .. top + row_tolerance``. Only that strip
    ``[top - tol, top + h - 1 + tol] x [left - d_hi, left + w - 1 - d_lo]`` is correlated. Rows
    and disparities whose window would leave the image are dropped.

    Args:
        right: grey right image: a (1, 1, H, W) tensor (torch convolution) or a float32 (H, W)
            numpy array (``cv2.matchTemplate``).
        template: (h, w) or (1, 1, h, w) grey template from the left image, of the same kind.
        top, left: template position in the left image (px, integers).
        d_lo, d_hi: disparity range (px, integers, d_lo <= d_hi).
        row_tolerance: rows searched above and below (rectification slack).

    Returns:
        The scores, or ``None`` when no disparity of the range keeps the window inside the image.
    """
    H, W = int(right.shape[-2]), int(right.shape[-1])
    h, w = int(template.shape[-2]), int(template.shape[-1])
    if d_lo > d_hi:
        raise InputError(f"disparity range must have d_lo <= d_hi, got [{d_lo}, {d_hi}]")
    r0, r1 = max(0, top - row_tolerance), min(H - h, top + row_tolerance)
    lo, hi = max(d_lo, left + w - W), min(d_hi, left)
    if r0 > r1 or lo > hi:
        return None
    strip = right[..., r0 : r1 + h, left - hi : left - lo + w]
    if isinstance(strip, np.ndarray):
        scores = cv2.matchTemplate(
            np.ascontiguousarray(strip, np.float32),
            np.ascontiguousarray(template, np.float32).reshape(h, w),
            cv2.TM_CCOEFF_NORMED,
        ).astype(np.float64)
    else:
        scores = ncc_map(strip, template)[0, 0].detach().cpu().double().numpy()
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


def refine_peak(scores: np.ndarray | torch.Tensor, k: int) -> float:
    """Sub-pixel position of the discrete peak ``k`` of a 1-D score profile (``k`` at the ends: ``k``)."""
    if 0 < k < scores.shape[0] - 1:
        return k + parabola_peak(float(scores[k - 1]), float(scores[k]), float(scores[k + 1]))
    return float(k)
