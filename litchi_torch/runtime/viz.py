"""Overlay pictures for ``detect`` and ``locate`` (OpenCV drawing on RGB images, torch-free)."""

from __future__ import annotations

import cv2
import numpy as np

from litchi_torch.io import is_own_png
from litchi_torch.outputs import OutputKind
from litchi_torch.recognition.circles import Circle
from litchi_torch.runtime.recognizer import Recognition

#: An overlay picture, recognised by the mark :func:`~litchi_torch.io.write_image` puts in a PNG.
OVERLAY_KIND = OutputKind("a picture that litchi drew", is_own_png)

__all__ = ["OVERLAY_KIND", "CLASSIFIER_COLOURS", "CATEGORY_COLOURS", "draw_recognition", "draw_legend", "side_by_side"]

#: RGB colours of each classifier's circles.
CLASSIFIER_COLOURS = {
    "bayes": (255, 220, 0),
    "knn": (0, 200, 255),
    "bp": (255, 0, 255),
    "svm": (0, 255, 120),
    "learned": (255, 255, 255),
    "judge": (255, 255, 255),
    "detector": (255, 255, 255),
}
#: RGB colours of the cluster categories A (single), B (two), C (multiple).
CATEGORY_COLOURS = {"A": (0, 128, 255), "B": (255, 140, 0), "C": (230, 0, 0)}
LABEL_COLOUR = (255, 255, 255)


def _pt(x: float, y: float) -> tuple[int, int]:
    return int(round(x)), int(round(y))


def draw_legend(canvas: np.ndarray, entries: list[tuple[str, tuple[int, int, int]]]) -> np.ndarray:
    """Draw a legend box in the top-left corner (in place); returns ``canvas``."""
    scale = max(0.4, canvas.shape[1] / 1600)
    line = int(22 * scale / 0.5)
    width = int(max(len(t) for t, _ in entries) * 11 * scale / 0.5) + 40
    cv2.rectangle(canvas, (4, 4), (4 + width, 10 + line * len(entries)), (0, 0, 0), -1)
    for i, (text, colour) in enumerate(entries):
        y = 6 + line * (i + 1) - line // 4
        cv2.rectangle(canvas, (10, y - line // 2), (24, y), colour, -1)
        cv2.putText(canvas, text, (32, y), cv2.FONT_HERSHEY_SIMPLEX, scale, (255, 255, 255), 1, cv2.LINE_AA)
    return canvas


def draw_recognition(image: np.ndarray, rec: Recognition) -> np.ndarray:
    """Each classifier's circles (thin, its colour), the fused fruit labels (white boxes) and the
    clusters (thick boxes coloured by category, with the category letter), plus a legend."""
    out = image.copy()
    thick = max(2, image.shape[1] // 320)

    def outline(c: Circle, colour: tuple[int, int, int]) -> None:
        # A circle at the working size is an ellipse in an image whose fruit aspect is not 1.
        axes = (max(1, int(round(c.r))), max(1, int(round(c.r * rec.fruit_aspect))))
        cv2.ellipse(out, _pt(c.x, c.y), axes, 0, 0, 360, colour, 1, cv2.LINE_AA)

    for name, circles in rec.per_classifier.items():
        for c in circles:
            outline(c, CLASSIFIER_COLOURS.get(name, (200, 200, 200)))
    for c in rec.fruit:
        if not rec.per_classifier:
            outline(c, CLASSIFIER_COLOURS[rec.fusion])
        x1, y1, x2, y2 = c.box
        cv2.rectangle(out, _pt(x1, y1), _pt(x2, y2), LABEL_COLOUR, 1)
    for k, cl in enumerate(rec.clusters):
        colour = CATEGORY_COLOURS[cl.category]
        x1, y1, x2, y2 = cl.box
        cv2.rectangle(out, _pt(x1, y1), _pt(x2, y2), colour, thick)
        cv2.putText(
            out,
            f"{cl.category}{k}",
            _pt(x1, max(12.0, y1 - 4)),
            cv2.FONT_HERSHEY_SIMPLEX,
            0.5 * thick / 2,
            colour,
            thick // 2 + 1,
            cv2.LINE_AA,
        )
    entries = [(f"{n} circles", CLASSIFIER_COLOURS[n]) for n in rec.per_classifier] or [
        (f"{rec.fusion} fusion circles", CLASSIFIER_COLOURS[rec.fusion])
    ]
    entries += [("fruit label", LABEL_COLOUR)]
    entries += [
        (f"cluster {k} ({d})", CATEGORY_COLOURS[k]) for k, d in (("A", "single"), ("B", "two"), ("C", "multiple"))
    ]
    return draw_legend(out, entries)


def side_by_side(left: np.ndarray, right: np.ndarray) -> np.ndarray:
    """Two views of one height next to each other (the right one resized if needed)."""
    if right.shape[0] != left.shape[0]:
        right = cv2.resize(right, (round(right.shape[1] * left.shape[0] / right.shape[0]), left.shape[0]))
    return np.concatenate([left, right], axis=1)


def draw_location(loc) -> np.ndarray:
    """Both rectified views side by side, clusters boxed by category, each matched pair linked by a
    line and labelled with its depth (mm); unmatched clusters say why in a short tag."""
    left, right = loc.rectified
    canvas = side_by_side(draw_recognition(left, loc.recognition), right.copy())
    offset = left.shape[1]
    for k, (cl, m) in enumerate(zip(loc.recognition.clusters, loc.matches)):
        colour = CATEGORY_COLOURS[cl.category]
        x1, y1, x2, y2 = cl.box
        if m.right_box is not None and m.xyz_mm is not None:
            a1, b1, a2, b2 = m.right_box
            cv2.rectangle(canvas, _pt(a1 + offset, b1), _pt(a2 + offset, b2), colour, 2)
            cv2.line(
                canvas,
                _pt((x1 + x2) / 2, (y1 + y2) / 2),
                _pt((a1 + a2) / 2 + offset, (b1 + b2) / 2),
                colour,
                1,
                cv2.LINE_AA,
            )
            text = f"{m.xyz_mm[2]:.0f} mm"
        else:
            text = m.status
        cv2.putText(canvas, text, _pt(x2 + 3, y2), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (255, 255, 255), 1, cv2.LINE_AA)
    return canvas
