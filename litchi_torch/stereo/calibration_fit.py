"""Stereo calibration from chessboard pairs (section 2.1): :func:`calibrate_stereo`.

The paper calibrates its two parallel cameras with OpenCV from 15 poses of an 11x8-corner board and
uses R and T between them (eq. 1-2). :func:`calibrate_stereo` does the same with OpenCV's current
tools and records everything the later stages need:

1. corners per view: ``cv2.findChessboardCornersSB`` (sector-based), first with
   ``CALIB_CB_ACCURACY``, then without it, then the classic ``cv2.findChessboardCorners``; then
   ``cv2.cornerSubPix`` (see :func:`~litchi_torch.stereo.chessboard.detect_chessboard`). A pair is
   used only when the board is found in both views; every other pair is listed in
   :attr:`StereoCalibration.views_skipped` with the reason.
2. ``cv2.calibrateCamera`` per camera (5 distortion coefficients; ``k3`` fixed, see below).
3. ``cv2.stereoCalibrate`` *refining* both cameras' intrinsics from the per-camera estimates
   (``CALIB_USE_INTRINSIC_GUESS``) rather than fixing them: it is the joint least-squares fit of
   all the corners, which fixing the per-camera estimates can only approach. Views whose stereo
   error marks them as outliers are dropped and the fit repeated once.
4. ``cv2.stereoRectify`` with ``CALIB_ZERO_DISPARITY`` (equal principal points, so disparity is a
   plain column difference) and ``alpha`` (0: crop to valid pixels, 1: keep every source pixel).

``k3`` is fixed at 0 because with the 13-15 views of a calibration session it only trades off
against ``k1``/``k2`` (it hardly lowers the RMS) and makes the model unstable outside the board's area.

T and the baseline come out in the unit of ``square_mm`` (millimetres in this project).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from litchi_torch.errors import CalibrationError, InputError
from litchi_torch.stereo.calibration import StereoCalibration, rectification_q
from litchi_torch.stereo.chessboard import _align_corner_order, _as_grey, board_object_points, detect_chessboard

_STEREO_CRITERIA = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 200, 1e-9)
#: A used view whose stereo reprojection RMS exceeds max(1 px, 4 x the median) is dropped as an outlier.
_OUTLIER_MIN_PX = 1.0
_OUTLIER_FACTOR = 4.0


def _pair_name(left: str | Path | np.ndarray, right: str | Path | np.ndarray, index: int) -> str:
    """``left01.jpg|right01.jpg`` for files, ``pair00`` for arrays."""
    if isinstance(left, (str, Path)) and isinstance(right, (str, Path)):
        return f"{Path(left).name}|{Path(right).name}"
    return f"pair{index:02d}"


def _fit_rig(
    obj: np.ndarray, pts_l: list[np.ndarray], pts_r: list[np.ndarray], size: tuple[int, int]
) -> tuple[Any, ...]:
    """Per-camera calibration, then the stereo fit refining both from there (see the module notes).

    Returns:
        ``(rms_left, rms_right, rms_stereo, K1, D1, K2, D2, R, T, E, F, per_view (N, 2))``.
    """
    objs = [obj] * len(pts_l)
    flags = cv2.CALIB_FIX_K3
    rms_l, k1, d1, _, _ = cv2.calibrateCamera(objs, pts_l, size, None, None, flags=flags)
    rms_r, k2, d2, _, _ = cv2.calibrateCamera(objs, pts_r, size, None, None, flags=flags)
    rms, k1, d1, k2, d2, r, t, e, f, _, _, per_view = cv2.stereoCalibrateExtended(
        objs,
        pts_l,
        pts_r,
        k1,
        d1,
        k2,
        d2,
        size,
        None,
        None,
        flags=flags | cv2.CALIB_USE_INTRINSIC_GUESS,
        criteria=_STEREO_CRITERIA,
    )
    return rms_l, rms_r, rms, k1, d1, k2, d2, r, t, e, f, per_view.reshape(-1, 2)


def calibrate_stereo(
    left: Sequence[str | Path | np.ndarray],
    right: Sequence[str | Path | np.ndarray],
    pattern: tuple[int, int] = (11, 8),
    square_mm: float = 25.0,
    alpha: float = 0.0,
    min_views: int = 3,
) -> StereoCalibration:
    """Calibrate a horizontal stereo rig from chessboard pairs (section 2.1, eq. 1-2).

    Args:
        left, right: the views as image paths or uint8 RGB / grey arrays, paired by position (sort
            file names before: ``litchi calibrate`` pairs globs by sorted order).
        pattern: (cols, rows) inner corners of the board (paper: 11x8).
        square_mm: side of a board square (mm); sets the unit of T, the baseline and depth.
        alpha: ``cv2.stereoRectify`` free scaling in [0, 1] (0 crops to valid pixels).
        min_views: the fewest usable pairs accepted (at least 3).

    Returns:
        The calibration, with the skipped pairs and their reasons in ``views_skipped``.

    Raises:
        CalibrationError: unequal numbers of left and right views, views of different sizes, fewer than
            ``min_views`` pairs with the board found in both views, or a rig that is not horizontal.
        InputError: a bad argument (pattern, square size, alpha).
        DataError: an image file that is missing or does not decode.
    """
    if len(left) != len(right):
        raise CalibrationError(f"got {len(left)} left and {len(right)} right views; calibration needs pairs")
    if len(pattern) != 2 or min(pattern) < 2:
        raise InputError(f"pattern must be (cols, rows) inner corners >= 2, got {pattern}")
    if not square_mm > 0:
        raise InputError(f"square size must be positive (mm), got {square_mm}")
    if not 0.0 <= alpha <= 1.0:
        raise InputError(f"alpha must be within [0, 1], got {alpha}")
    min_views = max(3, int(min_views))
    pattern = (int(pattern[0]), int(pattern[1]))

    size: tuple[int, int] | None = None
    obj = board_object_points(pattern, square_mm)
    pts_l: list[np.ndarray] = []
    pts_r: list[np.ndarray] = []
    used: list[str] = []
    skipped: list[dict[str, str]] = []
    for i, (lv, rv) in enumerate(zip(left, right)):
        name = _pair_name(lv, rv, i)
        gl, gr = _as_grey(lv, f"left view {i}"), _as_grey(rv, f"right view {i}")
        for g, side in ((gl, "left"), (gr, "right")):
            this = (g.shape[1], g.shape[0])
            if size is None:
                size = this
            elif this != size:
                raise CalibrationError(
                    f"{side} view of pair {name} is {this[0]}x{this[1]} px, others are {size[0]}x{size[1]}; "
                    "all calibration images must come from the same resolution"
                )
        cl, cr = detect_chessboard(gl, pattern), detect_chessboard(gr, pattern)
        if cl is None or cr is None:
            where = "both views" if cl is None and cr is None else ("left view" if cl is None else "right view")
            skipped.append({"view": name, "reason": f"no {pattern[0]}x{pattern[1]} board found in the {where}"})
            continue
        cr = _align_corner_order(cl, cr, pattern)
        pts_l.append(cl)
        pts_r.append(cr)
        used.append(name)
    if len(used) < min_views:
        raise CalibrationError(
            f"only {len(used)} of {len(left)} pairs show the {pattern[0]}x{pattern[1]} board in both views; "
            f"need at least {min_views} ("
            + (
                "check --pattern: it counts inner corners"
                if len(used) < len(left)
                else "photograph more pairs of the board"
            )
            + ")"
        )
    assert size is not None
    fit = _fit_rig(obj, pts_l, pts_r, size)
    # A board detected with a wrong grid (e.g. partly out of view, a margin edge taken for a row of
    # corners) fits the single cameras well but not the pair: drop such views once and refit.
    worst = fit[-1].max(axis=1)
    limit = max(_OUTLIER_MIN_PX, _OUTLIER_FACTOR * float(np.median(worst)))
    keep = worst <= limit
    if not keep.all() and keep.sum() >= min_views:
        for i in np.flatnonzero(~keep):
            skipped.append({"view": used[i], "reason": f"stereo reprojection error {worst[i]:.2f} px (outlier)"})
        used = [n for n, k in zip(used, keep) if k]
        pts_l = [p for p, k in zip(pts_l, keep) if k]
        pts_r = [p for p, k in zip(pts_r, keep) if k]
        fit = _fit_rig(obj, pts_l, pts_r, size)
    rms_l, rms_r, rms, k1, d1, k2, d2, r, t, e, f, per_view = fit
    t = t.ravel()
    if abs(t[0]) < 2 * max(abs(t[1]), abs(t[2])):
        raise CalibrationError(
            f"the cameras are not side by side (T = {np.round(t, 1).tolist()} mm): only horizontal rigs are "
            f"supported; check that the pattern {pattern[0]}x{pattern[1]} is the board's inner corners (COLSxROWS) "
            "and that the left and right views pair up in sorted order"
        )
    if t[0] > 0:
        raise CalibrationError("the 'right' camera is left of the 'left' one (T_x > 0): swap --left and --right")
    r1, r2, p1, p2, q, _, _ = cv2.stereoRectify(
        k1, d1, k2, d2, size, r, t.reshape(3, 1), flags=cv2.CALIB_ZERO_DISPARITY, alpha=float(alpha)
    )
    errors = [{"view": n, "left": float(a), "right": float(b)} for n, (a, b) in zip(used, per_view)]
    return StereoCalibration(
        K1=k1,
        D1=d1.ravel()[:5],
        K2=k2,
        D2=d2.ravel()[:5],
        R=r,
        T=t,
        E=e,
        F=f,
        R1=r1,
        R2=r2,
        P1=p1,
        P2=p2,
        Q=rectification_q(p1, p2),
        image_size=size,
        rms_left=float(rms_l),
        rms_right=float(rms_r),
        rms_stereo=float(rms),
        per_view_errors=errors,
        views_used=used,
        views_skipped=skipped,
        pattern=pattern,
        square_mm=float(square_mm),
        alpha=float(alpha),
    )
