"""The learned fruit detector at run time (onnxruntime + numpy + OpenCV, no torch): its files in a
bundle, the image it is run on, and fruit boxes from its output maps.

A bundle's detector is ``detector.onnx`` (the network, any input size that divides by
:data:`MULTIPLE`) and its record ``detector.json`` (the threshold chosen when it was fitted, the
network's digest and what it was fitted on). It looks at the whole image once: no per-image guess
of the fruit size, since its feature pyramid sees fruit from about 10 to 200 px across.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from litchi_torch.errors import BundleError
from litchi_torch.io import atomic_write, read_json, write_json
from litchi_torch.recognition.circles import Circle
from litchi_torch.sessions import make_session

__all__ = [
    "DEFAULT_THRESHOLD",
    "DETECTOR_FILE",
    "DETECTOR_MODEL_FILE",
    "MULTIPLE",
    "SOURCE",
    "Detector",
    "decode_detections",
    "detector_input",
    "read_detector",
    "write_detector",
]

#: The detector's record in a bundle folder.
DETECTOR_FILE = "detector.json"
#: Its network, beside the record.
DETECTOR_MODEL_FILE = "detector.onnx"
#: The network's input sides divide by this (its coarsest stride).
MULTIPLE = 32
#: The threshold of a detector fitted without held-out images to choose it.
DEFAULT_THRESHOLD = 0.4
#: The source name of the detector's fruit (``Circle.sources``).
SOURCE = "detector"
#: Graph input and output names.
INPUT, OUTPUT = "rgb", "maps"


def detector_input(image: np.ndarray, max_side_px: int) -> tuple[np.ndarray, float]:
    """``uint8 (H, W, 3)`` RGB ``image`` as the network takes it, and the input px -> network px scale.

    An image whose longer side is over ``max_side_px`` is reduced to it (area interpolation); the
    result is padded with black at the bottom and right to sides that divide by :data:`MULTIPLE`,
    as the training images were. Returns ``float32 (1, 3, h, w)`` in [0, 1] and the scale.
    """
    h, w = image.shape[:2]
    scale = min(1.0, max_side_px / max(h, w))
    if scale < 1.0:
        image = cv2.resize(image, (max(1, round(w * scale)), max(1, round(h * scale))), interpolation=cv2.INTER_AREA)
    nh, nw = image.shape[:2]
    ph, pw = -(-nh // MULTIPLE) * MULTIPLE, -(-nw // MULTIPLE) * MULTIPLE
    x = np.zeros((1, 3, ph, pw), np.float32)
    x[0, :, :nh, :nw] = image.transpose(2, 0, 1) * np.float32(1.0 / 255.0)
    return x, scale


def decode_detections(
    out: np.ndarray, threshold: float, nms_iou: float = 0.5, max_fruit: int = 500
) -> tuple[np.ndarray, np.ndarray]:
    """Fruit boxes and scores from one image's detector output.

    A cell is a fruit when its centre probability is at least ``threshold`` and the largest of its
    3x3 neighbourhood; boxes that overlap a better one by more than ``nms_iou`` go (two peaks on
    one large fruit).

    Args:
        out: ``(5, h, w)`` float32: centre probability, width and height (px), centre x and y (px).
        threshold: the least centre probability of a fruit.
        nms_iou: the overlap above which the weaker of two boxes goes.
        max_fruit: the most fruit kept (the best).

    Returns:
        ``(boxes, scores)``: ``(N, 4)`` float64 ``(x1, y1, x2, y2)`` px, best first, and ``(N,)``.
    """
    heat = np.ascontiguousarray(out[0], np.float32)
    peaks = (heat >= threshold) & (heat >= cv2.dilate(heat, np.ones((3, 3), np.uint8)))
    i, j = np.nonzero(peaks)
    scores = heat[i, j].astype(np.float64)
    order = np.argsort(-scores, kind="stable")[:max_fruit]
    i, j, scores = i[order], j[order], scores[order]
    w, h, cx, cy = (out[k, i, j].astype(np.float64) for k in (1, 2, 3, 4))
    boxes = np.column_stack([cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2]).reshape(-1, 4)
    if len(boxes) == 0:
        return boxes, scores
    xywh = np.column_stack([boxes[:, :2], w, h]).tolist()
    keep = np.asarray(cv2.dnn.NMSBoxes(xywh, scores.tolist(), float(threshold), float(nms_iou)), int).reshape(-1)
    keep = np.sort(keep)  # NMSBoxes returns them best first already; keep the score order
    return boxes[keep], scores[keep]


@dataclass
class Detector:
    """A bundle's fruit detector.

    Attributes:
        model: the ONNX network (bytes), input ``rgb (1, 3, h, w)`` in [0, 1], output ``maps
            (1, 5, h/8, w/8)``: centre probability, width and height (px), centre x and y (px).
        threshold: the least centre probability of a fruit (chosen when fitted).
        info: what it was fitted on and how (the record's other fields, for reports).
        threads: onnxruntime intra-op threads.
    """

    model: bytes
    threshold: float
    info: dict[str, Any] = field(default_factory=dict)
    threads: int = 1

    def __post_init__(self) -> None:
        self.session = make_session(self.model, self.threads, inputs=(INPUT,), outputs=(OUTPUT,))

    def maps(self, image: np.ndarray, max_side_px: int) -> tuple[np.ndarray, float]:
        """The network's ``(5, h/8, w/8)`` output on ``uint8 (H, W, 3)`` RGB ``image``, in network px,
        and the input px -> network px scale (:func:`detector_input`)."""
        x, scale = detector_input(image, max_side_px)
        return self.session.run(None, {INPUT: x})[0][0], scale

    def detect(self, image: np.ndarray, max_side_px: int, nms_iou: float, max_fruit: int) -> list[Circle]:
        """Fruit in ``uint8 (H, W, 3)`` RGB ``image``, best first, in its px: each a circle of the
        box's mean half-side with the box as its label (``extent``) and its probability as ``score``."""
        out, scale = self.maps(image, max_side_px)
        boxes, scores = decode_detections(out, self.threshold, nms_iou, max_fruit)
        boxes = boxes / scale
        return [
            Circle(
                x=float((x1 + x2) / 2),
                y=float((y1 + y2) / 2),
                r=float((x2 - x1 + y2 - y1) / 4),
                score=float(p),
                sources=frozenset({SOURCE}),
                extent=(float(x1), float(y1), float(x2), float(y2)),
            )
            for (x1, y1, x2, y2), p in zip(boxes, scores, strict=True)
        ]


def read_detector(bundle: str | Path, threads: int = 1) -> Detector | None:
    """The bundle's detector, or ``None`` when it has none.

    Raises:
        BundleError: the record or its network is missing, unreadable, or not the network the record names.
    """
    record_path = Path(bundle) / DETECTOR_FILE
    if not record_path.is_file():
        return None
    record = read_json(record_path)
    model_path = Path(bundle) / DETECTOR_MODEL_FILE
    if not isinstance(record, dict) or not isinstance(record.get("threshold"), (int, float)):
        raise BundleError(
            f"{record_path}: not a detector record (no threshold); fit it again with `litchi fit-detector`"
        )
    if not 0 < record["threshold"] < 1:
        raise BundleError(f"{record_path}: threshold must be in (0, 1), got {record['threshold']}")
    try:
        model = model_path.read_bytes()
    except OSError as exc:
        raise BundleError(f"{model_path}: cannot read the detector's network ({exc.strerror}); fit it again") from exc
    if hashlib.sha256(model).hexdigest() != record.get("sha256"):
        raise BundleError(
            f"{model_path}: not the network {record_path.name} names (its digest differs); fit the detector again"
        )
    info = {k: v for k, v in record.items() if k not in ("threshold", "sha256")}
    return Detector(model, float(record["threshold"]), info, threads)


def write_detector(bundle: str | Path, model: bytes, threshold: float, info: dict[str, Any]) -> Path:
    """Write a detector into ``bundle`` (its network first, then the record that names its digest,
    so that a bundle never holds a record of another network). Returns the record's path."""
    with atomic_write(Path(bundle) / DETECTOR_MODEL_FILE, "wb") as fh:
        fh.write(model)
    path = Path(bundle) / DETECTOR_FILE
    write_json(path, {"threshold": float(threshold), "sha256": hashlib.sha256(model).hexdigest(), **info})
    return path
