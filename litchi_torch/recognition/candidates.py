"""Fruit circles from the image's own edges, kept where a classifier's mask says fruit (ours).

The classifiers see 40x40 windows: their maps say *where* fruit is, but a pile of touching fruit
is one blob in them, with no trace of the outlines between the fruit (a window on the seam is
still mostly fruit). The outlines are in the image: each litchi is a red disk with a darker rim,
and the seams between touching fruit are shaded. This detector takes the circles from there:

1. :func:`edge_channel`: ``R - B/2`` (red skin is bright, green leaves and shaded seams dark),
   stretched to 0..255 and lightly blurred so that the bumpy skin texture gives no edges;
   optionally (``recognition.candidates.mask_weight`` > 0) multiplied by the blurred fruit region, so
   that the region's outline also casts votes;
2. :func:`image_circle_candidates`: ``cv2.HoughCircles(HOUGH_GRADIENT_ALT)`` on it, once per image,
   over ``recognition.candidates.radius_min_px .. recognition.candidates.radius_max_px`` (at a 40 px fruit). The ALT
   variant scores a circle by how complete and consistent its edge is (``param2`` in (0, 1]),
   not by raw votes, so small and large fruit compete fairly;
   A second search (``recognition.candidates.fine_radius_max_px`` > 0) looks for the small fruit,
   radii ``radius_min_px .. fine_radius_max_px`` (of ``recognition.candidates``), on the channel
   upsampled 2x and less blurred: at the working scale the outline of a fruit half the expected size is too short for
   the ALT variant's edge following, so small fruit would get no candidate at all. It runs on crops
   around the region's parts only, and its circles come after the first search's, so the first
   search's win where both find one;
   :func:`blob_candidates` adds a third source (``recognition.candidates.blob_scales`` > 0): bright blobs
   of the channel, maxima of the scale-normalised Laplacian of Gaussian over space and scale (a
   disk of radius r peaks at sigma = r / sqrt 2). A blob needs no outline that HoughCircles can
   follow, only a rim that falls outward on most of its length (:func:`rim_support`): in a pile of
   fruit the seams break most outlines into arcs, so the blobs find fruit that neither Hough search
   does. They come last, so a Hough circle wins where both find a fruit;
3. :func:`~litchi_torch.recognition.circles.select_in_mask`: per classifier, a candidate is a fruit
   when ``recognition.candidates.min_fill`` of its disk lies in that classifier's mask, and not already explained: a
   candidate whose centre lies within ``recognition.candidates.nms`` times the larger radius of an accepted one is
   dropped (HoughCircles returns them best first).

The classifiers still decide what is fruit, and their labels are OR-ed as in the paper; only the
circle search moves from the mask's outline to the image's. numpy / OpenCV only (no torch).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import cv2
import numpy as np

from litchi_torch.errors import InputError

if TYPE_CHECKING:  # pragma: no cover
    from litchi_torch.config import Config

__all__ = [
    "CandidateSet",
    "SOURCES",
    "blob_candidates",
    "candidate_set",
    "edge_channel",
    "image_circle_candidates",
    "rim_support",
    "rim_supports",
]

#: Accumulator resolution of HOUGH_GRADIENT_ALT (OpenCV recommends 1.5).
_DP = 1.5
#: Upsampling of the second search, for small fruit.
_FINE_UPSAMPLE = 2.0
#: The blob stack is computed on the channel shrunk so that its smallest sigma is about this (px):
#: the large blurs then cost little, and the rim test places the blobs at full resolution.
_BLOB_MIN_SIGMA = 2.0
#: Side of the square a blob must be the largest in, in radii of its scale.
_BLOB_PEAK_SIDE = 0.7
#: Weakest blob response kept (0..255 levels): below it lie flat shading and the blurs' rounding.
_BLOB_MIN_RESPONSE = 2.0
#: Rim samples per circle, and the radii (in the circle's radius) each sample may sit at: blob
#: radii come in scale steps of ~20%.
_RIM_SAMPLES = 32
_RIM_RADII = (0.85, 1.0, 1.15)


#: Where a candidate comes from, in the order the sources are concatenated.
SOURCES = ("coarse", "fine", "blob")


@dataclass(frozen=True)
class CandidateSet:
    """The image's candidate circles, each search's best first, the searches in :data:`SOURCES` order.

    Attributes:
        xyr: ``float64 (N, 3)`` rows ``(x, y, r)`` (px, working scale).
        source: ``int (N,)`` index into :data:`SOURCES`.
        rank: ``float64 (N,)`` place within its search, 0 (first) to just under 1 (``k / count``).
        channel: ``uint8 (H, W)`` the blurred edge channel the rims were read on.
    """

    xyr: np.ndarray
    source: np.ndarray
    rank: np.ndarray
    channel: np.ndarray


def edge_channel(rgb: np.ndarray, blur_sigma_px: float) -> np.ndarray:
    """``uint8 (H, W)``: ``R - B/2`` of a uint8 RGB image, min-max stretched to 0..255, then blurred.

    Args:
        rgb: ``uint8 (H, W, 3)`` RGB.
        blur_sigma_px: Gaussian sigma (px); 0 = no blur.
    """
    return _blurred(_stretched(rgb), blur_sigma_px)


def _stretched(rgb: np.ndarray) -> np.ndarray:
    """:func:`edge_channel` before the blur."""
    if not isinstance(rgb, np.ndarray) or rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
        raise InputError("edge_channel takes a uint8 (H, W, 3) RGB image")
    f = rgb[..., 0].astype(np.float32) - 0.5 * rgb[..., 2].astype(np.float32)
    lo, hi = float(f.min()), float(f.max())
    return np.zeros(f.shape, np.uint8) if hi <= lo else np.rint((f - lo) * (255.0 / (hi - lo))).astype(np.uint8)


def _blurred(channel: np.ndarray, sigma_px: float) -> np.ndarray:
    """A new array: ``channel`` Gaussian-blurred (sigma in px; 0 = a copy)."""
    return cv2.GaussianBlur(channel, (0, 0), sigma_px) if sigma_px > 0 else channel.copy()


def image_circle_candidates(rgb: np.ndarray, cfg: Config, region: np.ndarray | None = None) -> np.ndarray:
    """Circles of the image's edges, best first: ``float64 (N, 3)`` rows ``(x, y, r)`` (px); the
    second search's (small fruit) after the first's, then the blobs whose rim passes
    (``recognition.candidates.blob_rim_*``). The rows of :func:`candidate_set`; see there."""
    return candidate_set(rgb, cfg, region).xyr


def candidate_set(
    rgb: np.ndarray, cfg: Config, region: np.ndarray | None = None, rim_test: bool = True
) -> CandidateSet:
    """The candidates of all three searches, with where each comes from (module notes 2).

    Args:
        rgb: ``uint8 (H, W, 3)`` RGB at the working scale (a fruit ~``cfg.image.fruit_diameter_px``).
        cfg: ``recognition.candidates`` parameters and the fruit diameter.
        region: optional ``(H, W)`` mask of where fruit may be (the union of the classifiers'
            masks). The channel is made flat beyond it (grown by the largest radius), so the leaves
            there cast no votes: HoughCircles then has far fewer edges to follow, and finds the same
            circles inside the region (searching crops instead would not: the accumulator's grid and
            ranking change with the crop).
        rim_test: keep only the blobs whose rim passes; ``False`` keeps every blob, for a
            logistic judge (:mod:`~litchi_torch.recognition.judge.logistic`) to judge.
    """
    rc = cfg.recognition.candidates
    r_min, r_max = cfg.px(rc.radius_min_px), cfg.px(rc.radius_max_px)
    if not 1 <= r_min <= r_max:
        raise InputError(f"image circle radius range [{r_min}, {r_max}] px is empty; need 1 <= min <= max")
    if region is not None and (not isinstance(region, np.ndarray) or region.shape != rgb.shape[:2]):
        raise InputError(f"region must be a numpy array of shape {rgb.shape[:2]}, got {getattr(region, 'shape', None)}")
    stretched = _stretched(rgb)  # shared by all searches
    blurred = _blurred(stretched, cfg.px(rc.blur_sigma_px))
    found = [_coarse_candidates(blurred, cfg, region, r_min, r_max)]
    fine_max = cfg.px(rc.fine_radius_max_px)
    if fine_max >= r_min:
        found.append(_fine_candidates(stretched, cfg, region, r_min, fine_max))
    else:
        found.append(np.zeros((0, 3)))
    if rc.blob_scales > 0:
        blobs = blob_candidates(stretched, region, r_min, r_max, rc.blob_scales)
        found.append(blobs[rim_support(blurred, blobs, rc.blob_rim_drop) >= rc.blob_rim_share] if rim_test else blobs)
    counts = [len(f) for f in found]
    return CandidateSet(
        xyr=np.concatenate(found),
        source=np.repeat(np.arange(len(found)), counts),
        rank=np.concatenate([np.arange(n) / max(n, 1) for n in counts]),
        channel=blurred,
    )


def _coarse_candidates(
    blurred: np.ndarray, cfg: Config, region: np.ndarray | None, r_min: float, r_max: float
) -> np.ndarray:
    """The first search, at the working scale (see :func:`image_circle_candidates`), on the
    blurred edge channel (left unchanged)."""
    rc = cfg.recognition.candidates
    channel = blurred.copy()
    if region is not None:
        if rc.mask_weight > 0:
            channel = _weight_by_region(channel, region, rc.mask_weight, cfg.px(rc.blur_sigma_px))
        # Pixels farther than the largest radius from the region (a distance transform: cheaper than a
        # dilation by a disk of that radius).
        outside = cv2.distanceTransform((region == 0).astype(np.uint8), cv2.DIST_L2, 3) > r_max
        if outside.any():
            channel[outside] = np.median(channel[outside])
    found = cv2.HoughCircles(
        channel,
        cv2.HOUGH_GRADIENT_ALT,
        _DP,
        r_min,
        param1=rc.canny_high,
        param2=rc.circularity,
        minRadius=int(math.floor(r_min)),
        maxRadius=int(math.ceil(r_max)),
    )
    if found is None:
        return np.zeros((0, 3))
    return found[0, :, :3].astype(np.float64)


def _fine_candidates(
    stretched: np.ndarray, cfg: Config, region: np.ndarray | None, r_min: float, r_max: float
) -> np.ndarray:
    """The second search, for small fruit: ``(N, 3)`` circles in working px, searched once at 2x
    over the bounding box of ``region`` grown by ``2 r_max``, the channel made flat beyond that
    growth (the whole image without a region). One search, not one per part of the region: a
    speckled union of masks has dozens of parts whose grown crops overlap."""
    rc = cfg.recognition.candidates
    channel = _blurred(stretched, cfg.px(rc.fine_blur_sigma_px))
    h, w = channel.shape
    x0, y0, x1, y1 = 0, 0, w, h
    if region is not None:
        outside = cv2.distanceTransform((region == 0).astype(np.uint8), cv2.DIST_L2, 3) > 2 * r_max
        if outside.all():
            return np.zeros((0, 3))
        if outside.any():
            channel[outside] = np.median(channel[outside])
        ys, xs = np.nonzero(~outside)
        x0, y0, x1, y1 = int(xs.min()), int(ys.min()), int(xs.max()) + 1, int(ys.max()) + 1
    up = cv2.resize(channel[y0:y1, x0:x1], None, fx=_FINE_UPSAMPLE, fy=_FINE_UPSAMPLE, interpolation=cv2.INTER_LINEAR)
    found = cv2.HoughCircles(
        up,
        cv2.HOUGH_GRADIENT_ALT,
        _DP,
        _FINE_UPSAMPLE * r_min,
        param1=rc.canny_high,
        param2=rc.fine_circularity,
        minRadius=int(math.floor(_FINE_UPSAMPLE * r_min)),
        maxRadius=int(math.ceil(_FINE_UPSAMPLE * r_max)),
    )
    if found is None:
        return np.zeros((0, 3))
    c = found[0, :, :3].astype(np.float64)
    # Upsampled pixel centres: x_work + 0.5 = (x_up + 0.5) / 2.
    c[:, :2] = (c[:, :2] + 0.5) / _FINE_UPSAMPLE - 0.5 + (x0, y0)
    c[:, 2] /= _FINE_UPSAMPLE
    return c


def blob_candidates(
    channel: np.ndarray, region: np.ndarray | None, r_min: float, r_max: float, scales: int
) -> np.ndarray:
    """Bright blobs of a channel, strongest first: ``float64 (N, 3)`` rows ``(x, y, r)`` (px).

    A blob is a maximum of the scale-normalised Laplacian of Gaussian ``-sigma^2 LoG`` over space
    and scale, above 2 levels, at ``scales`` radii from ``r_min`` to ``r_max`` (geometric steps; radius
    ``r = sqrt(2) sigma``, where a disk's response peaks): at least the best of the neighbouring
    scales in a square of 0.7 r around it. The stack is computed on the channel shrunk by an
    integer factor that leaves the smallest sigma about 2 px, so centres are good to about half
    that factor.

    Args:
        channel: ``uint8 (H, W)``, fruit bright (the unblurred edge channel).
        region: optional ``(H, W)`` mask; blobs centred outside it are dropped.
        r_min, r_max: radius range (px), ``1 <= r_min <= r_max``.
        scales: number of radii, >= 1.
    """
    radii = np.geomspace(r_min, r_max, scales)
    sigmas = radii / math.sqrt(2.0)
    q = max(1, int(sigmas[0] // _BLOB_MIN_SIGMA))
    h, w = channel.shape
    small = cv2.resize(channel, (max(1, w // q), max(1, h // q)), interpolation=cv2.INTER_AREA).astype(np.float32)
    stack = np.stack(
        [-((s / q) ** 2) * cv2.Laplacian(cv2.GaussianBlur(small, (0, 0), s / q), cv2.CV_32F) for s in sigmas]
    )
    found = []
    for k, r in enumerate(radii):
        side = 2 * int(_BLOB_PEAK_SIDE * r / q / 2) + 1
        best = cv2.dilate(stack[max(0, k - 1) : k + 2].max(0), np.ones((max(3, side),) * 2, np.uint8))
        ys, xs = np.nonzero((stack[k] >= best) & (stack[k] > _BLOB_MIN_RESPONSE))
        # Shrunk pixel centres: x + 0.5 = (x_small + 0.5) * q, also where w is no multiple of q.
        x, y = (xs + 0.5) * (w / small.shape[1]) - 0.5, (ys + 0.5) * (h / small.shape[0]) - 0.5
        found.append(np.column_stack([x, y, np.full(len(xs), r), stack[k, ys, xs]]))
    blobs = np.concatenate(found)
    if region is not None:
        inside = region[
            np.clip(np.rint(blobs[:, 1]).astype(int), 0, h - 1), np.clip(np.rint(blobs[:, 0]).astype(int), 0, w - 1)
        ]
        blobs = blobs[inside.astype(bool)]
    return blobs[np.argsort(-blobs[:, 3], kind="stable"), :3]


def rim_support(channel: np.ndarray, circles: np.ndarray, drop: float) -> np.ndarray:
    """``float64 (N,)``: the share of each circle's rim where ``channel`` falls outward by more than
    ``drop`` levels per px (a red fruit against its shaded rim, leaves or a seam).

    32 directions are sampled, among those inside the image; a direction counts when the fall
    (the Sobel gradient, taken against the outward normal) exceeds ``drop`` at 0.85, 1 or 1.15
    times the radius. A circle with no sample inside the image scores 0.

    Args:
        channel: ``(H, W)`` channel, fruit bright (the blurred edge channel, 0..255).
        circles: ``(N, 3)`` rows ``(x, y, r)`` (px).
        drop: levels per px.
    """
    return rim_supports(channel, circles, (drop,))[:, 0]


def rim_supports(channel: np.ndarray, circles: np.ndarray, drops: Sequence[float]) -> np.ndarray:
    """``float64 (N, K)``: :func:`rim_support` at each of ``K`` drops, with one gradient pass."""
    xyr = np.asarray(circles, np.float64).reshape(-1, 3)
    f = np.asarray(channel, np.float32)
    gx = cv2.Sobel(f, cv2.CV_32F, 1, 0, ksize=3) / 8.0  # the 3x3 Sobel sums 8 unit differences
    gy = cv2.Sobel(f, cv2.CV_32F, 0, 1, ksize=3) / 8.0
    a = np.linspace(0.0, 2.0 * math.pi, _RIM_SAMPLES, endpoint=False)
    ux, uy = np.cos(a), np.sin(a)
    rr = xyr[:, 2, None, None] * np.asarray(_RIM_RADII)[None, :, None]  # (N, radii, 1)
    px = np.rint(xyr[:, 0, None, None] + rr * ux).astype(np.int64)  # (N, radii, samples)
    py = np.rint(xyr[:, 1, None, None] + rr * uy).astype(np.int64)
    h, w = f.shape
    inside = (px >= 0) & (px < w) & (py >= 0) & (py < h)
    px, py = np.clip(px, 0, w - 1), np.clip(py, 0, h - 1)
    # Each direction's steepest fall over the radii inside the image.
    fall = np.where(inside, -(gx[py, px] * ux + gy[py, px] * uy), -np.inf).max(1)  # (N, samples)
    counted = inside[:, 1]  # the directions whose sample at the radius itself is in the image
    n = np.maximum(counted.sum(1), 1)
    return np.stack([((fall > d) & counted).sum(1) / n for d in drops], axis=1).reshape(len(xyr), len(drops))


def _weight_by_region(channel: np.ndarray, region: np.ndarray, weight: float, sigma_px: float) -> np.ndarray:
    """``uint8`` channel times ``(1 - weight) + weight * blur(region)``.

    The region's outline then adds an edge where the image has none: a twig across a fruit breaks
    its outline in the image, but not in the classifiers' maps, whose 40 px windows see past it.
    """
    soft = cv2.GaussianBlur(region.astype(np.float32), (0, 0), max(sigma_px, 0.5))
    return np.rint(channel * ((1.0 - weight) + weight * soft)).astype(np.uint8)
