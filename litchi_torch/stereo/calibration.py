"""The calibration record the pipeline reads (section 2.1): :class:`StereoCalibration` and its YAML file.

The record holds both cameras, R and T between them (eq. 1-2) and the rectification; it is checked
when built and when loaded (one that cannot rectify a horizontal pair is refused) and rescales to
other image sizes. :func:`~litchi_torch.stereo.calibration_fit.calibrate_stereo` fits one from
chessboard pairs, :func:`calibration_from_rig` builds one from known parameters.

Units: T, the baseline and Q's output are in the unit of ``square_mm`` (millimetres in this project).
Pixels follow the project's convention (origin at the centre of the top-left pixel), which is
OpenCV's.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from litchi_torch.errors import CalibrationError, DataError
from litchi_torch.io import is_tagged, read_yaml, write_yaml
from litchi_torch.outputs import OutputKind

__all__ = [
    "CALIBRATION_KIND",
    "StereoCalibration",
    "rectification_q",
    "calibration_from_rig",
    "CALIBRATION_FORMAT",
]


#: Written into every calibration file; :meth:`StereoCalibration.load` refuses other formats.
CALIBRATION_FORMAT = "litchi_torch.stereo_calibration/1"
#: A calibration file, recognised by its format tag: what ``litchi calibrate`` may replace.
CALIBRATION_KIND = OutputKind("a calibration", lambda path: is_tagged(path, "format", CALIBRATION_FORMAT))

#: Matrix fields and their shapes.
_MATRICES: dict[str, tuple[int, ...]] = {
    "K1": (3, 3),
    "D1": (5,),
    "K2": (3, 3),
    "D2": (5,),
    "R": (3, 3),
    "T": (3,),
    "E": (3, 3),
    "F": (3, 3),
    "R1": (3, 3),
    "R2": (3, 3),
    "P1": (3, 4),
    "P2": (3, 4),
    "Q": (4, 4),
}


#: |R^T R - I| and |det R - 1| above this: not a rotation.
_ROTATION_TOL = 1e-4


@dataclass(frozen=True)
class StereoCalibration:
    """A calibrated, rectified stereo rig (left = camera 1, the reference view).

    Attributes:
        K1, K2: (3, 3) camera matrices (px). D1, D2: (5,) distortion ``k1 k2 p1 p2 k3``.
        R: (3, 3) rotation and T: (3,) translation (mm) from the left to the right camera frame.
        E, F: (3, 3) essential and fundamental matrices.
        R1, R2: (3, 3) rectifying rotations. P1, P2: (3, 4) rectified projections (P2[0, 3] = Tx * f).
        Q: (4, 4) disparity-to-depth matrix: ``[X Y Z W] = Q [u v d 1]`` in the rectified left frame.
        image_size: (width, height) of the images the calibration was made for (px).
        rms_left, rms_right, rms_stereo: reprojection RMS (px) of the per-camera and stereo fits.
        per_view_errors: per used view, ``{"view", "left", "right"}`` stereo reprojection RMS (px).
        views_used: names of the pairs used. views_skipped: ``{"view", "reason"}`` per skipped pair.
        pattern: (cols, rows) inner corners of the board. square_mm: square side (mm).
        alpha: the ``stereoRectify`` free scaling used.
    """

    K1: np.ndarray
    D1: np.ndarray
    K2: np.ndarray
    D2: np.ndarray
    R: np.ndarray
    T: np.ndarray
    E: np.ndarray
    F: np.ndarray
    R1: np.ndarray
    R2: np.ndarray
    P1: np.ndarray
    P2: np.ndarray
    Q: np.ndarray
    image_size: tuple[int, int]
    rms_left: float = float("nan")
    rms_right: float = float("nan")
    rms_stereo: float = float("nan")
    per_view_errors: list[dict[str, Any]] = field(default_factory=list)
    views_used: list[str] = field(default_factory=list)
    views_skipped: list[dict[str, str]] = field(default_factory=list)
    pattern: tuple[int, int] = (11, 8)
    square_mm: float = 25.0
    alpha: float = 0.0

    def __post_init__(self) -> None:
        for name, shape in _MATRICES.items():
            value = np.asarray(getattr(self, name), dtype=np.float64)
            if value.size != math.prod(shape):
                raise CalibrationError(f"calibration field {name} must have shape {shape}, got {value.shape}")
            value = value.reshape(shape)
            if not np.isfinite(value).all():
                raise CalibrationError(f"calibration field {name} holds NaN or inf values")
            object.__setattr__(self, name, value)
        w, h = (int(v) for v in self.image_size)
        if w < 2 or h < 2:
            raise CalibrationError(f"calibration image_size must be (width, height) >= 2 px, got {self.image_size}")
        object.__setattr__(self, "image_size", (w, h))
        self._check_geometry()

    # ----------------------------------------------------------------------------------- checks
    def _check_geometry(self) -> None:
        """Refuse a record that cannot rectify a horizontal pair (each a user-facing one-liner)."""
        for name in ("K1", "K2"):
            k = getattr(self, name)
            if k[0, 0] <= 0 or k[1, 1] <= 0 or abs(k[2, 2] - 1) > 1e-9 or np.any(k[2, :2] != 0):
                raise CalibrationError(f"calibration {name} is not a camera matrix (positive fx, fy; last row 0 0 1)")
        for name in ("R", "R1", "R2"):
            r = getattr(self, name)
            if np.abs(r.T @ r - np.eye(3)).max() > _ROTATION_TOL or abs(np.linalg.det(r) - 1) > _ROTATION_TOL:
                raise CalibrationError(f"calibration {name} is not a rotation matrix: the rig cannot be rectified")
        p1, p2 = self.P1, self.P2
        # Rectified views must share rows: same fy, cy and no vertical offset between the cameras.
        if not np.allclose(p1[1], p2[1], rtol=0, atol=1e-6 * max(1.0, abs(p1[1, 1]))) or abs(p2[1, 3]) > 1e-9:
            raise CalibrationError(
                "calibration P1/P2 do not share image rows (vertical rig or edited file): re-run litchi calibrate"
            )
        if not np.allclose(p1[:, :3], p2[:, :3], rtol=0, atol=1e-6 * max(1.0, abs(p1[0, 0]))):
            raise CalibrationError(
                "calibration P1 and P2 differ in focal length or principal point (need CALIB_ZERO_DISPARITY)"
            )
        if p2[0, 3] >= 0 or abs(p1[0, 3]) > 1e-9:
            raise CalibrationError(
                "calibration P2[0,3] must be negative (the right camera to the right of the left one): this "
                "calibration has its cameras the other way round; re-run `litchi calibrate` with the --left and "
                "--right views swapped"
            )
        if not np.allclose(self.Q, rectification_q(p1, p2), rtol=1e-6, atol=1e-9):
            raise CalibrationError("calibration Q does not agree with P1/P2: the file was edited or is corrupt")

    def check_image_size(self, width: int, height: int, name: str = "image") -> None:
        """Raise :class:`CalibrationError` unless ``(width, height)`` is the calibrated size."""
        if (int(width), int(height)) != self.image_size:
            w0, h0 = self.image_size
            raise CalibrationError(
                f"{name} is {width}x{height} px but the calibration was made for {w0}x{h0}; "
                "use the same camera resolution or calibration.for_size()"
            )

    # ------------------------------------------------------------------------------- geometry
    @property
    def focal_px(self) -> float:
        """Rectified focal length f (px), ``P1[0, 0]``."""
        return float(self.P1[0, 0])

    @property
    def baseline_mm(self) -> float:
        """Rectified baseline ``-P2[0, 3] / f`` (mm): the distance between the camera centres."""
        return float(-self.P2[0, 3] / self.P2[0, 0])

    def rectification_maps(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``cv2.initUndistortRectifyMap`` maps for both views.

        Returns:
            ``(left_x, left_y, right_x, right_y)``, each float32 (H, W): for every rectified pixel the
            source column / row in the raw image (px), as ``cv2.remap`` and
            :class:`~litchi_torch.nn.rectify.Rectifier` take them.
        """
        size = self.image_size
        lx, ly = cv2.initUndistortRectifyMap(self.K1, self.D1, self.R1, self.P1, size, cv2.CV_32FC1)
        rx, ry = cv2.initUndistortRectifyMap(self.K2, self.D2, self.R2, self.P2, size, cv2.CV_32FC1)
        return lx, ly, rx, ry

    def scaled(self, factor: float) -> StereoCalibration:
        """The same rig for images resized by ``factor`` (e.g. 0.5 for 1280x960 -> 640x480).

        Pixel-centre convention: a resize by s maps x to ``s * (x + 0.5) - 0.5`` (what ``cv2.resize``
        does), so focal lengths scale by s and principal points by ``s * c + (s - 1) / 2``. Distortion,
        R, T, E, R1, R2 are unit-free or metric and do not change; F and Q are rebuilt from the scaled
        matrices.

        Raises:
            CalibrationError: the factor is not positive or the scaled size is below 2 px.
        """
        s = float(factor)
        if not s > 0 or not math.isfinite(s):
            raise CalibrationError(f"scale factor must be a positive number, got {factor}")
        w, h = self.image_size
        size = (round(w * s), round(h * s))
        if min(size) < 2:
            raise CalibrationError(f"scaling {w}x{h} by {s} leaves an image under 2 px")
        # A pixel-coordinate resize: x' = S x (homogeneous), applied to every image-side matrix.
        S = np.array([[s, 0.0, 0.5 * (s - 1)], [0.0, s, 0.5 * (s - 1)], [0.0, 0.0, 1.0]])
        k1, k2, p1, p2 = S @ self.K1, S @ self.K2, S @ self.P1, S @ self.P2
        f = np.linalg.inv(k2).T @ self.E @ np.linalg.inv(k1)
        return dataclasses.replace(
            self,
            K1=k1,
            K2=k2,
            P1=p1,
            P2=p2,
            F=f / f[2, 2] if abs(f[2, 2]) > 1e-12 else f,
            Q=rectification_q(p1, p2),
            image_size=size,
            per_view_errors=[{**e, "left": e["left"] * s, "right": e["right"] * s} for e in self.per_view_errors],
            rms_left=self.rms_left * s,
            rms_right=self.rms_right * s,
            rms_stereo=self.rms_stereo * s,
        )

    def for_size(self, width: int, height: int) -> StereoCalibration:
        """The calibration for images of ``width x height`` (same aspect ratio), via :meth:`scaled`.

        Raises:
            CalibrationError: the aspect ratio differs from the calibrated one by more than 1 px.
        """
        w0, h0 = self.image_size
        s = width / w0
        if abs(h0 * s - height) > 1.0 or abs(height / h0 * w0 - width) > 1.0:
            raise CalibrationError(
                f"cannot scale the {w0}x{h0} calibration to {width}x{height}: the aspect ratio differs"
            )
        out = self.scaled(s) if (width, height) != (w0, h0) else self
        return dataclasses.replace(out, image_size=(int(width), int(height)))

    # ------------------------------------------------------------------------------------- I/O
    def to_dict(self) -> dict[str, Any]:
        """Plain-Python record (lists for matrices), as written by :meth:`save`."""
        out: dict[str, Any] = {"format": CALIBRATION_FORMAT}
        for name in _MATRICES:
            out[name] = getattr(self, name).tolist()
        out.update(
            image_size=list(self.image_size),
            focal_px=self.focal_px,
            baseline_mm=self.baseline_mm,
            rms_left=float(self.rms_left),
            rms_right=float(self.rms_right),
            rms_stereo=float(self.rms_stereo),
            per_view_errors=self.per_view_errors,
            views_used=list(self.views_used),
            views_skipped=list(self.views_skipped),
            pattern=list(self.pattern),
            square_mm=float(self.square_mm),
            alpha=float(self.alpha),
        )
        return out

    def save(self, path: str | Path) -> None:
        """Write the calibration as YAML, atomically."""
        write_yaml(path, self.to_dict())

    @classmethod
    def load(cls, path: str | Path) -> StereoCalibration:
        """Read and validate a calibration YAML written by :meth:`save` / ``litchi calibrate``.

        Raises:
            CalibrationError: missing file, not YAML, wrong format tag, a missing key, a matrix of the
                wrong shape or with non-numbers, or geometry that cannot rectify a horizontal pair.
        """
        try:
            data = read_yaml(path)
        except DataError as exc:
            raise CalibrationError(f"cannot read calibration: {exc}") from None
        return cls.from_dict(data, where=str(path))

    @classmethod
    def from_dict(cls, data: Any, where: str = "<dict>") -> StereoCalibration:
        """Build from the :meth:`to_dict` form; see :meth:`load` for the errors."""
        if not isinstance(data, dict):
            raise CalibrationError(f"{where}: not a calibration file (expected a mapping of K1, D1, ..., Q)")
        if data.get("format") != CALIBRATION_FORMAT:
            raise CalibrationError(
                f"{where}: not a litchi calibration (format {data.get('format')!r}, expected {CALIBRATION_FORMAT!r})"
            )
        missing = [k for k in (*_MATRICES, "image_size") if k not in data]
        if missing:
            raise CalibrationError(f"{where}: calibration lacks {', '.join(missing)}; re-run litchi calibrate")
        kwargs: dict[str, Any] = {}
        for name, shape in _MATRICES.items():
            try:
                value = np.asarray(data[name], dtype=np.float64)
            except (TypeError, ValueError):
                raise CalibrationError(f"{where}: calibration field {name} is not a numeric matrix") from None
            if value.shape != shape:
                raise CalibrationError(f"{where}: calibration field {name} must have shape {shape}, got {value.shape}")
            kwargs[name] = value
        size = data["image_size"]
        if not (
            isinstance(size, list)
            and len(size) == 2
            and all(isinstance(v, int) and not isinstance(v, bool) and v > 0 for v in size)
        ):
            raise CalibrationError(f"{where}: image_size must be [width, height] positive integers, got {size!r}")
        for key, read in _RECORD_FIELDS.items():
            if key in data:
                try:
                    kwargs[key] = read(data[key])
                except (TypeError, ValueError):
                    raise CalibrationError(f"{where}: calibration field {key} is malformed ({data[key]!r})") from None
        try:
            return cls(image_size=(size[0], size[1]), **kwargs)
        except CalibrationError as exc:
            raise CalibrationError(f"{where}: {exc}") from None


#: The record's fields beside the matrices, and how each is read.
_RECORD_FIELDS: dict[str, Any] = {
    **dict.fromkeys(("rms_left", "rms_right", "rms_stereo", "square_mm", "alpha"), float),
    **dict.fromkeys(("per_view_errors", "views_used", "views_skipped"), list),
    "pattern": lambda v: tuple(int(c) for c in v),
}


def rectification_q(P1: np.ndarray, P2: np.ndarray) -> np.ndarray:
    """The disparity-to-depth matrix of a horizontally rectified pair, as ``cv2.stereoRectify`` builds it.

    With ``f = P1[0,0]``, ``Tx = P2[0,3] / f`` (negative: mm) and principal points ``cx1, cx2, cy``:
    ``Q = [[1,0,0,-cx1], [0,1,0,-cy], [0,0,0,f], [0,0,-1/Tx,(cx1-cx2)/Tx]]``.

    Args:
        P1, P2: (3, 4) rectified projection matrices.

    Returns:
        (4, 4) float64 Q.
    """
    f, cx1, cy = P1[0, 0], P1[0, 2], P1[1, 2]
    tx = P2[0, 3] / P2[0, 0]
    if tx == 0:
        raise CalibrationError("calibration P2[0,3] is 0: the two cameras coincide, no depth can be measured")
    return np.array(
        [
            [1.0, 0.0, 0.0, -cx1],
            [0.0, 1.0, 0.0, -cy],
            [0.0, 0.0, 0.0, f],
            [0.0, 0.0, -1.0 / tx, (cx1 - P2[0, 2]) / tx],
        ]
    )


def calibration_from_rig(
    K1: np.ndarray,
    D1: np.ndarray,
    K2: np.ndarray,
    D2: np.ndarray,
    R: np.ndarray,
    T: np.ndarray,
    image_size: tuple[int, int],
    alpha: float = 0.0,
) -> StereoCalibration:
    """A rectified :class:`StereoCalibration` from known intrinsics and extrinsics (no boards).

    For a rig whose parameters are known exactly (the synthetic renderer's ``calibration_true.yaml``)
    or come from another tool. E and F follow from R, T and the intrinsics; rectification is the same
    ``cv2.stereoRectify`` call as :func:`calibrate_stereo`'s. RMS errors are NaN (nothing was fitted).
    """
    k1, k2 = np.asarray(K1, np.float64).reshape(3, 3), np.asarray(K2, np.float64).reshape(3, 3)
    d1, d2 = (np.pad(np.asarray(d, np.float64).ravel()[:5], (0, max(0, 5 - np.size(d)))) for d in (D1, D2))
    r, t = np.asarray(R, np.float64).reshape(3, 3), np.asarray(T, np.float64).reshape(3)
    size = (int(image_size[0]), int(image_size[1]))
    for name, value in (("K1", k1), ("D1", d1), ("K2", k2), ("D2", d2), ("R", r), ("T", t)):
        if not np.isfinite(value).all():
            raise CalibrationError(f"the rig's {name} holds NaN or infinite values: {value.ravel().tolist()}")
    if not np.linalg.norm(t) > 0:
        raise CalibrationError("the rig's T (the right camera's position) is zero: the cameras coincide, no depth")
    tx = np.array([[0.0, -t[2], t[1]], [t[2], 0.0, -t[0]], [-t[1], t[0], 0.0]])
    e = tx @ r
    f = np.linalg.inv(k2).T @ e @ np.linalg.inv(k1)
    r1, r2, p1, p2, _, _, _ = cv2.stereoRectify(
        k1, d1, k2, d2, size, r, t.reshape(3, 1), flags=cv2.CALIB_ZERO_DISPARITY, alpha=float(alpha)
    )
    return StereoCalibration(
        K1=k1,
        D1=d1,
        K2=k2,
        D2=d2,
        R=r,
        T=t,
        E=e,
        F=f / f[2, 2] if abs(f[2, 2]) > 1e-12 else f,
        R1=r1,
        R2=r2,
        P1=p1,
        P2=p2,
        Q=rectification_q(p1, p2),
        image_size=size,
        alpha=float(alpha),
    )
