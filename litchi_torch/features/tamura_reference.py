"""The exact Tamura (1978) texture features of one grey patch, in plain numpy: the TEST REFERENCE.

Tamura, Mori and Yamawaki, "Textural features corresponding to visual perception", IEEE Trans.
SMC-8(6):460-473, 1978 (formulas restated in ``docs/TECH_NOTES.md`` section 1). The paper (Wang et al.
2017, section 2.4.1) computes the six features on 40x40 patches; the per-pixel approximations in
:mod:`litchi_torch.features.texture` are tested against this module. It favours clarity over speed
(whole-array numpy per scale, Python loops over edge pixels) and is not used by the library.

The 1978 text leaves several choices open and public implementations disagree on all of them
(TECH_NOTES 1.7). Ours, pinned here:

Scale and borders
    Grey values on the 0..255 scale (uint8 or float; multiply [0, 1] images by 255). Nothing is
    padded: a quantity is evaluated only where every pixel it needs lies inside the patch.

Coarseness ``F_crs`` (px)
    Scales k = 1..K (K = ``max_k``, default 5): ``A_k`` is the mean over the ``2^k x 2^k`` window
    rows ``[y - 2^(k-1), y + 2^(k-1))`` x cols ``[x - 2^(k-1), x + 2^(k-1))``;
    ``E_k,h(x, y) = |A_k(x + 2^(k-1), y) - A_k(x - 2^(k-1), y)|`` compares the two non-overlapping
    windows left and right of (x, y), ``E_k,v`` those above and below. A candidate (k, direction)
    is valid at a pixel only if both of its windows lie inside the patch (so a 40x40 patch never uses
    k = 5, and k = 4 only near its centre). ``S_best = 2^k*`` with (k*, direction) the arg-max of E
    over the valid candidates (ties: the smallest k, horizontal first). ``F_crs`` is the mean of
    ``S_best`` over the pixels with at least one valid candidate.

Contrast ``F_con`` (grey levels)
    ``sigma / alpha4^n`` with population variance ``sigma^2``, ``alpha4 = mu4 / sigma^4`` (kurtosis,
    not excess), n = 1/4; 0 for a constant patch.

Directionality ``F_dir`` (about [0, 1])
    Prewitt correlation kernels ``H = [[-1, 0, 1]] * 3`` rows and ``V = [[1, 1, 1], [0, 0, 0],
    [-1, -1, -1]]`` (unnormalised, as in ``cv2.filter2D``) on the pixels whose 3x3 neighbourhood lies
    in the patch. ``|dG| = (|dH| + |dV|) / 2``, ``theta = atan(dV / dH) + pi / 2`` in [0, pi)
    (dH = 0 gives pi, i.e. bin 0). Edge pixels: ``|dG| >= t`` (t = 12). Histogram of n = 16 bins,
    bin ``b`` centred at ``phi_b = b pi / n`` and covering ``[(2b - 1) pi / 2n, (2b + 1) pi / 2n)``;
    it is circular (period pi) and normalised to sum 1.
    Peaks: circular local maxima (a plateau counts once, at its first bin) whose prominence is at
    least half their height: walking each way from the peak to the first bin at least as high, the
    higher of the two lowest bins passed is at most half the peak (valley-to-peak ratio <= 0.5).
    The first global maximum is always a peak.
    ``w_p``: the bins between the valleys (minimum bins) that separate peak p from its neighbouring
    peaks; a valley bin belongs to the peak before it (counter-clockwise). With one peak, ``w_p`` is
    the whole circle. ``F_dir = 1 - r n_p sum_p sum_{phi in w_p} d(phi, phi_p)^2 H_D(phi)`` with the
    circular distance d (at most pi / 2) and ``r = 1 / mean_b d(phi_b, phi_0)^2``, so that a
    single-bin histogram gives 1 and a uniform one 0. No edge pixel: 0.

Line-likeness ``F_lin`` ([-1, 1])
    For every edge pixel p, its two partners at distance d = 4 along its edge direction theta,
    ``q = p +- (round(d cos theta), -round(d sin theta))`` (x right, rows down; theta measured with
    y up), are looked up; each partner that lies where the gradient is defined and is itself an edge
    pixel adds 1 to ``P_Dd(i, j)`` (i, j the direction bins of p and q; both directions are counted,
    so P is symmetric). ``F_lin = sum_ij P(i, j) cos((i - j) 2 pi / n) / sum_ij P(i, j)``;
    0 without pairs.

Regularity ``F_reg`` (about [0, 1])
    The patch is split into ``m x m`` sub-windows (m = 2; boundaries at ``round(i H / m)``); each gets
    its own F_crs, F_con, F_dir, F_lin by the rules above; sigma_f is their population std over the
    sub-windows. Each is divided by the width of its feature's range, ``R = (2^K, 127.5, 1, 2)``
    (px, grey levels, -, -), so every term is at most 1/2, and
    ``F_reg = 1 - r sum_f sigma_f / R_f`` with ``r = 1/2`` (1 = perfectly regular, 0 = worst).

Roughness ``F_rgh``
    ``F_crs + F_con``, the raw sum of Tamura (px + grey levels).
"""

from __future__ import annotations

import math

import numpy as np

__all__ = [
    "REGULARITY_RANGES",
    "REGULARITY_R",
    "tamura_reference",
    "coarseness",
    "contrast",
    "prewitt",
    "direction_bins",
    "directionality",
    "line_likeness",
    "regularity",
]

#: Widths of the value ranges of crs (per max_k: 2^K), con, dir, lin used to normalise the regularity.
REGULARITY_RANGES = {"contrast": 127.5, "directionality": 1.0, "line_likeness": 2.0}
#: r of F_reg = 1 - r * sum(sigma_f / R_f).
REGULARITY_R = 0.5
_PEAK_VALLEY_RATIO = 0.5


def _as_grey(patch: np.ndarray) -> np.ndarray:
    g = np.asarray(patch, dtype=np.float64)
    if g.ndim != 2:
        raise ValueError(f"the reference takes one 2-D grey patch, got shape {g.shape}")
    return g


def _box_means(ii: np.ndarray, r0: np.ndarray, r1: np.ndarray, c0: np.ndarray, c1: np.ndarray) -> np.ndarray:
    """Means over rows [r0, r1) x cols [c0, c1) from an integral image with a zero first row/col."""
    area = (r1 - r0) * (c1 - c0)
    return (ii[r1, c1] - ii[r0, c1] - ii[r1, c0] + ii[r0, c0]) / area


def coarseness(patch: np.ndarray, max_k: int = 5) -> float:
    """F_crs (px): the mean best scale ``S_best`` (module docstring)."""
    g = _as_grey(patch)
    h_, w_ = g.shape
    ii = np.zeros((h_ + 1, w_ + 1))
    ii[1:, 1:] = g.cumsum(0).cumsum(1)
    y, x = np.mgrid[0:h_, 0:w_]
    best_e = np.full((h_, w_), -np.inf)
    best_s = np.zeros((h_, w_))
    for k in range(1, max_k + 1):
        half = 2 ** (k - 1)
        # (rows, cols) of the two windows for each direction: horizontal = left/right, vertical = up/down.
        layouts = (
            ((y - half, y + half, x - 2 * half, x), (y - half, y + half, x, x + 2 * half)),
            ((y - 2 * half, y, x - half, x + half), (y, y + 2 * half, x - half, x + half)),
        )
        for a, b in layouts:
            # a is the left / upper window, b the right / lower one: both inside the patch.
            valid = (a[0] >= 0) & (a[2] >= 0) & (b[1] <= h_) & (b[3] <= w_)
            e = np.full((h_, w_), -np.inf)
            if valid.any():
                sel = [v[valid] for v in a], [v[valid] for v in b]
                e[valid] = np.abs(_box_means(ii, *sel[1]) - _box_means(ii, *sel[0]))
            better = e > best_e  # strict: ties keep the smaller k / the horizontal direction
            best_e = np.where(better, e, best_e)
            best_s = np.where(better, float(2**k), best_s)
    has = np.isfinite(best_e)
    return float(best_s[has].mean()) if has.any() else 0.0


def contrast(patch: np.ndarray, power: float = 0.25) -> float:
    """F_con (grey levels) = sigma / alpha4^n (module docstring)."""
    g = _as_grey(patch)
    d = g - g.mean()
    var = float(np.mean(d**2))
    if var <= 0.0:
        return 0.0
    alpha4 = float(np.mean(d**4)) / var**2
    return math.sqrt(var) / alpha4**power


def prewitt(patch: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(dH, dV)`` on the ``(H - 2, W - 2)`` interior: the correlation with the Prewitt kernels."""
    g = _as_grey(patch)
    vs = g[:-2] + g[1:-1] + g[2:]  # three-row sums
    hs = g[:, :-2] + g[:, 1:-1] + g[:, 2:]  # three-column sums
    dh = vs[:, 2:] - vs[:, :-2]
    dv = hs[:-2] - hs[2:]  # top row minus bottom row
    return dh, dv


def direction_bins(dh: np.ndarray, dv: np.ndarray, bins: int = 16) -> tuple[np.ndarray, np.ndarray]:
    """``(theta, bin)`` of each pixel: theta = atan(dV/dH) + pi/2 in [0, pi], bin in 0..n-1."""
    with np.errstate(divide="ignore", invalid="ignore"):
        theta = np.arctan(dv / dh) + math.pi / 2
    theta = np.where(dh == 0, math.pi, theta)
    code = np.floor(theta * bins / math.pi + 0.5).astype(int) % bins
    return theta, code


def _edges(g: np.ndarray, threshold: float, bins: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    dh, dv = prewitt(g)
    theta, code = direction_bins(dh, dv, bins)
    edge = (np.abs(dh) + np.abs(dv)) / 2.0 >= threshold
    return edge, theta, code


def _circ_dist(a: np.ndarray | int, b: int, bins: int) -> np.ndarray:
    d = np.abs(np.asarray(a) - b) % bins
    return np.minimum(d, bins - d) * (math.pi / bins)


def _peaks(hist: np.ndarray) -> list[int]:
    """Peak bins of a circular histogram, in increasing order (module docstring)."""
    n = len(hist)
    if np.all(hist == hist[0]):
        return [0]
    top = int(np.argmax(hist))  # the first global maximum is always a peak
    peaks = []
    for p in range(n):
        if hist[p] <= hist[p - 1]:
            continue  # not the first bin of a rise
        end = p
        while hist[(end + 1) % n] == hist[p]:
            end += 1  # a plateau counts once, at its first bin
        if hist[(end + 1) % n] > hist[p]:
            continue  # a shoulder, not a maximum
        # Prominence: walk each way until a bin at least as high; the valley is the lowest bin passed.
        valleys = []
        for start, step in ((p, -1), (end, 1)):
            low, i = hist[p], start
            for _ in range(n - 1):
                i = (i + step) % n
                if hist[i] >= hist[p]:
                    break
                low = min(low, hist[i])
            valleys.append(low)
        plateau = {(p + i) % n for i in range(end - p + 1)}
        if top in plateau or max(valleys) <= _PEAK_VALLEY_RATIO * hist[p]:
            peaks.append(p % n)
    return sorted(peaks)


def _peak_ranges(hist: np.ndarray, peaks: list[int]) -> list[list[int]]:
    """The bins ``w_p`` of each peak: split at the minimum bin between consecutive peaks."""
    n = len(hist)
    if len(peaks) == 1:
        return [list(range(n))]
    ranges: list[list[int]] = [[] for _ in peaks]
    for idx, p in enumerate(peaks):
        q = peaks[(idx + 1) % len(peaks)]
        span = [(p + s) % n for s in range(1, (q - p) % n)]  # bins strictly between p and the next peak
        ranges[idx].append(p)
        if not span:
            continue
        valley = span[int(np.argmin(hist[span]))]  # the first minimum
        cut = span.index(valley) + 1  # the valley bin goes with p
        ranges[idx].extend(span[:cut])
        ranges[(idx + 1) % len(peaks)].extend(span[cut:])
    return ranges


def directionality(patch: np.ndarray, bins: int = 16, threshold: float = 12.0) -> float:
    """F_dir: multi-peak sharpness of the edge-direction histogram (module docstring)."""
    edge, _, code = _edges(_as_grey(patch), threshold, bins)
    if not edge.any():
        return 0.0
    hist = np.bincount(code[edge], minlength=bins).astype(np.float64)
    hist /= hist.sum()
    r = 1.0 / float(np.mean(_circ_dist(np.arange(bins), 0, bins) ** 2))
    peaks = _peaks(hist)
    spread = 0.0
    for p, w in zip(peaks, _peak_ranges(hist, peaks)):
        w = np.asarray(w)
        spread += float(np.sum(_circ_dist(w, p, bins) ** 2 * hist[w]))
    return 1.0 - r * len(peaks) * spread


def line_likeness(patch: np.ndarray, bins: int = 16, threshold: float = 12.0, distance: int = 4) -> float:
    """F_lin: direction co-occurrence at ``distance`` along the edge direction (module docstring)."""
    edge, theta, code = _edges(_as_grey(patch), threshold, bins)
    h_, w_ = edge.shape
    cooc = np.zeros((bins, bins))
    for r, c in zip(*np.nonzero(edge)):
        dx = int(round(distance * math.cos(theta[r, c])))
        dy = -int(round(distance * math.sin(theta[r, c])))  # theta is measured with y up
        for sgn in (1, -1):
            rq, cq = r + sgn * dy, c + sgn * dx
            if 0 <= rq < h_ and 0 <= cq < w_ and edge[rq, cq]:
                cooc[code[r, c], code[rq, cq]] += 1.0
    total = cooc.sum()
    if total == 0:
        return 0.0
    i, j = np.mgrid[0:bins, 0:bins]
    return float(np.sum(cooc * np.cos((i - j) * 2.0 * math.pi / bins)) / total)


def regularity(
    patch: np.ndarray,
    subwindows: int = 2,
    max_k: int = 5,
    bins: int = 16,
    threshold: float = 12.0,
    distance: int = 4,
    power: float = 0.25,
) -> float:
    """F_reg = 1 - r * sum_f std_f / R_f over ``subwindows x subwindows`` sub-windows (module docstring)."""
    g = _as_grey(patch)
    h_, w_ = g.shape
    rows = [round(i * h_ / subwindows) for i in range(subwindows + 1)]
    cols = [round(i * w_ / subwindows) for i in range(subwindows + 1)]
    values = []
    for a in range(subwindows):
        for b in range(subwindows):
            sub = g[rows[a] : rows[a + 1], cols[b] : cols[b + 1]]
            values.append(
                (
                    coarseness(sub, max_k),
                    contrast(sub, power),
                    directionality(sub, bins, threshold),
                    line_likeness(sub, bins, threshold, distance),
                )
            )
    std = np.asarray(values).std(axis=0)
    ranges = np.array(
        [
            2.0**max_k,
            REGULARITY_RANGES["contrast"],
            REGULARITY_RANGES["directionality"],
            REGULARITY_RANGES["line_likeness"],
        ]
    )
    return float(1.0 - REGULARITY_R * np.sum(std / ranges))


def tamura_reference(
    patch: np.ndarray,
    max_k: int = 5,
    bins: int = 16,
    threshold: float = 12.0,
    distance: int = 4,
    subwindows: int = 2,
    power: float = 0.25,
) -> dict[str, float]:
    """All six Tamura features of one grey patch (0..255 scale), by the rules of the module docstring.

    Args:
        patch: ``(H, W)`` grey values on the 0..255 scale (uint8 or float).
        max_k: K, the largest coarseness scale (windows 2^1..2^K px).
        bins: n, direction histogram bins.
        threshold: t, edge threshold on |dG| (0..255 scale).
        distance: d, the line-likeness co-occurrence distance (px).
        subwindows: m, sub-windows per side for the regularity.
        power: n of the contrast, sigma / alpha4^n.

    Returns:
        ``{"coarseness", "contrast", "directionality", "line_likeness", "regularity", "roughness"}``.
    """
    crs = coarseness(patch, max_k)
    con = contrast(patch, power)
    return {
        "coarseness": crs,
        "contrast": con,
        "directionality": directionality(patch, bins, threshold),
        "line_likeness": line_likeness(patch, bins, threshold, distance),
        "regularity": regularity(patch, subwindows, max_k, bins, threshold, distance, power),
        "roughness": crs + con,
    }
