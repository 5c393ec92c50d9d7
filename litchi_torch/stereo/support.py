"""NCC with adaptive support weights (after Yoon and Kweon, PAMI 2006), for boxes across depth edges.

A plain NCC of a box counts every pixel alike, so a box half on a fruit and half on the leaves
behind it scores a mixture of two disparities. With support weights each pixel counts by how
alike in colour it is to the box's centre and how near to it. Pixel p of the left box and the
pixel q = p - d it meets in the right window at disparity d weigh

    w(p, q) = exp(-dL(p) / c - dR(q) / c) * exp(-2 |p - centre| / s)

with dL, dR the CIELab distances of the two pixels to the mean colour of the left box's central
3x3, c the colour scale and s the spatial scale (px); eq. 10 is taken with means and sums under
w. Yoon and Kweon compare each right pixel with the centre of its own window instead; at the true
disparity the two centres are one point, and with one reference colour the weights split into a
template factor and an image factor, so the six weighted sums are six correlations
(``cv2.matchTemplate``, ``TM_CCORR``) rather than one weight map per disparity (20x faster at a
41 px box). The centre is the paper's feature point (the intersection of the box's diagonals), so
the match is that point's disparity, not the box's average.

The matcher's views carry the NCC channel and the Lab colour as one float32 ``(H, W, 4)`` array
(:func:`with_colour`), so that a box's search strip holds both and :func:`support_ncc` is an
ordinary scoring function of the band search.
"""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np

from litchi_torch.errors import InputError

__all__ = ["centre_weights", "fruit_support", "support_ncc", "with_colour"]

#: A variance under the weights below this share of the whole strip's (or template's) is float32
#: rounding of a flat window: score -1.
_MIN_VARIANCE = 1e-5
#: A window whose weights sum to less than this share of the template's own (its colours all far
#: from the reference) holds too little of the box to be its match, and float32 sums lose it: -1.
_MIN_SUPPORT = 1e-3


def with_colour(channel: np.ndarray, rgb: np.ndarray) -> np.ndarray:
    """The matcher's view with colour planes: float32 ``(H, W, 4)``, plane 0 the NCC channel
    ``(H, W)``, planes 1-3 the CIELab colour of the uint8 RGB view ``(H, W, 3)`` (L in 0..100)."""
    if rgb.dtype != np.uint8 or rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.shape[:2] != channel.shape:
        raise InputError("support weights need the uint8 (H, W, 3) RGB view of the same size as its channel")
    lab = cv2.cvtColor(rgb.astype(np.float32) * np.float32(1 / 255), cv2.COLOR_RGB2Lab)
    return np.ascontiguousarray(np.dstack([channel.astype(np.float32), lab]))


def _centre_colour(lab: np.ndarray, h: int, w: int) -> np.ndarray:
    """Mean colour of the central 3x3 of every h x w window of ``lab`` (Hs, Ws, 3): (R, D, 3)."""
    box = cv2.blur(lab, (3, 3), borderType=cv2.BORDER_REPLICATE)
    return box[h // 2 : lab.shape[0] - (h - 1 - h // 2), w // 2 : lab.shape[1] - (w - 1 - w // 2)]


def _correlate(image: np.ndarray, kernel: np.ndarray) -> np.ndarray:
    """sum over the kernel of kernel * image window, at every valid position: float64 (R, D).

    OpenCV correlates in float32: a window whose weights sum to a millionth of the template's has
    sums below the rounding of the others, hence :data:`_MIN_SUPPORT`.
    """
    return cv2.matchTemplate(image.astype(np.float32), kernel.astype(np.float32), cv2.TM_CCORR).astype(np.float64)


def centre_weights(h: int, w: int, spatial_px: float) -> np.ndarray:
    """The spatial term for a box about its centre: float32 ``(h, w)``, exp(-2 |p - centre| / s)."""
    ys, xs = np.mgrid[:h, :w].astype(np.float32)
    return np.exp(np.hypot(ys - (h - 1) / 2, xs - (w - 1) / 2) * np.float32(-2.0 / spatial_px))


def fruit_support(
    template: np.ndarray, bounds: tuple[int, int, int, int], circles: Sequence[Sequence[float]], spatial_px: float
) -> tuple[np.ndarray, np.ndarray]:
    """The spatial term and reference colour for a box about its recognised fruit, not its centre.

    A cluster's box centre often lies on the leaves between its fruit, so there the fruit stand in
    for the centre: the spatial term is exp(-2 t / s) with t the distance to the nearest fruit disk
    (0 inside one), and the reference colour is the mean CIELab colour inside the disks.

    Args:
        template: float32 ``(h, w, 4)`` box (:func:`with_colour`) at ``bounds`` ``(c0, r0, c1, r1)``
            of the left view (px, inclusive).
        circles: its fruit ``(x, y, r)`` in the left view (px), at least one.
        spatial_px: s (px).

    Returns:
        float32 ``(h, w)`` spatial weights, float32 ``(3,)`` reference colour.
    """
    c0, r0, c1, r1 = bounds
    ys, xs = np.mgrid[r0 : r1 + 1, c0 : c1 + 1].astype(np.float32)
    gap = np.full(ys.shape, np.inf, np.float32)
    for x, y, r in (tuple(float(v) for v in c[:3]) for c in circles):
        gap = np.minimum(gap, np.hypot(xs - x, ys - y) - r)
    inside = gap <= 0
    lab = template[..., 1:]
    reference = lab[inside].mean(axis=0) if inside.any() else lab[np.unravel_index(gap.argmin(), gap.shape)]
    return np.exp(np.maximum(gap, 0.0) * np.float32(-2.0 / spatial_px)), reference.astype(np.float32)


def support_ncc(
    image: np.ndarray,
    template: np.ndarray,
    colour_scale: float,
    weights: np.ndarray,
    reference: np.ndarray | None = None,
) -> np.ndarray:
    """Eq. 10 under adaptive support weights at every valid position of an image.

    Args:
        image: float32 ``(H, W, 4)`` strip (:func:`with_colour`).
        template: float32 ``(h, w, 4)`` box, h <= H, w <= W.
        colour_scale: c, CIELab units (> 0).
        weights: ``(h, w)`` spatial term of the template's pixels (:func:`centre_weights`,
            :func:`fruit_support`), times any other weights (e.g. its fruit's).
        reference: ``(3,)`` CIELab colour the pixels are compared with (default: the mean of the
            template's central 3x3).

    Returns:
        ``(H-h+1, W-w+1)`` float64 scores in [-1, 1], entry (y, x) for the window whose top-left
        pixel is (x, y), as :func:`~litchi_torch.stereo.ncc.match_template`. A window without
        variance under its weights, or whose weights sum to under a thousandth of the template's
        own (no pixel of the reference colour), scores -1.
    """
    if image.ndim != 3 or image.shape[2] != 4 or template.ndim != 3 or template.shape[2] != 4:
        raise InputError("support-weighted NCC takes views with colour planes (H, W, 4); see with_colour")
    h, w = template.shape[:2]
    t_lab = template[..., 1:]
    centre = _centre_colour(t_lab, h, w)[0, 0] if reference is None else np.asarray(reference, np.float32)
    scale = np.float32(-1.0 / colour_scale)
    t_alike = np.exp(np.linalg.norm(t_lab - centre, axis=2).astype(np.float64) * scale)
    k = t_alike * weights.astype(np.float64)
    a = np.exp(np.linalg.norm(image[..., 1:] - centre, axis=2).astype(np.float64) * scale)  # the window's half
    out = np.full((image.shape[0] - h + 1, image.shape[1] - w + 1), -1.0)
    own = float((k * t_alike).sum())  # the template's sum of weights against itself
    if not own > 0:
        return out
    # NCC is unchanged by a constant shift of either side; centring keeps the sums well apart.
    i = image[..., 0].astype(np.float64) - float(image[..., 0].mean())
    t = template[..., 0].astype(np.float64) - float((k * template[..., 0]).sum() / k.sum())
    ai, kt = a * i, k * t
    s0, st, stt = _correlate(a, k), _correlate(a, kt), _correlate(a, kt * t)
    s1, sti, sii = _correlate(ai, k), _correlate(ai, kt), _correlate(ai * i, k)
    some = s0 > _MIN_SUPPORT * own
    s0, st, stt, s1, sti, sii = (v[some] for v in (s0, st, stt, s1, sti, sii))
    cov = sti - st * s1 / s0
    var_t, var_i = stt - st * st / s0, sii - s1 * s1 / s0
    spread_t, spread_i = float((k * t * t).sum() / k.sum()), float((i * i).mean())
    ok = (var_t > _MIN_VARIANCE * spread_t * s0) & (var_i > _MIN_VARIANCE * spread_i * s0)
    scores = np.full(s0.shape, -1.0)
    scores[ok] = np.clip(cov[ok] / np.sqrt(var_t[ok] * var_i[ok]), -1.0, 1.0)
    out[some] = scores
    return out
