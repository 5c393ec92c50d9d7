"""Zero-mean NCC (the paper's eq. 10, OpenCV's ``TM_CCOEFF_NORMED``) as a differentiable torch convolution.

Since the template's deviations T' sum to zero, the numerator ``sum T' I'`` is one ``conv2d`` of the
raw image with T' (no window mean needed), and the window term is the box-sum identity
``sum I'^2 = box(I^2) - box(I)^2 / n``, with box sums from an integral image. The window statistics
are taken in float64: in float32 the difference of two box sums of a 41x41 window carries more
rounding noise than the whole variance of a nearly flat window. The numerator is computed in the
input's dtype.

Degenerate windows follow OpenCV (``common_matchTemplate``): a window whose sum of squared
deviations is at most ``min(0.5/255^2, 10 eps_f32 sum W^2)`` (for [0, 1] images: OpenCV's rule at
uint8 scale) scores 0; a score that rounding pushed to within 1.125x beyond +-1 is clamped to +-1
and one further out is 0; a constant template (no variance) scores 1 everywhere. So
:func:`ncc_map` gives the scores of :func:`litchi_torch.stereo.ncc.match_template`, and
:func:`match_template` here puts it behind that numpy interface for the band search.
"""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F

from litchi_torch.errors import InputError

__all__ = ["ncc_map", "match_template"]

_FLT_EPSILON = 1.1920928955078125e-07
_DBL_EPSILON = 2.220446049250313e-16
#: OpenCV's absolute flat-window threshold (0.5 grey level^2 at uint8 scale), on the [0, 1] scale.
_FLAT_WINDOW = 0.5 / 255.0**2


def _box_sum(x: torch.Tensor, h: int, w: int) -> torch.Tensor:
    """Sum over every (h, w) window, valid positions only: (B, 1, H, W) -> (B, 1, H-h+1, W-w+1).

    An integral image (two cumulative sums, four look-ups per window), so the cost does not grow
    with the window; float64 keeps the differences of large sums exact enough.
    """
    s = F.pad(x.cumsum(-1).cumsum(-2), (1, 0, 1, 0))
    return s[..., h:, w:] - s[..., :-h, w:] - s[..., h:, :-w] + s[..., :-h, :-w]


def ncc_map(image: torch.Tensor, template: torch.Tensor) -> torch.Tensor:
    """Zero-mean NCC of a template at every valid position of an image (eq. 10, TM_CCOEFF_NORMED).

    Args:
        image: (B, 1, H, W) float grey image (values in [0, 1] for OpenCV's flat-window rule).
        template: (1, 1, h, w) or (h, w) float grey template, h <= H, w <= W.

    Returns:
        (B, 1, H-h+1, W-w+1) scores in [-1, 1], in the image's dtype; entry (y, x) scores the
        window whose top-left pixel is (x, y). Differentiable in the image and the template.

    Raises:
        InputError: wrong ranks / channels, a non-floating tensor, or a template larger than the image.

    Example:
        >>> img = torch.rand(1, 1, 20, 30, dtype=torch.float64)
        >>> ncc_map(img, img[0, 0, 5:12, 8:17]).shape
        torch.Size([1, 1, 14, 22])
        >>> round(float(ncc_map(img, img[0, 0, 5:12, 8:17])[0, 0, 5, 8]), 6)
        1.0
    """
    if not isinstance(image, torch.Tensor) or image.ndim != 4 or image.shape[1] != 1:
        raise InputError(f"image must be a (B, 1, H, W) grey tensor, got {getattr(image, 'shape', type(image))}")
    if not isinstance(template, torch.Tensor) or template.ndim not in (2, 4):
        raise InputError("template must be a (1, 1, h, w) or (h, w) grey tensor")
    if not (image.is_floating_point() and template.is_floating_point()):
        raise InputError("image and template must be floating tensors (grey values in [0, 1])")
    t = template.reshape(1, 1, *template.shape[-2:]) if template.ndim == 2 else template
    if t.shape[:2] != (1, 1):
        raise InputError(f"template must have shape (1, 1, h, w), got {tuple(template.shape)}")
    h, w = int(t.shape[-2]), int(t.shape[-1])
    if h < 1 or w < 1 or h > image.shape[-2] or w > image.shape[-1]:
        raise InputError(
            f"template {w}x{h} px must be non-empty and fit in the {image.shape[-1]}x{image.shape[-2]} image"
        )
    out_dtype = image.dtype
    n = float(h * w)
    # The numerator has no cancellation (T' sums to 0): the image's dtype is precise enough, and a
    # float32 conv is an order of magnitude faster than a float64 one on CPU.
    t0 = t.double() - t.double().mean()
    t_norm2 = (t0 * t0).sum()
    # Centring the image (NCC ignores offsets) shrinks the products' magnitude, and so their rounding.
    num = F.conv2d(image - image.mean(), t0.to(out_dtype)).double()
    x = image.double()
    s1, s2 = _box_sum(x, h, w), _box_sum(x * x, h, w)
    var = s2 - s1 * s1 / n
    flat = var <= torch.clamp(10.0 * _FLT_EPSILON * s2, max=_FLAT_WINDOW)
    # sqrt and division only where they are defined, so that gradients stay finite elsewhere.
    den = torch.sqrt(torch.where(flat, torch.ones_like(var), var) * t_norm2.clamp_min(_DBL_EPSILON))
    den = torch.where(flat, torch.zeros_like(den), den)
    safe = torch.where(den > 0, den, torch.ones_like(den))
    r = torch.where(
        num.abs() < den,
        num / safe,
        torch.where(num.abs() < 1.125 * den, torch.sign(num), torch.zeros_like(num)),
    )
    constant_template = t_norm2 / n * 255.0**2 < _DBL_EPSILON
    r = torch.where(constant_template, torch.ones_like(r), r)
    return r.to(out_dtype)


def match_template(image: np.ndarray, template: np.ndarray) -> np.ndarray:
    """:func:`ncc_map` with the numpy interface of :func:`litchi_torch.stereo.ncc.match_template`.

    It is the torch scoring function of the band search and the matcher
    (``search_band(..., ncc=match_template)``, ``match_clusters(..., ncc=match_template)``).

    Args:
        image: (H, W) float grey image.
        template: (h, w) float grey template, h <= H, w <= W.

    Returns:
        (H-h+1, W-w+1) float64 scores, computed in the image's dtype.
    """
    scores = ncc_map(
        torch.from_numpy(np.ascontiguousarray(image))[None, None], torch.from_numpy(np.ascontiguousarray(template))
    )
    return scores[0, 0].detach().double().numpy()
