"""The whole pipeline on a stereo pair: rectify, resize, recognise, match, triangulate (sections 2.2-2.5).

::

    left, right (raw) --cv2.remap--> rectified --resize to the working size--> recognise (left, ONNX)
        --> cluster boxes --NCC along the rows of the right view (both views blurred), within the
        disparities the fruit's pixel size allows; fruit by fruit when the box finds no match-->
        disparity --Q--> X, Y, Z (mm)

Everything here runs without torch: recognition is the exported graph in onnxruntime; matching
scores with ``cv2.matchTemplate`` (``TM_CCOEFF_NORMED``), which the NCC convolution of
:mod:`litchi_torch.nn.ncc` equals to 1e-6; rectification is OpenCV's ``remap`` with the
calibration's maps, which the kornia :class:`~litchi_torch.nn.rectify.Rectifier` equals to 2e-5.

Depth of a cluster: the NCC of a cluster box aligns the fruit's outlines against the background
more than their front surfaces, and the limb of a sphere lies at the depth of its centre, so the
matched disparity is that of the fruit centres and ``xyz_mm`` is taken as the cluster's centre
without a correction.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from litchi_torch.errors import CalibrationError, DataError, InputError
from litchi_torch.io import check_rgb_uint8, read_yaml
from litchi_torch.runtime.recognizer import Recognition, Recognizer
from litchi_torch.stereo.calibration import CALIBRATION_FORMAT, StereoCalibration, calibration_from_rig

__all__ = ["StereoLocation", "StereoLocator", "load_calibration", "location_to_dict"]


def load_calibration(path: str | Path) -> StereoCalibration:
    """A calibration from ``litchi calibrate`` or a known rig (``K1 D1 K2 D2 R T image_size``, as the
    synthetic renderer's ``calibration_true.yaml``).

    Raises:
        CalibrationError: the file is missing, not YAML, or holds neither form.
    """
    try:
        data = read_yaml(path)
    except DataError as exc:  # with file and line
        raise CalibrationError(str(exc)) from None
    if isinstance(data, dict) and data.get("format") == CALIBRATION_FORMAT:
        return StereoCalibration.load(path)
    keys = ("K1", "D1", "K2", "D2", "R", "T", "image_size")
    if isinstance(data, dict) and all(k in data for k in keys):
        try:
            return calibration_from_rig(*(data[k] for k in keys))
        except (ValueError, TypeError, cv2.error) as exc:
            raise CalibrationError(f"{path}: malformed rig ({exc})") from None
    raise CalibrationError(f"{path} is not a calibration: run `litchi calibrate ... --out {path}` first")


@dataclass
class StereoLocation:
    """A located stereo pair. Boxes of ``recognition`` and ``matches`` are in the rectified left
    view at the working size; ``scale`` maps rectified input px to it."""

    recognition: Recognition
    matches: list  # list[MatchResult], one per cluster of recognition.clusters
    scale: float
    working_calibration: StereoCalibration
    timing_ms: dict[str, float] = field(default_factory=dict)
    rectified: tuple[np.ndarray, np.ndarray] | None = field(default=None, repr=False)


class StereoLocator:
    """Clusters with 3-D positions from raw stereo pairs.

    Args:
        recognizer: recognises the left view (its bundle, fusion, fruit size and overrides).
        calibration: the rig (:func:`load_calibration`).

    Example:
        ``StereoLocator.from_bundle("bundle", load_calibration("calib.yaml"), threads=1)``
    """

    def __init__(self, recognizer: Recognizer, calibration: StereoCalibration) -> None:
        self.recognizer = recognizer
        self.cfg = self.recognizer.cfg
        self.calibration = calibration
        lx, ly, rx, ry = calibration.rectification_maps()
        self._maps = ((lx, ly), (rx, ry))
        w, h = calibration.image_size
        ic = self.cfg.image
        self.scale = min(ic.working_width / w, ic.working_height / h)
        self.working_size = (round(w * self.scale), round(h * self.scale))
        self.working_calibration = calibration.for_size(*self.working_size)

    @classmethod
    def from_bundle(cls, bundle: str | Path, calibration: StereoCalibration, **options: Any) -> StereoLocator:
        """A locator with a new :class:`Recognizer` of ``bundle`` (``options`` as its keyword arguments)."""
        return cls(Recognizer(bundle, **options), calibration)

    def rectify(self, left: np.ndarray, right: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Rectified views at the working size (uint8 RGB)."""
        check_rgb_uint8(left, "left image"), check_rgb_uint8(right, "right image")
        if left.shape != right.shape:
            raise InputError(
                f"left and right images differ in size: "
                f"{left.shape[1]}x{left.shape[0]} vs {right.shape[1]}x{right.shape[0]} px"
            )
        self.calibration.check_image_size(left.shape[1], left.shape[0])
        out = []
        for image, (mx, my) in zip((left, right), self._maps):
            rect = cv2.remap(image, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)
            if rect.shape[1::-1] != self.working_size:
                rect = cv2.resize(rect, self.working_size, interpolation=cv2.INTER_AREA)
            out.append(rect)
        return out[0], out[1]

    def match(
        self,
        left: np.ndarray,
        right: np.ndarray,
        boxes: list[Any],
        fruit: list[list[tuple[float, float, float]]],
        labels: list[Any] | None = None,
    ) -> list[Any]:
        """Match and triangulate cluster boxes of the rectified working-size views (section 2.5).

        Args:
            left, right: rectified uint8 RGB views at the working size (:meth:`rectify`).
            boxes: the clusters' boxes (x1, y1, x2, y2) in ``left`` (px) that are matched.
            fruit: each cluster's fruit circles (x, y, r) in ``left`` (px), for the size prior
                (``stereo.matching.size_prior``) and the fruit-by-fruit second chance
                (``stereo.matching.fruit_fallback``).
            labels: the boxes each match is reported and triangulated for (default ``boxes``;
                :func:`~litchi_torch.stereo.matching.relabel`).

        Returns:
            One triangulated :class:`~litchi_torch.stereo.matching.MatchResult` per box.
        """
        from litchi_torch.stereo.channels import matching_views
        from litchi_torch.stereo.disparity_range import disparity_range_from_depth, disparity_range_from_size
        from litchi_torch.stereo.matching import match_by_fruit, match_clusters, relabel
        from litchi_torch.stereo.triangulate import triangulate_matches

        sc, work = self.cfg.stereo.matching, self.working_calibration
        d_range = disparity_range_from_depth(work.focal_px, work.baseline_mm, sc.min_depth_mm, sc.max_depth_mm)
        ml, mr = matching_views(left, right, sc, self.cfg.px(sc.blur_sigma_px))

        def prior(radii: list[float]) -> tuple[float, float]:
            return disparity_range_from_size(radii, work.baseline_mm, sc.fruit_diameter_range_mm, sc.radius_tolerance)

        ranges = [prior([c[2] for c in f]) for f in fruit] if sc.size_prior else None
        matches = match_clusters(ml, mr, boxes, self.cfg, d_range, box_ranges=ranges, box_fruit=fruit)
        if sc.fruit_fallback:
            matches = [
                m
                if m.matched or not f
                else match_by_fruit(
                    ml, mr, m, f, self.cfg, d_range, [prior([c[2]]) for c in f] if sc.size_prior else None
                )
                for m, f in zip(matches, fruit)
            ]
        if labels is not None:
            matches = [relabel(m, b) for m, b in zip(matches, labels)]
        return triangulate_matches(matches, work.Q)

    def locate(self, left: np.ndarray, right: np.ndarray, keep_images: bool = False) -> StereoLocation:
        """Recognise, match and triangulate the clusters of one raw stereo pair."""
        t0 = time.perf_counter()
        rl, rr = self.rectify(left, right)
        t1 = time.perf_counter()
        rec = self.recognizer.recognise(rl)
        t2 = time.perf_counter()
        fruit = [[(rec.fruit[k].x, rec.fruit[k].y, rec.fruit[k].r) for k in cl.members] for cl in rec.clusters]
        # Match what is seen of each cluster, report its label (see stereo.matching.relabel).
        matches = self.match(rl, rr, [cl.seen for cl in rec.clusters], fruit, [cl.box for cl in rec.clusters])
        t3 = time.perf_counter()
        timing = {"rectify": (t1 - t0) * 1e3, **rec.timing_ms, "match": (t3 - t2) * 1e3, "total": (t3 - t0) * 1e3}
        return StereoLocation(
            rec, matches, self.scale, self.working_calibration, timing, (rl, rr) if keep_images else None
        )


def location_to_dict(left: str | Path, right: str | Path, loc: StereoLocation) -> dict[str, Any]:
    """The ``pairs`` record of the results schema (see :mod:`litchi_torch.runtime.results`)."""
    from litchi_torch.runtime.results import recognition_to_dict

    image = recognition_to_dict(left, loc.recognition)
    image["frame"] = "rectified left view, resized by rectified_scale"
    s = loc.scale
    matches = []
    for k, m in enumerate(loc.matches):
        d = m.to_dict()
        matches.append(
            {
                "cluster": k,
                "status": m.status,
                "reason": m.reason,
                "box_left_rectified": [round(v / s, 2) for v in m.left_box],
                "box_right_rectified": None if m.right_box is None else [round(v / s, 2) for v in m.right_box],
                "disparity_px": None if m.disparity is None else round(m.disparity / s, 3),
                "ncc": None if m.ncc is None else round(m.ncc, 4),
                "xyz_mm": None if d["xyz_mm"] is None else [round(v, 1) for v in d["xyz_mm"]],
            }
        )
    return {
        "left_rectified": image,
        "right": str(right),
        "rectified_scale": round(s, 5),
        "matches": matches,
        "timing_ms": {k: round(v, 2) for k, v in loc.timing_ms.items()},
    }
