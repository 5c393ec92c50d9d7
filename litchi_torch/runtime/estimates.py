"""Per-image estimates of the fruit size and aspect, and the configuration an image is recognised
with (ours, beyond the paper).

Photographs taken at unknown distances show fruit 3x larger in one image than in the next, and
some sets store their photographs stretched. Where ``image.estimate_fruit_diameter`` or
``image.estimate_fruit_aspect`` ask for it, each image is first looked at with the configured
size and aspect, and the region where the classifiers' maps say fruit tells the image's own.

Every function here takes the way to look at an image as ``region_at(image, cfg)``: the working
image at ``cfg``'s fruit size and aspect, ``uint8 (h, w, 3)``, and ``bool (h, w)`` where any map in
use says fruit there (:meth:`~litchi_torch.runtime.recognizer.Recognizer.fruit_region`). Sizes are
at the working size (px, as ``image.fruit_diameter_px``); aspects are height / width in the input.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from litchi_torch.config import Config
from litchi_torch.errors import InputError
from litchi_torch.io import check_rgb_uint8
from litchi_torch.recognition import detect_circles_distance, estimate_fruit_aspect
from litchi_torch.runtime.coordinates import aspect_limits, check_fruit_fits, fit_factor, working_config

__all__ = [
    "RegionAt",
    "check_colour",
    "diameter_from_region",
    "estimate_aspect",
    "estimate_diameter",
    "image_config",
]

#: ``region_at(image, cfg) -> (work, region)``: see the module docstring.
RegionAt = Callable[[np.ndarray, Config], tuple[np.ndarray, np.ndarray]]


def check_colour(image: np.ndarray) -> None:
    """Refuse a grey image (its three channels equal everywhere): every colour feature (R-B, Cb,
    b*) is flat in it, so the classifiers see no fruit and the answer would be a silent none.

    Raises:
        InputError: it is grey.
    """
    grey = lambda a: np.array_equal(a[..., 0], a[..., 1]) and np.array_equal(a[..., 1], a[..., 2])  # noqa: E731
    # A sparse look first: a colour photograph differs there at once, so the full check is rare.
    if grey(image[::7, ::7]) and grey(image):
        raise InputError(
            "the image is grey (its three channels are equal): the recogniser reads colour (R-B, Cb, b*); "
            "pass the camera's colour image"
        )


def diameter_from_region(region: np.ndarray, image_hw: tuple[int, int], cfg: Config) -> float | None:
    """The fruit diameter that ``bool (h, w)`` ``region``, found at ``cfg.image.fruit_diameter_px`` on
    the working image of an ``(H, W)`` image, shows; ``None`` when it holds fewer than
    ``image.estimate_min_fruit`` fruit.

    The region is fitted with verified inscribed circles (the ``distance`` method, radii
    ``image.estimate_radius_range`` times the expected radius) and the answer is the area-weighted
    mean of their radii, ``sum r^3 / sum r^2``: counted one each, the many small circles (skin
    texture, gaps between fruit) would outvote the few large fruit. The region is used rather
    than the image's circles because the maps cover a fruit much larger than the window whole,
    while its skin gives small image circles. The answer keeps the working image at least one
    window across.
    """
    ic, wc = cfg.image, working_config(cfg)
    rc = wc.recognition
    r0 = wc.image.fruit_diameter_px / 2
    lo, hi = ic.estimate_radius_range
    found = detect_circles_distance(
        region.astype(np.uint8),
        lo * r0,
        hi * r0,
        min_dist=wc.px(rc.merge_distance_px),
        min_new_fraction=rc.circles.min_new_fraction,
        min_support=rc.circles.min_support,
        min_fill=rc.circles.min_fill,
        hough_candidates=False,
    )
    if len(found) < ic.estimate_min_fruit:
        return None
    radii = found[:, 2]
    r = float(np.sum(radii**3) / np.sum(radii**2))  # the area-weighted mean radius
    d = ic.fruit_diameter_px * r / r0
    h, w = image_hw
    largest = fit_factor(w, h, cfg) * min(w, h / ic.fruit_aspect)
    return float(min(max(d, 4.0), largest, 1000.0))


def estimate_diameter(image: np.ndarray, cfg: Config, region_at: RegionAt) -> float | None:
    """``uint8 (H, W, 3)`` RGB ``image``'s fruit diameter at the working size (px), or ``None`` when
    too few fruit were seen to tell.

    One step looks at the image at a diameter (``region_at``) and reads the diameter its fruit
    region shows (:func:`diameter_from_region`); the first starts at ``cfg``'s, each further one
    (``image.estimate_steps``) from the previous answer.
    """
    found = None
    for _ in range(cfg.image.estimate_steps):
        start = cfg if found is None else cfg.with_fruit_diameter(found)
        step = diameter_from_region(region_at(image, start)[1], image.shape[:2], start)
        if step is None:
            break
        found = step
    return found


def estimate_aspect(image: np.ndarray, cfg: Config, region_at: RegionAt) -> float | None:
    """``uint8 (H, W, 3)`` RGB ``image``'s fruit height / width (as ``image.fruit_aspect``), or
    ``None`` when too little fruit was seen to tell (:mod:`~litchi_torch.recognition.aspect`).

    The image is looked at once at ``cfg``'s diameter and aspect; the edges of the fruit region tell
    how much the fruit there are still stretched, on top of that aspect. The answer is clipped to
    :func:`~litchi_torch.runtime.coordinates.aspect_limits`, and one within
    ``image.aspect_tolerance`` of round is 1.
    """
    work, region = region_at(image, cfg)
    wc = working_config(cfg)
    residual = estimate_fruit_aspect(work, region, wc.px(wc.recognition.candidates.blur_sigma_px))
    if residual is None:
        return None
    lo, hi = aspect_limits(image.shape[1], image.shape[0], cfg)
    aspect = min(max(cfg.image.fruit_aspect * residual, lo), hi)
    # Litchi are a little oval themselves, and a circle fits them as well as an ellipse would.
    return 1.0 if abs(math.log(aspect)) <= math.log(cfg.image.aspect_tolerance) else float(aspect)


def _with_estimated_aspect(image: np.ndarray, cfg: Config, region_at: RegionAt) -> Config:
    aspect = estimate_aspect(image, cfg, region_at)
    return cfg if aspect is None else cfg.with_fruit_aspect(aspect)


def image_config(image: np.ndarray, cfg: Config, region_at: RegionAt) -> Config:
    """The configuration ``uint8 (H, W, 3)`` RGB ``image`` is recognised with: ``cfg``, with the
    fruit aspect and the fruit diameter estimated where ``image.estimate_*`` ask for it.

    The aspect is estimated first, at the configured size, then the size on the image that
    estimate unstretched, then the aspect again (``image.aspect_steps``) at that size and on that
    image: the first estimate leans towards round, and the classifiers' region is better at the
    right size.

    Raises:
        InputError: ``image`` is not ``uint8 (H, W, 3)``, is grey, or a fruit of the configured
            size would be under :data:`~litchi_torch.runtime.coordinates.MIN_FRUIT_PX` in it
            (estimates start from that size).
    """
    check_fruit_fits(check_rgb_uint8(image), cfg)
    check_colour(image)
    ic = cfg.image
    steps = ic.aspect_steps if ic.estimate_fruit_aspect else 0
    if steps:
        cfg = _with_estimated_aspect(image, cfg, region_at)
    if ic.estimate_fruit_diameter:
        diameter = estimate_diameter(image, cfg, region_at)
        if diameter is not None:
            cfg = cfg.with_fruit_diameter(diameter)
    for _ in range(steps - 1):
        cfg = _with_estimated_aspect(image, cfg, region_at)
    return cfg
