"""The working image and its coordinates: how an input image is resized for recognition, and how
circles, boxes and clusters found there map back to the input's pixels.

Scale. The paper works where a fruit is about 40 px across (section 2.3) and every pixel constant
(window, dilation, radii, merge and cluster distances) is given there. Rather than rebuilding the
graph for another fruit size, the image is resized so that the expected fruit diameter becomes the
bundle's window: ``scale = fit(working size) * window / fruit_diameter_px``. All constants then hold
as in the paper, and results are mapped back to the pixels of the image the user passed in.

Aspect. Where fruit are stretched in the image (``image.fruit_aspect`` = height / width, or its
estimate, :mod:`~litchi_torch.recognition.aspect`), the height is resized by ``scale / aspect``
instead, so that the fruit are round at the working size; the labels map back as rectangles.

Pixel centres sit at integer coordinates in both images: ``x_in + 0.5 = (x_work + 0.5) / scale``.
"""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np

from litchi_torch.config import Config
from litchi_torch.errors import InputError
from litchi_torch.io import check_rgb_uint8
from litchi_torch.recognition import Circle, Cluster

__all__ = [
    "MIN_FRUIT_PX",
    "aspect_limits",
    "box_to_input",
    "check_fruit_fits",
    "circle_to_input",
    "cluster_to_input",
    "fit_factor",
    "px_to_input",
    "rescale_circles",
    "working_config",
    "working_image",
    "working_scale",
]

#: The smallest expected fruit (px across its narrower side, in the input image) an image is
#: recognised at: a smaller one is enlarged over ten times to the window, where the circles come
#: from noise and compression blocks, not fruit (8x12 px of noise gave several "fruit").
MIN_FRUIT_PX = 4.0

Box = tuple[float, float, float, float]


def fit_factor(width: int, height: int, cfg: Config) -> float:
    """The factor that fits a ``width x height`` px image, unstretched by ``image.fruit_aspect``,
    into the working size (``image.working_width x working_height``)."""
    ic = cfg.image
    return min(ic.working_width / width, ic.working_height * ic.fruit_aspect / height)


def working_scale(width: int, height: int, cfg: Config) -> tuple[float, float]:
    """Resize factors ``(x, y)`` from a ``width x height`` px input image to the graph's input (see
    the module docstring); ``y = x / image.fruit_aspect``."""
    ic = cfg.image
    sx = fit_factor(width, height, cfg) * cfg.features.window / ic.fruit_diameter_px
    return sx, sx / ic.fruit_aspect


def working_config(cfg: Config) -> Config:
    """``cfg`` at the working size, where a fruit is ``features.window`` px across: the
    configuration post-processing reads (its pixel constants scale with that diameter)."""
    return cfg.with_fruit_diameter(float(cfg.features.window))


def aspect_limits(width: int, height: int, cfg: Config) -> tuple[float, float]:
    """The fruit aspects, within [1/4, 4], at which the working image of a ``width x height`` px
    image stays at least one window high and wide (a tall aspect shrinks the height, a flat one
    the width)."""
    ic = cfg.image
    # From working_scale: height h * window / d * min(W_w / (w a), H_w / h) >= window and
    # width w * window / d * min(W_w / w, H_w a / h) >= window.
    d = ic.fruit_diameter_px
    return max(0.25, d * height / (width * ic.working_height)), min(4.0, height * ic.working_width / (d * width))


def check_fruit_fits(image: np.ndarray, cfg: Config) -> None:
    """Refuse an image in which a fruit of ``cfg``'s size would be under :data:`MIN_FRUIT_PX`.

    Raises:
        InputError: it would be.
    """
    h, w = image.shape[:2]
    fw, fh = (cfg.features.window / s for s in working_scale(w, h, cfg))
    if min(fw, fh) < MIN_FRUIT_PX:
        raise InputError(
            f"image of {w}x{h} px is too small: a fruit of the expected size would be {fw:.1f}x{fh:.1f} px in it, "
            f"under the {MIN_FRUIT_PX:g} px the recogniser needs; pass a larger image, or a larger --fruit-diameter "
            "if its fruit are larger"
        )


def working_image(image: np.ndarray, cfg: Config) -> tuple[np.ndarray, tuple[float, float]]:
    """``uint8 (H, W, 3)`` RGB ``image`` resized so that a fruit of ``cfg.image.fruit_diameter_px``
    is ``features.window`` px across and round: ``uint8 (h, w, 3)``, and the scales ``(x, y)``
    (:func:`working_scale`); area averaging where it shrinks, bilinear where it grows.

    Raises:
        InputError: ``image`` is not ``uint8 (H, W, 3)``, or the working image would be smaller
            than the window.
    """
    image = check_rgb_uint8(image)
    h, w = image.shape[:2]
    sx, sy = working_scale(w, h, cfg)
    size = (max(1, round(w * sx)), max(1, round(h * sy)))
    window = cfg.features.window
    if min(size) < window:
        raise InputError(
            f"image of {w}x{h} px becomes {size[0]}x{size[1]} px at the working scale, smaller than the "
            f"{window}x{window} px window: pass a smaller --fruit-diameter, a fruit aspect nearer 1 or a larger image"
        )
    interp = cv2.INTER_AREA if sx * sy < 1 else cv2.INTER_LINEAR
    work = cv2.resize(image, size, interpolation=interp) if size != (w, h) else image
    return work, (sx, sy)


def px_to_input(v: float | np.ndarray, scale: float) -> float | np.ndarray:
    """A working-px coordinate (or an array of them) in input px, for input px -> working px ``scale``."""
    return (v + 0.5) / scale - 0.5


def box_to_input(box: Box, sx: float, sy: float) -> Box:
    """A working-px box ``(x1, y1, x2, y2)`` in input px, for scales ``(sx, sy)``; not clipped."""
    x1, y1, x2, y2 = box
    return (px_to_input(x1, sx), px_to_input(y1, sy), px_to_input(x2, sx), px_to_input(y2, sy))


def circle_to_input(circle: Circle, sx: float, sy: float) -> Circle:
    """A working-px circle in input px, for scales ``(sx, sy)``; ``r`` becomes the half-width.

    Its label keeps its mask extent, if any; where ``sx != sy``, or its box is not square, the
    circle's box becomes the label (``extent``), scaled.
    """
    box = circle.box if circle.extent is not None or sx != sy or circle.aspect != 1.0 else None
    return dataclasses.replace(
        circle,
        x=px_to_input(circle.x, sx),
        y=px_to_input(circle.y, sy),
        r=circle.r / sx,
        extent=None if box is None else box_to_input(box, sx, sy),
    )


def _clipped_box_to_input(box: Box, sx: float, sy: float, width: int, height: int) -> Box:
    """A working-px box in input px, clipped to the pixel centres of a ``width x height`` image."""
    x1, y1, x2, y2 = box_to_input(box, sx, sy)
    return (max(0.0, x1), max(0.0, y1), min(width - 1.0, x2), min(height - 1.0, y2))


def cluster_to_input(cluster: Cluster, sx: float, sy: float, width: int, height: int) -> Cluster:
    """A working-px cluster in the px of the ``width x height`` input image, for scales
    ``(sx, sy)``: its boxes mapped and clipped to the image (its members' indices are kept)."""
    seen = cluster.seen_box
    return dataclasses.replace(
        cluster,
        box=_clipped_box_to_input(cluster.box, sx, sy, width, height),
        seen_box=None if seen is None else _clipped_box_to_input(seen, sx, sy, width, height),
    )


def rescale_circles(rows: np.ndarray, ratio: float) -> np.ndarray:
    """``(N, C)`` circles ``(x, y, r, ...)`` of one working image in the px of another, ``ratio``
    times its size (pixel centres, as :func:`px_to_input`); the other columns are kept."""
    out = np.array(rows, np.float64)  # a copy
    out[:, :2] = px_to_input(out[:, :2], 1.0 / ratio)
    out[:, 2] *= ratio
    return out
