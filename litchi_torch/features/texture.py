"""Per-pixel Tamura texture approximations as tensor ops (paper section 2.4.1; Tamura et al. 1978).

Each of the six features is a statistic of the ``window x window`` neighbourhood of a cell of the
feature grid (:mod:`~litchi_torch.features.pooling`): the map's value at a 40x40 patch's centre cell
approximates the exact 1978 feature of that patch as pinned in
:mod:`~litchi_torch.features.tamura_reference` (same scales, n = 16, t = 12 on 0..255, d = 4, m x m
sub-windows, same units). Every op is a pad, slice, pool or elementwise op: differentiable, and
exportable to ONNX with a dynamic image size (no atan, unfold, grid_sample or data-dependent control).

How each is approximated, and at which resolution (``s`` = stride; only the contrast's powers are
computed at every pixel, the rest on block means and subsampled pixels, which is what keeps the op
cheap enough for the runtime):

* **Contrast** - exact: window means of ``d, d^2, d^3, d^4`` (``d`` = grey minus a constant, its
  mean, which keeps the float32 cancellation in the central moments small) give sigma and mu4,
  hence ``sigma / alpha4^n``. The only full-resolution stage: three powers and ``s x s`` block means.
* **Coarseness** - the ``E_k`` differences are evaluated only at the corners of the 4 px cells (a
  16th of the pixels, about 100 samples per 40x40 window): windows of 2^k >= 4 px are whole blocks
  of the half- (k <= 2) or quarter-resolution image, so each ``E_k`` is a difference of box means
  of a pyramid level (k = 1 reads 2x2 blocks: its window straddles the sample row one pixel lower
  than the definition). Candidates whose windows leave the image are invalid, as in the reference.
  The arg-max over k and direction is made soft: ``max`` over the two directions, then weights
  ``(1 - (E_max - E_k) / coarseness_temperature)_+^2`` over k (E on the [0, 1] scale; exact
  beyond the temperature, differentiable everywhere). ``F_crs`` is the window mean of ``S_best``.
* **Directionality** - Prewitt gradients of the full-resolution image at two pixels of every 2x2
  block, its diagonal (2i+1, 2j+1) and (2i, 2j), i.e. half of all pixels, from strided 3x1 / 1x3
  means (no full-resolution elementwise pass); the rest at half resolution. The edge threshold
  ``|dG| >= t`` is a sigmoid of width ``edge_softness`` grey levels. Instead of the 16-bin histogram
  and its peaks: the doubled- and quadrupled-angle resultants ``R2 = |sum w e^{2i theta}| / sum w``
  and ``R4`` (cos / sin 2theta from dH, dV without atan), ``F_dir ~ max(R2, R4)``: 1 for one
  direction, 0 for none; R4 keeps two perpendicular peaks (a grid) directional, as the multi-peak
  formula does. (The 16-bin histogram is the reference's alone.)
* **Line-likeness** - cos((i - j) 2 pi / n) = cos 2theta_i cos 2theta_j + sin 2theta_i sin 2theta_j,
  so the co-occurrence sum is a sum of products of the doubled-angle vectors of edge pixel pairs,
  with no n x n matrix. On the 4 px grid (one pixel per cell, (4i+1, 4j+1)), each pixel pairs with
  its two partners d px away along its edge direction, taken in 4 directions (0, 45, 90, 135
  degrees: one sample on the axes for d = 4, one diagonal sample); its share of a direction is
  ``relu(cos 2(theta - phi_k))^2`` (the four sum to 1). ``F_lin`` = pair cosine sum / pair weight.
* **Regularity** - the four features above on the ``m x m`` sub-windows of each window (coarseness
  there over the scales that fit a sub-window), computed once per sub-window position; their
  population std over a window's sub-windows, ``F_reg = 1 - 1/2 sum_f std_f / R_f`` with the
  reference's ranges ``R`` (:data:`~litchi_torch.features.tamura_reference.REGULARITY_RANGES`).
  The sub-windows tile the window, so the window means are the means of the sub-window means
  (the cells and values of :func:`~litchi_torch.features.pooling.window_mean`).
* **Roughness** - ``F_crs + F_con``.

Units: coarseness in px, contrast in grey levels (0..255 scale), the others dimensionless.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F

from litchi_torch.config import FeatureConfig
from litchi_torch.errors import ConfigError
from litchi_torch.feature_maps import TEXTURE_CHANNELS
from litchi_torch.features.pooling import block_mean, window_mean
from litchi_torch.features.tamura_reference import REGULARITY_R, REGULARITY_RANGES
from litchi_torch.nn.checks import check_image_tensor

__all__ = ["TEXTURE_CHANNELS", "tamura_features", "TamuraTexture"]

#: Grid (px) on which the coarseness differences are sampled.
_COARSENESS_STEP = 4
#: Directionality / line-likeness denominators: below this share of edge pixels a window has no direction.
_EDGE_EPS = 1e-3
#: Guards divisions and square roots. A clamp, not an addition: the exporter drops "+ 1e-12" as "+ 0".
_TINY = 1e-12


def _check_config(cfg: FeatureConfig) -> None:
    n, m = cfg.window // cfg.stride, cfg.regularity_subwindows
    if n < m:
        raise ConfigError(
            f"features.window / features.stride (= {n}) must be at least features.regularity_subwindows (= {m})"
        )


def _moment_blocks(g: torch.Tensor, half: torch.Tensor, stride: int) -> torch.Tensor:
    """Block means of the first four powers of ``g`` minus its mean: ``(B, 4, H/s, W/s)``.

    ``half`` is the 2x2 block mean of ``g``. The constant (any would do) keeps the float32
    cancellation in the central moments small.
    """
    c = half.mean(dim=(2, 3), keepdim=True)
    d = g - c
    d2 = d * d
    # Pooled one by one: a full-resolution concatenation would cost as much as the pooling.
    if stride % 2 == 0:
        first = block_mean(half - c, stride // 2)
    else:
        first = block_mean(d, stride)
    return torch.cat([first] + [block_mean(p, stride) for p in (d2, d2 * d, d2 * d2)], dim=1)


def _box(x: torch.Tensor, side: int) -> torch.Tensor:
    """Mean over ``side x side`` windows at every valid position (separable)."""
    if side == 1:
        return x
    return F.avg_pool2d(F.avg_pool2d(x, (side, 1), stride=1), (1, side), stride=1)


def _coarseness_candidates(half: torch.Tensor, max_k: int, padded: tuple[int, int]) -> torch.Tensor:
    """``max(|E_k,h|, |E_k,v|)`` for k = 1..K at the corners of the 4 px cells: ``(B, K, H/4, W/4)``.

    ``half`` is the 2x2 block mean of the image, ``padded`` the image size (px). ``E_k`` compares two
    ``2^k`` px windows, i.e. whole blocks of the half- (k <= 2) or quarter-resolution image. A
    candidate whose windows leave the image is invalid, as in the reference: it is pushed below 0 so
    that the arg-max ignores it.
    """
    quarter = F.avg_pool2d(half, 2)
    size = (quarter.shape[-2], quarter.shape[-1])
    # One static padding per level keeps every slice below in range for any image size (no
    # shape-dependent branch in the exported graph); what it adds is masked.
    levels = {2: (half, 2 * 2 + 2), 4: (quarter, 2 * 2 ** (max_k - 2) + 1)}
    levels = {b: (F.pad(x, (p, p, p, p), mode="replicate"), p) for b, (x, p) in levels.items()}
    raw, spans = [], []
    for k in range(1, max_k + 1):
        half_px = 2 ** (k - 1)
        b = 2 if k <= 2 else 4  # the coarsest level whose blocks tile the windows
        level, pad = levels[b]
        m, step = 2 * half_px // b, _COARSENESS_STEP // b
        ortho = half_px // b  # the orthogonal window starts at the sample (k = 1) or 2^(k-1) px before it
        box = _box(level, m)  # box[r, c] = mean of level rows r..r+m-1, cols c..c+m-1 (padded)

        def at(r0: int, c0: int) -> torch.Tensor:
            # box[pad + step i - r0, pad + step j - c0]: the window starting r0 (c0) blocks before sample i (j)
            r, c = pad - r0, pad - c0
            return box[..., r : r + step * size[0] : step, c : c + step * size[1] : step]

        raw += [at(ortho, 0) - at(ortho, m), at(0, ortho) - at(m, ortho)]
        # (row start before the sample, row span, col start, col span) in px, for E_h then E_v.
        spans += [
            (ortho * b, 2 * half_px, 2 * half_px, 4 * half_px),
            (2 * half_px, 4 * half_px, ortho * b, 2 * half_px),
        ]
    e = torch.cat(raw, dim=1).abs()
    span = torch.tensor(spans, dtype=e.dtype, device=e.device)  # (2K, 4)
    # Invalid candidates lose by a margin beyond any temperature: a penalty of 2 per axis whose
    # windows leave the image (E <= 1), 1 for k = 1 so that a sample without any valid candidate
    # still gets the smallest scale.
    penalty = torch.tensor([1.0, 1.0] + [2.0] * (2 * max_k - 2), dtype=e.dtype, device=e.device).view(-1, 1)

    def outside(count: int, start: torch.Tensor, extent: torch.Tensor, length: int) -> torch.Tensor:
        first = torch.arange(count, device=e.device, dtype=e.dtype) * _COARSENESS_STEP - start[:, None]
        return ((first < 0) | (first + extent[:, None] > length)).to(e.dtype) * penalty  # (2K, count)

    e = e - outside(size[0], span[:, 0], span[:, 1], padded[0])[:, :, None]
    e = e - outside(size[1], span[:, 2], span[:, 3], padded[1])[:, None, :]
    # The arg-max over (k, direction) is the arg-max over k of the larger direction.
    return torch.maximum(e[:, 0::2], e[:, 1::2])


def _soft_best_scale(e: torch.Tensor, temperature: float) -> torch.Tensor:
    """Soft ``S_best = 2^k*`` (px) from the candidates ``e`` ``(B, K, h, w)`` of k = 1..K: ``(B, 1, h, w)``.

    The arg-max over k made soft: scale k gets the weight ``(1 - (E_max - E_k) / temperature)_+^2``,
    so the best scale has weight 1 and a scale within ``temperature`` of it a share (a polynomial
    kernel rather than a softmax: onnxruntime's Exp is slow, and this is exact beyond the temperature).
    """
    p = F.relu(1.0 - (e.amax(dim=1, keepdim=True) - e) * (1.0 / temperature))
    p = p * p
    num, den = p[:, 0:1] * 2.0, p[:, 0:1]
    for k in range(1, e.shape[1]):
        num, den = num + p[:, k : k + 1] * 2.0 ** (k + 1), den + p[:, k : k + 1]
    return num / den


def _prewitt_diagonal(g: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """Prewitt ``dH, dV`` (0..1 grey scale) of two pixels per 2x2 block of an even-sized image.

    A = ``(2i+1, 2j+1)`` and B = ``(2i, 2j)``, the diagonal of block (i, j): four ``(B, 1, H/2, W/2)``
    maps ``dh_a, dv_a, dh_b, dv_b``, zero where the 3x3 neighbourhood leaves the image. Strided
    3x1 / 1x3 means read the full-resolution image once each; the rest is at half resolution.
    """
    # A: 3-row means at even columns / 3-column means at even rows, anchored at rows (cols) 2i..2i+2.
    cols, rows = F.avg_pool2d(g, (3, 1), stride=2), F.avg_pool2d(g, (1, 3), stride=2)
    dh_a = F.pad(3.0 * (cols[..., :, 1:] - cols[..., :, :-1]), (0, 1, 0, 1))
    dv_a = F.pad(3.0 * (rows[..., :-1, :] - rows[..., 1:, :]), (0, 1, 0, 1))
    # B: the same one pixel up and left (rows / cols 2i-1..2i+1); its first row / column has no neighbour.
    g = F.pad(g, (1, 0, 1, 0))
    cols, rows = F.avg_pool2d(g, (3, 1), stride=2), F.avg_pool2d(g, (1, 3), stride=2)
    dh_b = F.pad(3.0 * (cols[..., 1:, 2:] - cols[..., 1:, 1:-1]), (1, 0, 1, 0))
    dv_b = F.pad(3.0 * (rows[..., 1:-1, 1:] - rows[..., 2:, 1:]), (1, 0, 1, 0))
    return dh_a, dv_a, dh_b, dv_b


def _edge_vectors(
    dh: torch.Tensor, dv: torch.Tensor, cfg: FeatureConfig
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Soft edge weight w and the doubled-angle vector ``(cos 2theta, sin 2theta)`` of each sample.

    ``theta = atan(dV/dH) + pi/2``, so ``cos 2theta = (dV^2 - dH^2) / |g|^2`` and
    ``sin 2theta = -2 dH dV / |g|^2``. w is the threshold ``|dG| >= t`` (0..255 scale) made a sigmoid.
    """
    mag = dh.abs() + dv.abs()  # 2 |dG| on the 0..1 scale
    w = torch.sigmoid(mag * (127.5 / cfg.edge_softness) - cfg.edge_threshold / cfg.edge_softness)
    hh, vv = dh * dh, dv * dv
    inv = 1.0 / (hh + vv).clamp_min(_TINY)
    return w, (vv - hh) * inv, dh * dv * (-2.0 * inv)


def _line_pairs(w: torch.Tensor, c2: torch.Tensor, s2: torch.Tensor, distance: int) -> torch.Tensor:
    """Pair sums of the line-likeness on the 4 px sample grid: ``(B, 2, h, w)`` = (cosine sum, pair weight).

    ``w, c2, s2``: ``(B, C, h, w)``, C independent sample sets (summed). Each edge pixel p pairs with its
    two partners ``p +- o_k`` at ``distance`` px along its edge direction, taken in 4 directions phi_k
    (0, 45, 90, 135 degrees; one sample on the axes for d = 4 and one diagonal sample): weighted by
    p's share of phi_k, ``relu(cos 2(theta - phi_k))^2`` (the four shares sum to 1), a pair adds
    ``w_p w_q (cos 2theta_p cos 2theta_q + sin 2theta_p sin 2theta_q)`` = ``w_p w_q cos 2(theta_p - theta_q)``
    and ``w_p w_q``. theta = 0 runs along +x, 90 degrees up (rows decrease).
    """
    c = w.shape[1]
    ax = max(1, round(distance / _COARSENESS_STEP))
    dg = max(1, round(distance / (_COARSENESS_STEP * math.sqrt(2))))
    offsets = ((0, ax), (-dg, dg), (-ax, 0), (-dg, -dg))  # (rows, cols) for phi = 0, 45, 90, 135 deg
    vec = torch.cat([w, w * c2, w * s2], dim=1)  # (B, 3C, h, w)
    shares = F.relu(torch.cat([c2, s2, -c2, -s2], dim=1))  # cos 2(theta - phi_k), clipped
    shares = shares * shares
    h, wd = vec.shape[-2], vec.shape[-1]
    r = max(ax, dg)
    padded = F.pad(vec, (r, r, r, r))
    total = None
    for k, (dy, dx) in enumerate(offsets):
        partner = (
            padded[..., r + dy : r + dy + h, r + dx : r + dx + wd]
            + padded[..., r - dy : r - dy + h, r - dx : r - dx + wd]
        )
        share = shares[:, k * c : (k + 1) * c]
        # (w_q, w_q cos 2theta_q, w_q sin 2theta_q) against (1, cos 2theta_p, sin 2theta_p), weighted by w_p share_k(p)
        part = torch.cat(
            [partner[:, :c] * share, (partner[:, c : 2 * c] * c2 + partner[:, 2 * c :] * s2) * share], dim=1
        )
        total = part if total is None else total + part
    total = total * torch.cat([w, w], dim=1)  # the weight w_p of the pixel itself
    return torch.cat([total[:, c:].sum(dim=1, keepdim=True), total[:, :c].sum(dim=1, keepdim=True)], dim=1)


def _to_blocks(x: torch.Tensor, cell: int, stride: int) -> torch.Tensor:
    """Block means at ``stride`` of a map on a grid of ``cell`` px cells (both aligned at pixel 0)."""
    if stride % cell == 0:
        return block_mean(x, stride // cell)
    return block_mean(F.interpolate(x, scale_factor=cell, mode="nearest"), stride)


def _subwindow_maps(blocks: torch.Tensor, n: int, m: int) -> tuple[torch.Tensor, list[int]]:
    """Means over ``ns x ns`` blocks (``ns = n // m``) at every offset, and the offsets of the sub-windows.

    Cell i's window covers blocks ``i - (n-1)//2 .. i + n//2`` (as in
    :func:`~litchi_torch.features.pooling.window_mean`, edge blocks repeated); its ``m x m``
    sub-windows are the returned map at rows / columns ``i + o`` for the offsets o, i.e. starting
    ``o`` blocks into the window (``o = round(p (n - ns) / (m - 1))``, p = 0..m-1).
    """
    ns = n // m
    a, c = (n - 1) // 2, n // 2
    sub = _box(F.pad(blocks, (a, c, a, c), mode="replicate"), ns)
    return sub, [round(p * (n - ns) / (m - 1)) for p in range(m)]


def _offset_mean(x: torch.Tensor, offsets: list[int], size: tuple[int, int]) -> torch.Tensor:
    """Mean of ``x[i + o, j + q]`` over all offset pairs (o, q): ``(B, C, *size)`` (separable)."""
    rows = sum(x[..., o : o + size[0], :] for o in offsets)
    return sum(rows[..., q : q + size[1]] for q in offsets) * (1.0 / len(offsets) ** 2)


def _window_features(stats: torch.Tensor, crs: torch.Tensor, cfg: FeatureConfig) -> torch.Tensor:
    """Coarseness, contrast, directionality, line-likeness ``(N, 4, h, w)`` from window means.

    ``stats``: ``(N, 11, h, w)`` = means of d, d^2, d^3, d^4 | w, w c2, w s2, w c4, w s4 / 2 | pair cos,
    pair weight. ``crs``: the window mean of S_best, ``(N, 1, h, w)``.
    """
    m1, m2, m3, m4 = stats[:, 0:1], stats[:, 1:2], stats[:, 2:3], stats[:, 3:4]
    m11 = m1 * m1
    var = (m2 - m11).clamp_min(_TINY)
    mu4 = torch.maximum(m4 - 4.0 * m1 * m3 + 6.0 * m11 * m2 - 3.0 * m11 * m11, var * var)  # alpha4 >= 1
    n = cfg.contrast_power
    inv_alpha4 = var * var / mu4
    # sigma / alpha4^n; the fourth root as two square roots (onnxruntime's Pow is slow).
    con = 255.0 * torch.sqrt(var) * (torch.sqrt(torch.sqrt(inv_alpha4)) if n == 0.25 else inv_alpha4**n)
    inv_w = 1.0 / (stats[:, 4:5] + _EDGE_EPS)
    c2, s2, c4, s4 = stats[:, 5:6], stats[:, 6:7], stats[:, 7:8], stats[:, 8:9]
    r2 = torch.sqrt((c2 * c2 + s2 * s2).clamp_min(_TINY)) * inv_w
    r4 = torch.sqrt((c4 * c4 + 4.0 * s4 * s4).clamp_min(_TINY)) * inv_w  # s4 holds w sin 4theta / 2
    lin = stats[:, 9:10] / (stats[:, 10:11] + _EDGE_EPS)
    return torch.cat([crs, con, torch.maximum(r2, r4), lin], dim=1)


def tamura_features(grey: torch.Tensor, cfg: FeatureConfig | None = None) -> torch.Tensor:
    """The six Tamura texture features of every window on the feature grid.

    Args:
        grey: ``(B, 1, H, W)`` grey image in [0, 1] (the mean of R, G, B), H and W at least ``cfg.window``.
        cfg: feature configuration (window, stride, Tamura constants); default :class:`FeatureConfig`.

    Returns:
        ``(B, 6, ceil(H/s), ceil(W/s))``: coarseness (px, 2..2^K), contrast (grey levels on the 0..255
        scale, 0..127.5), directionality (0..1), line-likeness (-1..1), regularity (about 0..1),
        roughness (coarseness + contrast). Cell (i, j) is the window of
        :func:`~litchi_torch.features.pooling.window_mean`; a ``window x window`` patch's own
        features are at its centre cell :func:`~litchi_torch.features.pooling.patch_cell_index`.

    Raises:
        InputError: ``grey`` is not ``(B, 1, H, W)`` floating, is smaller than the window, holds NaN /
            inf or values outside [0, 1].
        ConfigError: the window holds fewer strides than regularity sub-windows.

    Example:
        >>> x = torch.rand(1, 1, 48, 64)
        >>> tamura_features(x).shape
        torch.Size([1, 6, 12, 16])
    """
    cfg = cfg or FeatureConfig()
    _check_config(cfg)
    check_image_tensor(grey, channels=1, min_size=cfg.window, name="grey")
    s, n, m, k = cfg.stride, cfg.window // cfg.stride, cfg.regularity_subwindows, cfg.coarseness_max_k
    height, width = grey.shape[-2], grey.shape[-1]
    size = ((height + s - 1) // s, (width + s - 1) // s)
    # One replicate padding up to a multiple of the stride and of 4 px: every later block is whole,
    # and block_mean never pads (its own padding would be frozen at the traced size on export).
    unit = math.lcm(s, _COARSENESS_STEP)
    padded = (unit * ((height + unit - 1) // unit), unit * ((width + unit - 1) // unit))
    g = F.pad(grey, (0, padded[1] - width, 0, padded[0] - height), mode="replicate")

    # Coarseness on the 4 px grid, over all scales (the window) and those that fit a sub-window.
    half = F.avg_pool2d(g, 2)
    e = _coarseness_candidates(half, k, padded)
    k_sub = min(k, max(1, int(math.log2(cfg.window // m)) - 1))  # 2^(k+1) px must fit a sub-window
    tau = cfg.coarseness_temperature
    scales = torch.cat([_soft_best_scale(e, tau), _soft_best_scale(e[:, :k_sub], tau)], dim=1)

    # Directionality on the half grid (two pixels per 2x2 block), line-likeness on the 4 px grid.
    dh_a, dv_a, dh_b, dv_b = _prewitt_diagonal(g)
    w_a, c_a, s_a = _edge_vectors(dh_a, dv_a, cfg)
    w_b, c_b, s_b = _edge_vectors(dh_b, dv_b, cfg)
    direction = []
    for w, c2, s2 in ((w_a, c_a, s_a), (w_b, c_b, s_b)):
        wc2, ws2 = w * c2, w * s2
        direction.append([w, wc2, ws2, wc2 * c2 - ws2 * s2, wc2 * s2])  # w (1, cos, sin 2t, cos 4t, sin 4t / 2)
    direction = _to_blocks(torch.cat([a + b for a, b in zip(*direction)], dim=1), 2, s)
    # The A pixels (4i+1, 4j+1) of the 4 px cells.
    lines = _line_pairs(w_a[..., ::2, ::2], c_a[..., ::2, ::2], s_a[..., ::2, ::2], cfg.line_distance)

    moments = _moment_blocks(g, half, s)
    quarter = _to_blocks(torch.cat([lines, scales], dim=1), _COARSENESS_STEP, s)
    # Channels: 4 moments, 5 direction, 2 lines | S_best over all scales, over the sub-window scales.
    blocks = torch.cat([moments, direction, quarter], dim=1)[..., : size[0], : size[1]]

    # Features of every sub-window position once; a cell's m x m sub-windows are shifts of them.
    sub, offsets = _subwindow_maps(blocks, n, m)
    sub_feats = _window_features(sub[:, :11], sub[:, 12:13], cfg)
    if n % m == 0:  # the sub-windows tile the window
        whole = _offset_mean(sub[:, :12], offsets, size)
    else:
        whole = window_mean(blocks[:, :12], cfg.window, s, blocks=True)
    feats = _window_features(whole[:, :11], whole[:, 11:12], cfg)
    ranges = torch.tensor(
        [
            2.0**k,
            REGULARITY_RANGES["contrast"],
            REGULARITY_RANGES["directionality"],
            REGULARITY_RANGES["line_likeness"],
        ],
        dtype=grey.dtype,
        device=grey.device,
    ).view(1, 4, 1, 1)
    sub_feats = sub_feats / ranges
    moments2 = _offset_mean(torch.cat([sub_feats, sub_feats * sub_feats], dim=1), offsets, size)
    var = (moments2[:, 4:] - moments2[:, :4] * moments2[:, :4]).clamp_min(_TINY)
    regularity = 1.0 - REGULARITY_R * torch.sqrt(var).sum(dim=1, keepdim=True)
    return torch.cat([feats, regularity, feats[:, 0:1] + feats[:, 1:2]], dim=1)


class TamuraTexture(torch.nn.Module):
    """Module form of :func:`tamura_features`: ``(B, 1, H, W)`` grey in [0, 1] to ``(B, 6, h, w)``.

    Args:
        cfg: feature configuration; default :class:`FeatureConfig`.

    Example:
        >>> TamuraTexture()(torch.rand(2, 1, 40, 40)).shape
        torch.Size([2, 6, 10, 10])
    """

    def __init__(self, cfg: FeatureConfig | None = None) -> None:
        super().__init__()
        self.cfg = cfg or FeatureConfig()
        _check_config(self.cfg)

    def forward(self, grey: torch.Tensor) -> torch.Tensor:
        return tamura_features(grey, self.cfg)
