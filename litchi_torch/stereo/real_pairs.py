"""The matcher on real stereo pairs with ground-truth disparity: fruit-sized boxes placed on them.

The synthetic scenes cannot say how matching settings (channel, blur, checks) fare on real texture
and real light, so they are chosen here: on rectified real pairs with known disparity (Middlebury
2001 and 2003, KITTI 2012), boxes of fruit size are placed where the truth is known and the view
is textured, and each box is matched by the runtime's matcher
(:func:`~litchi_torch.stereo.matching.match_clusters`, with the configured channel, blur,
row slack and checks) along its rows, as a cluster box is. A box is **flat** when the disparity
inside it varies little (one object at one depth: what a whole fruit is) and an **edge** when it
straddles a depth edge (a fruit half hidden by a leaf in front); its truth is the disparity at
its centre; **any** boxes are drawn among all textured places, whatever their spread. Boxes are
placed where the whole search lies inside the right view.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from litchi_torch.config import Config
from litchi_torch.errors import DataError, InputError
from litchi_torch.io import read_image
from litchi_torch.stereo.channels import matching_views
from litchi_torch.stereo.matching import match_clusters

__all__ = [
    "REAL_PAIRS",
    "PlacedBox",
    "RealPair",
    "check_matcher",
    "load_real_pair",
    "place_boxes",
    "summarise",
    "visible_in_right",
]


@dataclass(frozen=True)
class RealPair:
    """Where one real pair lies under the stereo data folder and how its truth is stored.

    Attributes:
        folder: its folder. left, right, truth: file names in it (truth aligned with ``left``).
        scale: stored value per px of disparity (0 = unknown).
        bounds: optional ``.npy`` of ``[[x_min, x_max], [y_min, y_max]]``: the region that is scored.
        right_truth: optional disparity of the right view (same scale), which tells the left
            pixels that the right view cannot see.
    """

    folder: str
    left: str
    right: str
    truth: str
    scale: float
    bounds: str | None = None
    right_truth: str | None = None


#: The real pairs of the shared stereo folder, by name.
REAL_PAIRS: dict[str, RealPair] = {
    "tsukuba": RealPair("middlebury2001_tsukuba", "im3.png", "im4.png", "disp3.pgm", 16.0),
    "venus": RealPair("middlebury2001_venus", "im2.png", "im6.png", "disp2.pgm", 8.0),
    "cones": RealPair(
        "middlebury2003_cones", "im2.png", "im6.png", "disp2.pgm", 4.0, "cones_02_bounds_rob501.npy", "disp6.pgm"
    ),
    "teddy": RealPair(
        "middlebury2003_teddy", "im2.png", "im6.png", "disp2.pgm", 4.0, "teddy_02_bounds_rob501.npy", "disp6.pgm"
    ),
    "kitti": RealPair(
        "kitti2012_000070",
        "colored_0/000070_10.png",
        "colored_1/000070_10.png",
        "disp_noc/000070_10.png",
        256.0,
        "kitti_070_bounds.npy",
    ),
}


def _read_disparity(path: Path, scale: float) -> np.ndarray:
    raw = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if raw is None:
        raise DataError(f"no ground-truth disparity at {path}")
    return raw.astype(np.float32) / np.float32(scale)


def visible_in_right(truth: np.ndarray, right_truth: np.ndarray, tolerance_px: float = 1.0) -> np.ndarray:
    """Left pixels whose match the right view sees: bool ``(H, W)``.

    Left pixel x of disparity d lands on right pixel x - d; it is seen there when the right view's
    disparity at that pixel is known and within ``tolerance_px`` of d (else something nearer hides
    it: Middlebury's occlusion test, whose complement its "nonocc" scores use).
    """
    h, w = truth.shape
    ys, xs = np.mgrid[:h, :w]
    xr = np.rint(xs - truth).astype(int)
    inside = (truth > 0) & (xr >= 0) & (xr < w)
    there = np.zeros(truth.shape, np.float32)
    there[inside] = right_truth[ys[inside], xr[inside]]
    return inside & (there > 0) & (np.abs(there - truth) <= tolerance_px)


def load_real_pair(
    root: str | Path, name: str, visible_only: bool = False
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """One real pair of :data:`REAL_PAIRS` under the stereo folder ``root``.

    With ``visible_only`` the truth is unknown (0) at left pixels the right view cannot see
    (:func:`visible_in_right`, where the pair has the right view's truth; KITTI's non-occluded
    truth already is), so boxes are only placed on points that have a match.

    Returns:
        ``(left, right, truth, scored)``: uint8 ``(H, W, 3)`` RGB views, float32 ``(H, W)``
        disparity of the left view (px, 0 = unknown) and the bool ``(H, W)`` region that is scored.

    Raises:
        InputError: ``name`` is not a known pair. DataError: a file is missing or unreadable.
    """
    if name not in REAL_PAIRS:
        raise InputError(f"unknown real stereo pair {name!r}; known: {', '.join(REAL_PAIRS)}")
    spec = REAL_PAIRS[name]
    folder = Path(root) / spec.folder
    truth = _read_disparity(folder / spec.truth, spec.scale)
    if visible_only and spec.right_truth is not None:
        truth = np.where(visible_in_right(truth, _read_disparity(folder / spec.right_truth, spec.scale)), truth, 0.0)
        truth = truth.astype(np.float32)
    left, right = read_image(folder / spec.left), read_image(folder / spec.right)
    if left.shape != right.shape or left.shape[:2] != truth.shape:
        raise DataError(f"{folder}: the views and the ground truth differ in size")
    scored = np.ones(truth.shape, bool)
    if spec.bounds is not None:
        (x0, x1), (y0, y1) = np.load(folder / spec.bounds).astype(int)
        scored[:] = False
        scored[y0 : y1 + 1, x0 : x1 + 1] = True
    return left, right, truth, scored


@dataclass(frozen=True)
class PlacedBox:
    """A fruit-sized box on a real pair.

    Attributes:
        box: ``(x1, y1, x2, y2)`` in the left view (px, inclusive).
        truth: the disparity at its centre (px; median of the known values of the central 5x5).
        spread: the 10-90th percentile range of the known disparities inside it (px).
        kind: ``flat`` (spread at most ``flat_px``), ``edge`` (at least ``edge_px``) or ``any``
            (drawn whatever its spread).
    """

    box: tuple[float, float, float, float]
    truth: float
    spread: float
    kind: str


def place_boxes(
    left: np.ndarray,
    truth: np.ndarray,
    scored: np.ndarray,
    sides: Sequence[int],
    per_kind: int,
    max_disparity: int,
    seed: int = 0,
    min_std: float = 8.0,
    flat_px: float = 1.0,
    edge_px: float = 4.0,
) -> list[PlacedBox]:
    """Boxes of each side in ``sides`` (px), up to ``per_kind`` of each kind (flat, edge, any) and
    side, drawn with ``seed`` among the centres on a 4 px grid where: the box lies in the scored
    region with its whole search ``max_disparity`` px to the left (plus the matcher's margin) inside
    the view; the truth is known on at least a fifth of it and at its centre; its grey standard
    deviation is at least ``min_std`` (0..255). Sorted by side, then kind."""
    grey = left.astype(np.float64).mean(axis=2)
    H, W = truth.shape
    rng = np.random.default_rng(seed)
    out: list[PlacedBox] = []
    for side in sides:
        half = side // 2
        margin = max(8, -(-max_disparity // 2))  # the matcher looks past the window's ends (its _MARGIN_SHARE)
        mean = cv2.boxFilter(grey, cv2.CV_64F, (side, side))
        std = np.sqrt(np.maximum(cv2.boxFilter(grey * grey, cv2.CV_64F, (side, side)) - mean**2, 0.0))
        known = cv2.boxFilter((truth > 0).astype(np.float64), cv2.CV_64F, (side, side))
        ys, xs = np.mgrid[half : H - half : 4, half + max_disparity + margin : W - half : 4]
        ok = (std[ys, xs] >= min_std) & (known[ys, xs] >= 0.2) & scored[ys - half, xs - half]
        ok &= scored[np.minimum(ys + half, H - 1), np.minimum(xs + half, W - 1)]
        found: dict[str, list[PlacedBox]] = {"flat": [], "edge": [], "any": []}
        for y, x in zip(ys[ok], xs[ok], strict=True):
            centre = truth[y - 2 : y + 3, x - 2 : x + 3]
            inside = truth[y - half : y - half + side, x - half : x - half + side]
            if not (centre > 0).any():
                continue
            values = inside[inside > 0]
            spread = float(np.percentile(values, 90) - np.percentile(values, 10))
            box = (float(x - half), float(y - half), float(x - half + side - 1), float(y - half + side - 1))
            at = float(np.median(centre[centre > 0]))
            found["any"].append(PlacedBox(box, at, spread, "any"))
            kind = "flat" if spread <= flat_px else "edge" if spread >= edge_px else None
            if kind is not None:
                found[kind].append(PlacedBox(box, at, spread, kind))
        for kind in found:
            pool = found[kind]
            picks = rng.choice(len(pool), size=min(per_kind, len(pool)), replace=False) if pool else []
            out += [pool[int(i)] for i in sorted(picks)]
    return out


def check_matcher(
    left: np.ndarray, right: np.ndarray, boxes: Sequence[PlacedBox], cfg: Config, max_disparity: int
) -> list[dict[str, Any]]:
    """Match each placed box along its rows with the configured matcher over ``[0, max_disparity]``.

    The views are prepared as the pipeline prepares them (``stereo.matching.channel``,
    ``blur_sigma_px`` taken as px of these views). The boxes hold no recognised fruit, so
    ``outside_weight`` has no effect here. Returns one record per box: its side, kind, truth,
    status and, when matched, the disparity and its error (px).
    """
    sc = cfg.stereo.matching
    ml, mr = matching_views(left, right, sc, sc.blur_sigma_px)
    matches = match_clusters(ml, mr, [b.box for b in boxes], cfg, (0.0, float(max_disparity)))
    records = []
    for b, m in zip(boxes, matches, strict=True):
        error = abs(m.disparity - b.truth) if m.matched and m.disparity is not None else None
        side = int(round(b.box[2] - b.box[0] + 1))
        records.append({"side": side, "kind": b.kind, "truth": b.truth, "status": m.status, "error_px": error})
    return records


def summarise(records: Iterable[dict[str, Any]]) -> dict[str, float | int]:
    """Boxes, their share within 1 px and 2 px of the truth, and the share matched more than 2 px off
    (a silent wrong answer), over ``records`` of :func:`check_matcher`."""
    rows = list(records)
    n = len(rows)
    err = [r["error_px"] for r in rows if r["error_px"] is not None]
    return {
        "boxes": n,
        "matched": len(err) / n if n else 0.0,
        "within_1px": sum(e <= 1.0 for e in err) / n if n else 0.0,
        "within_2px": sum(e <= 2.0 for e in err) / n if n else 0.0,
        "wrong": sum(e > 2.0 for e in err) / n if n else 0.0,
    }
