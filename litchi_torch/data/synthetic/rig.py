"""The paper's stereo rig as an exact camera model (section 2.1), at any image size with the sensor's aspect.

Two parallel colour CCD cameras, 1280x960 pixels of 3.75 um behind 6 mm lenses, 200 mm apart: the
focal length is 6 mm / 3.75 um = 1600 px at 1280x960 (800 px at 640x480). All constants, the
optional rotation of the right camera and the lens distortion (the same for both cameras) come from
:class:`~litchi_torch.config.SyntheticConfig`: only the renderer reads the rig's constants.

Conventions (OpenCV, as ``cv2.stereoCalibrate`` returns them): the world is the left camera frame
(x right, y down, z forward, mm); a point ``X`` is ``R @ X + T`` in the right camera frame, so the right
camera centre is ``-R.T @ T`` = (baseline, 0, 0) in the left frame. Pixel (0, 0) is the centre of the
top-left pixel, so the principal point of an ideal camera is ((w - 1) / 2, (h - 1) / 2). Distortion
``D = (k1, k2, p1, p2, k3)``.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field

import cv2
import numpy as np

from litchi_torch.config import Config
from litchi_torch.errors import InputError

__all__ = ["StereoRig", "make_rig", "check_size", "VIEWS"]

VIEWS = ("left", "right")
#: Axis (left camera frame) of the optional right-camera rotation: mostly about y (toe-in) with some
#: roll and pitch, so that rectification has to correct all three.
_ROTATION_AXIS = np.array([0.25, 1.0, 0.4]) / np.linalg.norm([0.25, 1.0, 0.4])


def check_size(cfg: Config, size: tuple[int, int]) -> tuple[int, int]:
    """Validate an image size ``(width, height)``: the sensor's aspect ratio, 64 px to twice the sensor.

    Raises:
        InputError: the size is not two positive integers with the sensor's aspect ratio.
    """
    st = cfg.synthetic
    try:
        w, h = (int(v) for v in size)
    except (TypeError, ValueError):
        raise InputError(f"image size must be (width, height), got {size!r}") from None
    if (w, h) != tuple(size) or w * st.sensor_height != h * st.sensor_width or not 64 <= w <= 2 * st.sensor_width:
        raise InputError(
            f"unsupported image size {size[0]}x{size[1]}: use the sensor's aspect "
            f"{st.sensor_width}:{st.sensor_height}, e.g. 640x480 or 1280x960"
        )
    return w, h


@dataclass(frozen=True, eq=False)
class StereoRig:
    """A calibrated stereo pair: intrinsics, distortion and extrinsics at one image size.

    Attributes:
        size: ``(width, height)`` of both images (px).
        K: ``{"left": (3,3), "right": (3,3)}`` camera matrices (px).
        D: ``{"left": (5,), "right": (5,)}`` distortion ``(k1, k2, p1, p2, k3)``.
        R: ``(3, 3)`` rotation left -> right camera frame.
        T: ``(3,)`` translation left -> right camera frame (mm).
    """

    size: tuple[int, int]
    K: dict[str, np.ndarray]
    D: dict[str, np.ndarray]
    R: np.ndarray
    T: np.ndarray
    _cache: dict = field(default_factory=dict, repr=False)

    @property
    def focal_px(self) -> float:
        """Focal length of the left camera (px)."""
        return float(self.K["left"][0, 0])

    @property
    def baseline_mm(self) -> float:
        return float(np.linalg.norm(self.T))

    @property
    def ideal(self) -> bool:
        """True when the rig is already rectified: no rotation, no distortion (then d = f * B / Z exactly)."""
        return bool(np.allclose(self.R, np.eye(3)) and not any(self.D[v].any() for v in VIEWS))

    def centre(self, view: str) -> np.ndarray:
        """Camera centre in the left frame (mm), ``(3,)``."""
        return np.zeros(3) if view == "left" else -self.R.T @ self.T

    def to_camera(self, points: np.ndarray, view: str) -> np.ndarray:
        """Left-frame points ``(N, 3)`` (mm) -> that camera's frame ``(N, 3)``."""
        points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        return points if view == "left" else points @ self.R.T + self.T

    def project(self, points: np.ndarray, view: str) -> np.ndarray:
        """Project left-frame points ``(N, 3)`` (mm, in front of the camera) to pixels ``(N, 2)``, with distortion.

        This is ``cv2.projectPoints`` with the view's K, D and pose; it is the definition of every
        projected coordinate in the ground truth.
        """
        pts = self.to_camera(points, view)
        if not len(pts):
            return np.zeros((0, 2))
        uv, _ = cv2.projectPoints(pts, np.zeros(3), np.zeros(3), self.K[view], self.D[view])
        return uv.reshape(-1, 2)

    def rays(self, view: str) -> tuple[np.ndarray, np.ndarray]:
        """The ray through every pixel centre: origin ``(3,)`` and unit directions ``(H, W, 3)`` in the left frame.

        Distorted pixels are undistorted iteratively (to 1e-9 in normalised coordinates), so the
        renderer's rays and :meth:`project` agree to far below a pixel. Cached per view.
        """
        key = ("rays", view)
        if key not in self._cache:
            self._cache[key] = self._make_rays(view)
        return self._cache[key]

    def _make_rays(self, view: str) -> tuple[np.ndarray, np.ndarray]:
        w, h = self.size
        xs, ys = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
        pix = np.stack([xs, ys], -1).reshape(-1, 1, 2)
        if self.D[view].any():
            crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-9)
            xy = cv2.undistortPoints(pix, self.K[view], self.D[view], None, None, None, crit).reshape(h, w, 2)
        else:
            k = self.K[view]
            xy = np.stack([(xs - k[0, 2]) / k[0, 0], (ys - k[1, 2]) / k[1, 1]], -1)
        d = np.concatenate([xy, np.ones((h, w, 1))], -1)
        d /= np.linalg.norm(d, axis=-1, keepdims=True)
        if view == "right":
            d = d @ self.R  # rows: R.T @ d, camera -> left frame
        return self.centre(view), d

    def distortion_margin(self, view: str) -> float:
        """Largest shift (px) between a pixel and its pinhole (undistorted) position inside the image."""
        key = ("margin", view)
        if key not in self._cache:
            margin = 0.0
            if self.D[view].any():
                _, d = self.rays(view)
                cam = d if view == "left" else d @ self.R.T
                k = self.K[view]
                u = k[0, 0] * cam[..., 0] / cam[..., 2] + k[0, 2]
                v = k[1, 1] * cam[..., 1] / cam[..., 2] + k[1, 2]
                w, h = self.size
                xs, ys = np.meshgrid(np.arange(w), np.arange(h))
                margin = float(np.max(np.hypot(u - xs, v - ys)))
            self._cache[key] = margin
        return self._cache[key]

    def sphere_boxes(self, centres: np.ndarray, radii: np.ndarray, view: str) -> np.ndarray:
        """Conservative integer pixel boxes of spheres (for culling): ``(N, 4)`` ``(x0, y0, x1, y1)``, end-exclusive.

        Boxes are clipped to the image; an empty box has ``x1 <= x0`` or ``y1 <= y0``.
        """
        c = self.to_camera(centres, view)
        r = np.asarray(radii, dtype=np.float64)
        zn = np.maximum(c[:, 2] - r, 1e-3)
        zf = c[:, 2] + r
        k = self.K[view]
        lo = np.stack([np.minimum((c[:, i] - r) / zn, (c[:, i] - r) / zf) for i in (0, 1)], -1)
        hi = np.stack([np.maximum((c[:, i] + r) / zn, (c[:, i] + r) / zf) for i in (0, 1)], -1)
        m = self.distortion_margin(view) + 1.0
        f = np.array([k[0, 0], k[1, 1]])
        p = np.array([k[0, 2], k[1, 2]])
        lo_px, hi_px = lo * f + p - m, hi * f + p + m
        w, h = self.size
        boxes = np.concatenate([np.floor(lo_px), np.ceil(hi_px) + 1], -1)
        boxes = np.clip(boxes, 0, [w, h, w, h]).astype(np.int64)
        boxes[c[:, 2] + r <= 1.0] = 0  # wholly behind the camera
        return boxes

    def hull_boxes(self, hulls: np.ndarray, view: str) -> np.ndarray:
        """Conservative integer pixel boxes of primitives given by points ``(P, K, 3)`` whose convex hull holds
        each one: ``(P, 4)`` ``(x0, y0, x1, y1)``, end-exclusive, clipped to the image (empty: ``x1 <= x0``)."""
        p = self.to_camera(hulls.reshape(-1, 3), view).reshape(hulls.shape)
        z = p[..., 2]
        behind = (z <= 1.0).any(1)
        xy = p[..., :2] / np.maximum(z, 1.0)[..., None]
        k = self.K[view]
        f = np.array([k[0, 0], k[1, 1]])
        c = np.array([k[0, 2], k[1, 2]])
        m = self.distortion_margin(view) + 1.0
        lo = xy.min(1) * f + c - m
        hi = xy.max(1) * f + c + m
        w, h = self.size
        boxes = np.concatenate([np.floor(lo), np.ceil(hi) + 1], -1)
        boxes[behind] = [0, 0, w, h]  # straddles the camera plane: test every pixel
        boxes[(z <= 1.0).all(1)] = 0
        return np.clip(boxes, 0, [w, h, w, h]).astype(np.int64)

    def disparity(self, points: np.ndarray) -> np.ndarray:
        """``x_left - x_right`` (px) of left-frame points ``(N, 3)`` (equals f * B / Z for an ideal rig)."""
        return self.project(points, "left")[:, 0] - self.project(points, "right")[:, 0]

    def to_dict(self) -> dict:
        """The true calibration in the layout of ``calibration_true.yaml`` (K1 D1 K2 D2 R T image_size)."""
        return {
            "image_size": list(self.size),
            "K1": self.K["left"].tolist(),
            "D1": self.D["left"].tolist(),
            "K2": self.K["right"].tolist(),
            "D2": self.D["right"].tolist(),
            "R": self.R.tolist(),
            "T": self.T.tolist(),
            "baseline_mm": self.baseline_mm,
            "focal_px": self.focal_px,
        }

    @classmethod
    def from_dict(cls, data: dict) -> StereoRig:
        """Inverse of :meth:`to_dict`."""
        try:
            return cls(
                size=tuple(int(v) for v in data["image_size"]),
                K={"left": np.array(data["K1"], float), "right": np.array(data["K2"], float)},
                D={"left": np.array(data["D1"], float), "right": np.array(data["D2"], float)},
                R=np.array(data["R"], float),
                T=np.array(data["T"], float).reshape(3),
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise InputError(f"not a stereo calibration (K1 D1 K2 D2 R T image_size): {exc}") from None


@functools.lru_cache(maxsize=16)
def _cached_rig(
    size: tuple[int, int], f_sensor: float, sensor_width: int, baseline: float, k1: float, p1: float, rot_deg: float
) -> StereoRig:
    w, h = size
    f = f_sensor * w / sensor_width
    k = np.array([[f, 0.0, (w - 1) / 2.0], [0.0, f, (h - 1) / 2.0], [0.0, 0.0, 1.0]])
    d = np.array([k1, 0.0, p1, 0.0, 0.0])
    rot, _ = cv2.Rodrigues(_ROTATION_AXIS * math.radians(rot_deg))
    t = -rot @ np.array([baseline, 0.0, 0.0])
    return StereoRig(size=(w, h), K={"left": k, "right": k.copy()}, D={"left": d, "right": d.copy()}, R=rot, T=t)


def make_rig(cfg: Config, size: tuple[int, int]) -> StereoRig:
    """The configured rig at image size ``(width, height)`` (cached: the ray maps are reused).

    Raises:
        InputError: the size does not have the sensor's aspect ratio (see :func:`check_size`).
    """
    sy = cfg.synthetic
    f_sensor = sy.focal_length_mm / (sy.pixel_size_um * 1e-3)
    return _cached_rig(
        check_size(cfg, size),
        f_sensor,
        sy.sensor_width,
        sy.baseline_mm,
        sy.distortion_k1,
        sy.distortion_p1,
        sy.camera_rotation_deg,
    )
