"""The real-image check of the NCC matcher: Middlebury 2003 pairs with ground-truth disparity.

Templates at textured points are matched along their rows with the matcher's search band, peak
refinement and left-right check, and compared with the ground truth: what the matcher achieves on
real images, apart from the synthetic scenes.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import cv2
import numpy as np

from litchi_torch.errors import DataError, InputError
from litchi_torch.io import read_image
from litchi_torch.stereo.channels import to_grey
from litchi_torch.stereo.matching import back_disparity
from litchi_torch.stereo.ncc import refine_peak, search_band


def load_middlebury(folder: str | Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Read a Middlebury 2003 quarter-size scene: ``im2`` (left), ``im6`` (right), ``disp2 / 4``.

    Returns:
        ``(left, right, gt)``: uint8 (H, W, 3) RGB views and float32 (H, W) disparity (px, 0 = unknown).
    """
    folder = Path(folder)
    gt_path = folder / "disp2.pgm"
    gt = cv2.imread(str(gt_path), cv2.IMREAD_UNCHANGED)
    if gt is None:
        raise DataError(f"no Middlebury ground truth at {gt_path}")
    return read_image(folder / "im2.png"), read_image(folder / "im6.png"), gt.astype(np.float32) / 4.0


def middlebury_template_check(
    left: np.ndarray,
    right: np.ndarray,
    gt: np.ndarray,
    template: int = 41,
    n_points: int = 200,
    max_disparity: int = 64,
    min_std: float = 12.0,
    seed: int = 0,
    subpixel: bool = True,
    consistency_px: int = 1,
) -> dict[str, Any]:
    """Real-image check of the NCC matcher: templates at textured points against ground truth.

    ``n_points`` template centres are drawn (deterministically from ``seed``) among the pixels whose
    template lies inside the left image, whose whole disparity range ``[0, max_disparity]`` lies
    inside the right image, whose ground truth is known, and whose template's grey standard
    deviation is at least ``min_std`` (0..255). Each template is matched along its row (no row
    slack: the pairs are rectified) with :func:`~litchi_torch.stereo.ncc.search_band` and the
    parabola refinement, and compared with the ground truth at its centre. Each match also gets the
    matcher's left-right check (:func:`back_disparity`): its right window, searched back along
    the row, must peak within ``consistency_px`` of it; the share of consistent matches within 1 px
    says what the check keeps on real images.

    Args:
        left, right: uint8 (H, W, 3) RGB rectified views. gt: (H, W) left disparity (px), 0 = unknown.
        template: template side (px, odd). n_points: templates drawn. max_disparity: search range.
        min_std: texture threshold (grey levels). seed: sampling seed. subpixel: refine the peak.
        consistency_px: tolerance of the left-right check (px).

    Returns:
        ``{"points", "within_1px", "within_1px_share", "median_abs_error_px", "consistent",
        "consistent_within_1px", "consistent_within_1px_share", "template", "max_disparity",
        "min_std"}``.
    """
    if template % 2 != 1 or template < 3:
        raise InputError(f"template side must be odd and >= 3, got {template}")
    grey_l, grey_r = to_grey(left, "left image"), to_grey(right, "right image")
    if grey_l.shape != grey_r.shape or tuple(gt.shape) != tuple(grey_l.shape[-2:]):
        raise InputError("left, right and ground truth must have the same size")
    half = template // 2
    H, W = gt.shape
    mean = cv2.boxFilter(left.mean(axis=2), cv2.CV_64F, (template, template), normalize=True)
    sq = cv2.boxFilter(left.mean(axis=2) ** 2, cv2.CV_64F, (template, template), normalize=True)
    std = np.sqrt(np.maximum(sq - mean**2, 0.0))
    ys, xs = np.mgrid[0:H, 0:W]
    ok = (ys >= half) & (ys < H - half) & (xs >= half + max_disparity) & (xs < W - half) & (gt > 0) & (std >= min_std)
    cand = np.flatnonzero(ok)
    if cand.size < n_points:
        raise InputError(f"only {cand.size} textured points with ground truth; lower min_std or n_points")
    picks = np.sort(np.random.default_rng(seed).choice(cand, size=n_points, replace=False))
    left_flipped = np.ascontiguousarray(grey_l[:, ::-1])
    errors, consistent = [], []
    for p in picks:
        y, x = divmod(int(p), W)
        tpl = grey_l[y - half : y + half + 1, x - half : x + half + 1]
        band = search_band(grey_r, tpl, y - half, x - half, 0, max_disparity, 0)
        assert band is not None and not band.clipped  # guaranteed by the candidate mask
        scores = band.scores[0]
        k = int(scores.argmax())
        d = band.d_lo + (refine_peak(scores, k) if subpixel else k)
        errors.append(abs(d - float(gt[y, x])))
        d_int = band.d_lo + k
        window = grey_r[y - half : y + half + 1, x - half - d_int : x + half + 1 - d_int]
        back = back_disparity(left_flipped, window, y - half, x - half - d_int, 0, max_disparity)
        consistent.append(abs(back - d_int) <= consistency_px)
    err, ok = np.asarray(errors), np.asarray(consistent)
    within = int((err <= 1.0).sum())
    kept_within = int((err[ok] <= 1.0).sum())
    return {
        "points": int(n_points),
        "within_1px": within,
        "within_1px_share": within / n_points,
        "median_abs_error_px": float(np.median(err)),
        "consistent": int(ok.sum()),
        "consistent_within_1px": kept_within,
        "consistent_within_1px_share": kept_within / max(int(ok.sum()), 1),
        "template": template,
        "max_disparity": max_disparity,
        "min_std": min_std,
    }
