"""A dense map of fruit centres: a third source of candidates for the CNN judge, beside the image
searches' circles and the grid.

The CNN judge can only judge and move the candidates it is shown, and the searches find no circle
near a fruit that is small, elongated or faint. A small fully convolutional network looks at the
whole working image once and says, for every cell of :data:`STRIDE` px, how likely a fruit's centre
lies there and how wide and high that fruit is (a CenterNet-style map). Its peaks become circles
the judge judges like the others.

- **input**: ``(1, 4, H, W)`` float32, the working image's R, G, B in [0, 1] and the union of the
  classifiers' maps (the judge's channels), zero-padded at the bottom and right to a multiple of
  :data:`PAD`;
- **output**: ``(1, 5, H / 4, W / 4)``: per cell the centre logit, the centre's offset inside the
  cell ``(ox, oy)`` in cells, and the fruit's log width and height ``(sw, sh)`` against the working
  fruit diameter ``D`` (the window): cell ``(i, j)`` (row, column) says a fruit is centred at
  ``x = (j + 0.5 + ox) S - 0.5``, ``y = (i + 0.5 + oy) S - 0.5`` (pixel centres at integer
  coordinates, as everywhere) with a box ``D exp(sw)`` wide and ``D exp(sh)`` high.

A peak is a cell whose probability is the largest in its 3x3 neighbourhood and at least the map's
threshold; the :data:`MAX_PEAKS` most likely are kept. Its circle is centred on the box, of radius
``(w + h) / 4`` (:func:`~litchi_torch.recognition.judge.cnn.box_circles`). The network and its
fit are :mod:`~litchi_torch.training.judge.centre_net` (torch); here it runs as ONNX under
onnxruntime.

The fine pass. Fruit within one photograph differ in size, and the map finds those well below the
working size poorly (their cells are few, and it learned mostly fruit near it). A second look at
the working image enlarged :data:`FINE_SCALE` times shows them near the working size; its peaks
of fruit smaller than :data:`FINE_RADIUS` of the working diameter join the candidates
(:func:`centre_circles`). It costs the square of the scale in the map's time.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from litchi_torch.errors import BundleError, InputError
from litchi_torch.numeric import file_sha256, sigmoid

__all__ = [
    "FINE_RADIUS",
    "FINE_SCALE",
    "MAX_FINE_SCALE",
    "MAX_PEAKS",
    "PAD",
    "PEAK_THRESHOLD",
    "STRIDE",
    "CentreMap",
    "centre_targets",
    "fine_scale_ok",
    "map_input",
    "map_peaks",
    "centre_circles",
]

#: Working px per cell of the map.
STRIDE = 4
#: The network's input sides are padded to a multiple of this (its deepest layers run at 1/8).
PAD = 8
#: The map's ONNX input and output names.
INPUT, OUTPUT = "image", "centres"
#: How every refused record ends: what to do about it.
_REFIT = "refit it with `litchi fit-judge`"
#: Peaks at or above this probability become candidates (the judge then judges each one); low, so
#: that a faint fruit is still shown to the judge.
PEAK_THRESHOLD = 0.2
#: At most this many peaks per image, the most likely first: each costs the judge two looks.
MAX_PEAKS = 200
#: Heat-map targets: a fruit's Gaussian has this standard deviation, in its radii (at least
#: :data:`MIN_SIGMA_CELLS`), so that a small fruit's peak is as sharp as the cells allow.
SIGMA_RADII, MIN_SIGMA_CELLS = 1 / 3, 0.6
#: Largest ``|sw|``, ``|sh|``: boxes from a sixteenth to sixteen times the working diameter.
SIZE_LIMIT = math.log(16.0)
#: The fine pass (``litchi fit-judge --fine-scale``, this by default): the map also looks at the
#: working image enlarged this much, and keeps the peaks of fruit whose radius is under
#: :data:`FINE_RADIUS` of the working diameter, since the map sees fruit well near the working size
#: only.
FINE_SCALE, FINE_RADIUS = 2.0, 0.4
#: The largest fine scale accepted: the enlarged image costs the square of it.
MAX_FINE_SCALE = 4.0


def fine_scale_ok(scale: float) -> bool:
    """Whether ``scale`` is a fine pass's enlargement: 0 (none) or in (1, :data:`MAX_FINE_SCALE`]."""
    return scale == 0 or 1 < scale <= MAX_FINE_SCALE


def map_input(work: np.ndarray, union: np.ndarray) -> np.ndarray:
    """The network's input for a working image: ``float32 (1, 4, H', W')``, RGB in [0, 1] and the
    union map, zero-padded at the bottom and right to multiples of :data:`PAD`.

    Args:
        work: ``uint8 (H, W, 3)`` RGB working image.
        union: ``(H, W)`` union of the classifiers' maps in [0, 1].
    """
    if work.ndim != 3 or work.shape[2] != 3 or work.dtype != np.uint8 or union.shape != work.shape[:2]:
        raise InputError(
            f"need a uint8 (H, W, 3) image and an (H, W) map, got {work.shape} {work.dtype} and {union.shape}"
        )
    h, w = union.shape
    x = np.zeros((1, 4, -(-h // PAD) * PAD, -(-w // PAD) * PAD), np.float32)
    x[0, :3, :h, :w] = work.transpose(2, 0, 1) * np.float32(1 / 255)
    x[0, 3, :h, :w] = union
    return x


def map_peaks(
    out: np.ndarray, diameter_px: float, threshold: float = PEAK_THRESHOLD, limit: int = MAX_PEAKS
) -> np.ndarray:
    """The circles of a map's peaks, ``(K, 4)`` ``(x, y, r, p)`` in working px, most likely first.

    Args:
        out: ``(5, h, w)`` the network's output for one image (logit, ox, oy, sw, sh per cell).
        diameter_px: the working fruit diameter ``D`` (px) the sizes are relative to.
        threshold: smallest peak probability.
        limit: most peaks kept.
    """
    logit = np.asarray(out[0], np.float32)
    p = sigmoid(logit)
    # A peak is its 3x3 neighbourhood's maximum (cv2.dilate is that maximum; outside counts as 0,
    # which no probability is under).
    is_peak = (p >= cv2.dilate(p, np.ones((3, 3), np.uint8), borderType=cv2.BORDER_CONSTANT, borderValue=0.0)) & (
        p >= threshold
    )
    i, j = np.nonzero(is_peak)
    order = np.argsort(-p[i, j], kind="stable")[:limit]
    i, j = i[order], j[order]
    ox, oy, sw, sh = (np.asarray(out[k], np.float64)[i, j] for k in range(1, 5))
    x = (j + 0.5 + ox) * STRIDE - 0.5
    y = (i + 0.5 + oy) * STRIDE - 0.5
    half_sides = (
        diameter_px * (np.exp(np.clip(sw, -SIZE_LIMIT, SIZE_LIMIT)) + np.exp(np.clip(sh, -SIZE_LIMIT, SIZE_LIMIT))) / 2
    )
    return np.column_stack([x, y, half_sides / 2, p[i, j]]).reshape(-1, 4)


def centre_circles(
    run: Callable[[np.ndarray], np.ndarray],
    work: np.ndarray,
    union: np.ndarray,
    diameter_px: float,
    threshold: float = PEAK_THRESHOLD,
    limit: int = MAX_PEAKS,
    fine_scale: float = 0.0,
) -> np.ndarray:
    """``(K, 3)`` candidate circles ``(x, y, r)`` (working px) at a map's peaks: the working
    image's, most likely first, then, with a ``fine_scale``, those of the image enlarged that much
    whose radius is under :data:`FINE_RADIUS` of ``diameter_px`` (the fine pass), mapped back.

    Args:
        run: the network, ``(1, 4, H, W)`` input (:func:`map_input`) -> ``(5, H / 4, W / 4)`` output.
        work, union: ``uint8 (H, W, 3)`` RGB working image and ``(H, W)`` union of the maps.
        diameter_px, threshold, limit: as for :func:`map_peaks` (the limit holds for each pass).
        fine_scale: enlargement of the fine pass (> 1), or 0 for none.
    """
    xyr = map_peaks(run(map_input(work, union)), diameter_px, threshold, limit)[:, :3]
    if not fine_scale:
        return xyr
    h, w = union.shape
    size = (round(w * fine_scale), round(h * fine_scale))
    big = (
        cv2.resize(work, size, interpolation=cv2.INTER_LINEAR),
        cv2.resize(union.astype(np.float32), size, interpolation=cv2.INTER_LINEAR),
    )
    # The network's sizes are against the same working diameter in the enlarged image.
    x, y, r, _ = map_peaks(run(map_input(*big)), diameter_px, threshold, limit).T
    sx, sy = size[0] / w, size[1] / h
    fine = np.column_stack([(x + 0.5) / sx - 0.5, (y + 0.5) / sy - 0.5, r / math.sqrt(sx * sy)])
    return np.vstack([xyr, fine[fine[:, 2] < FINE_RADIUS * diameter_px]])


def centre_targets(
    boxes: np.ndarray, shape: tuple[int, int], diameter_px: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """What the map learns on an image of ``shape`` ``(H, W)`` working px with true fruit ``boxes``
    ``(N, 4)`` ``(x1, y1, x2, y2)`` (working px): for the cells of a :data:`PAD`-padded input,

    - ``heat (h, w)``: the largest of the fruit's Gaussians ``exp(-d^2 / 2 sigma^2)`` (``d`` the cell
      distance to the fruit's centre cell, ``sigma`` :data:`SIGMA_RADII` of its radius in cells, at
      least :data:`MIN_SIGMA_CELLS`), exactly 1 on each centre cell;
    - ``regress (4, h, w)``: on the centre cells, the centre's offset in its cell and the log width
      and height against ``diameter_px`` (where two fruit share a cell, the larger's);
    - ``centre (h, w)`` bool: the centre cells.

    Fruit whose centre lies outside the image are left out.
    """
    H, W = shape
    h, w = -(-H // PAD) * PAD // STRIDE, -(-W // PAD) * PAD // STRIDE
    heat = np.zeros((h, w), np.float32)
    regress = np.zeros((4, h, w), np.float32)
    centre = np.zeros((h, w), bool)
    b = np.asarray(boxes, np.float64).reshape(-1, 4)
    bw, bh = np.maximum(b[:, 2] - b[:, 0], 0.5), np.maximum(b[:, 3] - b[:, 1], 0.5)
    # Smallest first, so that the larger fruit's regression wins a shared cell.
    for k in np.argsort(bw + bh, kind="stable"):
        cx, cy = (b[k, 0] + b[k, 2]) / 2, (b[k, 1] + b[k, 3]) / 2
        if not (-0.5 <= cx < W - 0.5 and -0.5 <= cy < H - 0.5):
            continue
        u, v = (cx + 0.5) / STRIDE, (cy + 0.5) / STRIDE  # in cells, from the map's corner
        j, i = int(u), int(v)
        sigma = max(MIN_SIGMA_CELLS, SIGMA_RADII * (bw[k] + bh[k]) / 4 / STRIDE)
        rows, cols = np.arange(h)[:, None] - i, np.arange(w)[None, :] - j
        np.maximum(heat, np.exp(-(rows**2 + cols**2) / (2 * sigma**2)).astype(np.float32), out=heat)
        regress[:, i, j] = (u - j - 0.5, v - i - 0.5, math.log(bw[k] / diameter_px), math.log(bh[k] / diameter_px))
        centre[i, j] = True
    np.clip(regress[2:], -SIZE_LIMIT, SIZE_LIMIT, out=regress[2:])
    return heat, regress, centre


@dataclass
class CentreMap:
    """A CNN judge's fitted centre map: its ONNX network and how its peaks are taken.

    Attributes:
        model: path of the ONNX file (:data:`~litchi_torch.recognition.judge.files.CENTRE_MODEL_FILE`).
        sha256: the file's digest, as written: a map whose file changed is refused.
        threshold: smallest peak probability, in [0, 1).
        limit: most peaks per image (and pass).
        fine_scale: enlargement of its fine pass (:func:`centre_circles`; 0: none, as for every
            map written before it).
        summary: what it was fitted on, for the record.
        threads: onnxruntime intra-op threads of its session (opened at first use).
    """

    model: Path
    sha256: str
    threshold: float = PEAK_THRESHOLD
    limit: int = MAX_PEAKS
    fine_scale: float = 0.0
    summary: dict[str, Any] = field(default_factory=dict)
    threads: int = 1
    _session: Any = field(default=None, init=False, repr=False, compare=False)

    def _infer(self, x: np.ndarray) -> np.ndarray:
        """The network's output ``(5, h, w)`` for an input ``(1, 4, H, W)`` (:func:`map_input`)."""
        if self._session is None:
            from litchi_torch.sessions import make_session

            self._session = make_session(self.model, self.threads, inputs=(INPUT,), outputs=(OUTPUT,))
        return self._session.run([OUTPUT], {INPUT: x})[0][0]

    def run(self, work: np.ndarray, union: np.ndarray) -> np.ndarray:
        """The network's output on a working image, ``(5, h, w)`` (:func:`map_input`)."""
        return self._infer(map_input(work, union))

    def circles(self, work: np.ndarray, union: np.ndarray, diameter_px: float) -> np.ndarray:
        """``(K, 3)`` candidate circles ``(x, y, r)`` (working px) at the map's peaks, with its fine
        pass's (:func:`centre_circles`)."""
        return centre_circles(self._infer, work, union, diameter_px, self.threshold, self.limit, self.fine_scale)

    def to_dict(self) -> dict[str, Any]:
        """Its record inside the CNN judge's."""
        return {
            "model": self.model.name,
            "sha256": self.sha256,
            "threshold": self.threshold,
            "limit": self.limit,
            "fine_scale": self.fine_scale,
            "summary": self.summary,
        }

    @classmethod
    def from_dict(cls, data: Any, folder: Path, source: str = "judge") -> CentreMap:
        """Raises ``BundleError`` when ``data`` is not a centre map or its ONNX file is missing or changed."""
        try:
            model = folder / str(data["model"])
            sha, threshold, limit = str(data["sha256"]), float(data["threshold"]), int(data["limit"])
            fine = float(data.get("fine_scale", 0.0))  # maps written before the fine pass have none
            summary = dict(data.get("summary", {}))
        except (KeyError, TypeError, ValueError) as err:
            raise BundleError(f"{source}: its centre map is not one ({err}); {_REFIT}") from None
        if not 0 <= threshold < 1 or limit < 1 or not fine_scale_ok(fine):
            raise BundleError(
                f"{source}: its centre map's threshold must be in [0, 1), its limit >= 1 and its fine_scale 0 or "
                f"in (1, {MAX_FINE_SCALE:g}]; {_REFIT}"
            )
        if not model.is_file():
            raise BundleError(f"{source} names {model.name}, which is not in {folder}; {_REFIT}")
        if file_sha256(model) != sha:
            raise BundleError(f"{model} is not the network {source} was written with; {_REFIT}")
        return cls(model, sha, threshold, limit, fine, summary)
