"""The CNN judge of candidate circles: a small network that looks at a crop around each candidate,
says whether it is a fruit and moves it onto the fruit.

The logistic judge (:mod:`~litchi_torch.recognition.judge.logistic`) can only keep or drop a
candidate, and many candidates sit near a fruit but off its centre or at the wrong size, so that
no choice among them meets the fruit's box. The CNN judge sees:

- **input**: ``CROP x CROP`` pixels of a square ``2 * CONTEXT * r`` wide centred on the candidate
  (the fruit and a ring of its surroundings), five channels (:data:`CHANNELS`): the working image's
  R, G, B in [0, 1], the union of the classifiers' maps in use, and how much of each crop pixel
  lies inside the image. Outside the image the other four are 0, as a black shadow can be; a fruit
  cut by the image's edge is labelled by its part inside
  (:func:`~litchi_torch.recognition.labels.clip_boxes`), so the judge has to see where the image
  ends. A judge written before that channel takes the first four;
- **output**: a fruit logit, the circle's correction ``(dx, dy, ds)``: the fruit's centre is
  ``(x + dx r, y + dy r)`` and its radius ``r exp(ds)`` (:func:`refine_circles`), and the log aspect
  ``da`` of the fruit's box around that circle: width / height ``exp(da)``, the radius being the mean
  half-side (:attr:`~litchi_torch.recognition.circles.Circle.box`), since a square cannot meet the
  box of a fruit half hidden behind a leaf. A judge written before the aspect (four outputs) gives
  squares.

Its candidates are the image searches' circles, a grid of expected-size circles if it was fitted
with one (:func:`grid_candidates`) and the peaks of its centre map if it has one
(:mod:`~litchi_torch.recognition.judge.centres`).

Each candidate is corrected once, then the corrected circle is cropped and judged again: its
probability and aspect are the second look's, at the place the fruit is believed to be, and its
correction is applied too (it comes with the second look's output; the network was fitted on such
near-fruit crops). The second look is averaged over mirror images of the crop (:data:`FLIPS`) and
over crops a little larger and smaller around the same centre unless the crop is plainly no fruit.
The candidates at or above the threshold go on, most likely first, as the logistic judge's do.

The network is :class:`~litchi_torch.training.judge.cnn_net.CnnJudgeNet`; here it runs as ONNX
under onnxruntime, torch-free.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from litchi_torch.config import JudgeConfig, RecognitionConfig
from litchi_torch.errors import BundleError, InputError
from litchi_torch.numeric import file_sha256, sigmoid
from litchi_torch.recognition.judge.centres import CentreMap

__all__ = [
    "ASPECT_LIMIT",
    "CHANNELS",
    "CONTEXT",
    "CROP",
    "FLIPS",
    "GRID_FIT_THRESHOLD",
    "CNN_KIND",
    "KNOWN_CHANNELS",
    "LOOK_FLIPS",
    "LOOK_GROUP",
    "LOOK_SCALES",
    "MAX_SMALL_FRUIT_PASS",
    "MIRROR_LOGIT",
    "RADIUS_MIN_BEFORE",
    "REGION_THRESHOLD_BEFORE",
    "CnnJudge",
    "box_circles",
    "candidate_crops",
    "circle_targets",
    "grid_candidates",
    "look_groups",
    "read_candidate_search",
    "refine_circles",
]

#: Crop side (px) the judge sees.
CROP = 32
#: Half the crop's side, in candidate radii.
CONTEXT = 1.5
#: The crops' channels: R, G, B, the map and the image's extent (:func:`candidate_crops`). Judges
#: written before the extent take the first four; a judge's ONNX input says which it takes.
CHANNELS = 5
#: Every channel count a judge may take.
KNOWN_CHANNELS = (4, CHANNELS)
#: The ``kind`` of a CNN judge's record.
CNN_KIND = "cnn"
#: The network's ONNX input and output names.
INPUT, OUTPUT = "crops", "out"
#: How every refused record ends: what to do about it.
_REFIT = "refit it with `litchi fit-judge`"
#: Largest learned aspect, as ``|log(width / height)|`` (4:1): a sliver of a fruit beside a leaf
#: is annotated as thin as it is seen, but no fruit label should be thinner.
ASPECT_LIMIT = math.log(4.0)
#: The mirror images a judge's second look may average, by their number: the crop's own and its
#: flips over these axes of ``(N, C, S, S)`` (3: left-right, 2: up-down). Only flips: the judge is
#: fitted on flipped crops, not on transposed ones.
FLIPS: dict[int, tuple[tuple[int, ...], ...]] = {1: (), 2: ((3,),), 4: ((3,), (2,), (2, 3))}
#: The output column a flip over a crop axis negates: x (axis 3) is dx's, y (axis 2) dy's.
_NEGATED = {3: 1, 2: 2}
#: ... and the logit above which a crop's mirrors are looked at: below it (p < 0.05) the network
#: calls the crop plainly no fruit, as it does many of an image's crops, and their mirrors would
#: change nothing but the cost.
MIRROR_LOGIT = -3.0
#: A judge sees the candidates it was fitted on: searched where the union of the maps exceeds its
#: ``region_threshold``, from its ``radius_min_px`` (at a 40 px fruit) up (``litchi fit-judge
#: --region-threshold --radius-min``). A judge written without them was fitted inside the masks
#: (the classifiers' threshold, 0.5) from 9 px.
REGION_THRESHOLD_BEFORE, RADIUS_MIN_BEFORE = 0.5, 9.0
#: A judge's grid candidates (``litchi fit-judge --grid-stride``) stand, while it is fitted, where
#: the union of the maps exceeds this: wider than where they stand at inference (its
#: ``region_threshold``, where the searches look), so that it learns from more background; at
#: inference a grid as wide would only add circles where no fruit is.
GRID_FIT_THRESHOLD = 0.1
#: The largest share of the fruit size a small-fruit pass is made for (``recognition.judge.small_fruit_pass``'s range).
MAX_SMALL_FRUIT_PASS: float = JudgeConfig.__dataclass_fields__["small_fruit_pass"].metadata["hi"]
#: The second look a judge takes unless told otherwise: the configuration's defaults
#: (``recognition.judge.flips``, ``recognition.judge.scales``, ``recognition.judge.group``), so that a judge read by the
#: library judges as the recogniser's does.
_LOOK = RecognitionConfig().judge
LOOK_FLIPS, LOOK_SCALES, LOOK_GROUP = _LOOK.flips, tuple(_LOOK.scales), _LOOK.group


def read_candidate_search(data: dict[str, Any], source: str) -> tuple[float, float]:
    """A judge record's ``(region_threshold, radius_min_px)`` (the ``*_BEFORE`` values when absent).

    Raises:
        BundleError: the threshold is not a number in [0, 1), or the radius not one of at least 1 px.
    """
    region = _number(data, "region_threshold", REGION_THRESHOLD_BEFORE)
    radius = _number(data, "radius_min_px", RADIUS_MIN_BEFORE)
    if not 0 <= region < 1:
        raise BundleError(
            f"{source}: region_threshold must be a number in [0, 1), got {data.get('region_threshold')!r}; {_REFIT}"
        )
    if not radius >= 1:
        raise BundleError(f"{source}: radius_min_px must be a number >= 1, got {data.get('radius_min_px')!r}; {_REFIT}")
    return region, radius


def _number(data: dict[str, Any], key: str, default: float) -> float:
    """``data[key]`` as a float (``default`` when absent, NaN when not a number)."""
    try:
        return float(data.get(key, default))
    except (TypeError, ValueError):
        return math.nan


def grid_candidates(union: np.ndarray, radius_px: float, stride_px: float, threshold: float) -> np.ndarray:
    """``(N, 3)`` circles of radius ``radius_px`` on a square grid of ``stride_px`` (px), the first at
    half a stride from the top-left corner, wherever ``union`` (``(h, w)``) exceeds ``threshold``.

    Beside the image searches' circles, they give the judge a look at every part of the image where
    a fruit may be, at the expected size: it moves and sizes each one itself. The searches find no
    circle near a fruit that is small, elongated or faint, and the judge cannot judge what it is not
    shown. See :data:`GRID_FIT_THRESHOLD` for where the recogniser lays them.
    """
    if not (radius_px > 0 and stride_px > 0):
        raise InputError(f"grid candidates need a positive radius and stride, got {radius_px}, {stride_px} px")
    h, w = union.shape
    ys, xs = np.mgrid[stride_px / 2 : h : stride_px, stride_px / 2 : w : stride_px]
    xs, ys = xs.ravel(), ys.ravel()
    keep = union[ys.astype(int), xs.astype(int)] > threshold
    return np.column_stack([xs[keep], ys[keep], np.full(int(keep.sum()), float(radius_px))])


def candidate_crops(
    work: np.ndarray,
    fruit_map: np.ndarray,
    xyr: np.ndarray,
    size: int = CROP,
    context: float = CONTEXT,
    channels: int = CHANNELS,
) -> np.ndarray:
    """The CNN judge's input: a crop around every candidate, ``float32 (N, channels, size, size)``.

    Crop pixel ``(i, j)`` (row, column) of candidate ``(x, y, r)`` samples the image bilinearly at
    ``(x + (j + 0.5 - size / 2) s, y + (i + 0.5 - size / 2) s)`` with ``s = 2 context r / size``
    (pixel centres at integer coordinates); outside the image it is 0. Channels: R, G, B in
    [0, 1] (interpolated on the uint8 image, so to 1/255), the map and, with ``channels`` 5, the
    image's extent: the same sampling of an image of ones, in closed form (1 inside, 0 from a
    pixel beyond the edge on, linear between). One ``cv2.remap`` per channel group serves up to a
    thousand candidates; the image is never converted whole.

    Args:
        work: ``uint8 (H, W, 3)`` RGB working image.
        fruit_map: ``(H, W)`` fruit probability in [0, 1] at the same pixels.
        xyr: ``(N, 3)`` candidate circles (px).
        size, context: crop side (px) and half-side in radii.
        channels: 5 (:data:`CHANNELS`), or 4 for a judge written before the extent.
    """
    if work.ndim != 3 or work.shape[2] != 3 or work.dtype != np.uint8 or fruit_map.shape != work.shape[:2]:
        raise InputError(
            f"need a uint8 (H, W, 3) image and an (H, W) map, got {work.shape} {work.dtype} and {fruit_map.shape}"
        )
    if channels not in KNOWN_CHANNELS:
        raise InputError(f"crops have one of {KNOWN_CHANNELS} channels, not {channels}")
    fruit_map = np.ascontiguousarray(fruit_map, np.float32)
    xyr = np.asarray(xyr, np.float64).reshape(-1, 3)
    n = len(xyr)
    h, w = fruit_map.shape
    offsets = np.arange(size) + 0.5 - size / 2  # (size,) in crop px from the centre
    out = np.empty((n, channels, size, size), np.float32)
    # cv2.remap takes maps under 2^15 rows: a thousand candidates at a time.
    chunk = max(1, (1 << 15) // size - 1)
    for start in range(0, n, chunk):
        part = xyr[start : start + chunk]
        k = len(part)
        step = 2.0 * context * part[:, 2] / size  # (k,) image px per crop px
        map_x = np.broadcast_to(part[:, 0, None, None] + offsets[None, None, :] * step[:, None, None], (k, size, size))
        map_y = np.broadcast_to(part[:, 1, None, None] + offsets[None, :, None] * step[:, None, None], (k, size, size))
        mx, my = map_x.reshape(k * size, size).astype(np.float32), map_y.reshape(k * size, size).astype(np.float32)
        rgb = cv2.remap(work, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
        prob = cv2.remap(fruit_map, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
        out[start : start + k, :3] = rgb.reshape(k, size, size, 3).transpose(0, 3, 1, 2) * np.float32(1 / 255)
        out[start : start + k, 3] = prob.reshape(k, size, size)
        if channels == CHANNELS:
            # A crop is an axis-aligned grid, so its extent is the outer product of a row's and a column's.
            xs, ys = map_x[:, 0, :], map_y[:, :, 0]  # (k, size) each
            inside_x = np.clip(np.minimum(xs + 1, w - xs), 0, 1)
            inside_y = np.clip(np.minimum(ys + 1, h - ys), 0, 1)
            out[start : start + k, 4] = inside_y[:, :, None] * inside_x[:, None, :]
    return out


def refine_circles(xyr: np.ndarray, correction: np.ndarray) -> np.ndarray:
    """Circles moved by the judge's correction: ``(x + dx r, y + dy r, r exp(ds))``, ``(N, 3)``."""
    x, y, r = np.asarray(xyr, np.float64).reshape(-1, 3).T
    dx, dy, ds = np.asarray(correction, np.float64).reshape(-1, 3).T
    return np.column_stack([x + dx * r, y + dy * r, r * np.exp(ds)])


def box_circles(boxes: np.ndarray) -> np.ndarray:
    """The circle of each box ``(x1, y1, x2, y2)``: centred in it, radius ``(w + h) / 4`` (at least
    0.5 px); ``(N, 3)``."""
    b = np.asarray(boxes, np.float64).reshape(-1, 4)
    return np.column_stack(
        [(b[:, 0] + b[:, 2]) / 2, (b[:, 1] + b[:, 3]) / 2, np.maximum((b[:, 2] - b[:, 0] + b[:, 3] - b[:, 1]) / 4, 0.5)]
    )


def circle_targets(xyr: np.ndarray, boxes: np.ndarray) -> np.ndarray:
    """What the judge learns for each circle and its box: ``(N, 4)`` ``(dx, dy, ds, da)`` for circles
    ``(N, 3)`` and boxes ``(N, 4)``. ``(dx, dy, ds)`` moves the circle onto its box's circle
    (:func:`box_circles`), the inverse of :func:`refine_circles`; ``da`` is the box's log aspect
    ``log(width / height)``, within :data:`ASPECT_LIMIT`."""
    x, y, r = np.asarray(xyr, np.float64).reshape(-1, 3).T
    b = np.asarray(boxes, np.float64).reshape(-1, 4)
    cx, cy, rt = box_circles(b).T
    aspect = np.log(np.maximum(b[:, 2] - b[:, 0], 0.5) / np.maximum(b[:, 3] - b[:, 1], 0.5))
    return np.column_stack([(cx - x) / r, (cy - y) / r, np.log(rt / r), np.clip(aspect, -ASPECT_LIMIT, ASPECT_LIMIT)])


def look_groups(xyr: np.ndarray, tolerance: float) -> np.ndarray:
    """``int (N,)``: for each of the circles ``(N, 3)``, the index of the first circle (in order)
    that it lies near, itself if none: centres closer than ``tolerance`` times that circle's radius
    and log radii closer than ``tolerance``. Circles are compared with the groups' first circles
    alone (no chains): every group lies within its first circle's neighbourhood."""
    xyr = np.asarray(xyr, np.float64).reshape(-1, 3)
    lead = np.full(len(xyr), -1)
    log_r = np.log(xyr[:, 2])
    for i in range(len(xyr)):
        if lead[i] >= 0:
            continue
        near = (np.hypot(xyr[i:, 0] - xyr[i, 0], xyr[i:, 1] - xyr[i, 1]) < tolerance * xyr[i, 2]) & (
            np.abs(log_r[i:] - log_r[i]) < tolerance
        )
        lead[i:][near & (lead[i:] < 0)] = i
    return lead


@dataclass
class CnnJudge:
    """A bundle's fitted CNN judge: its ONNX network and how to use it.

    Attributes:
        model: path of the ONNX file (:data:`~litchi_torch.recognition.judge.files.JUDGE_MODEL_FILE`).
        threshold: candidates below this probability (after the second look) are no fruit, in [0, 1).
        sha256: the ONNX file's digest, as written: a judge whose file changed is refused.
        size, context: the crops it was fitted on (:func:`candidate_crops`).
        region_threshold, radius_min_px: where its candidates are searched and from which radius
            (:data:`REGION_THRESHOLD_BEFORE`).
        grid_stride_px: the stride of its grid candidates (px at a 40 px fruit; 0 = none,
            :func:`grid_candidates`).
        summary: what it was fitted on (counts, options), for the record.
        centre_map: its centre map, whose peaks it also judges
            (:mod:`~litchi_torch.recognition.judge.centres`; ``None``: none).
        small_fruit_pass: the share of the fruit size at which it was also fitted on each image
            enlarged, and judges it enlarged at inference (``recognition.judge.small_fruit_pass``; 0 = none).
        threads: onnxruntime intra-op threads of its sessions (opened at first use).
        flips: mirror images its second look averages (:data:`FLIPS`; a runtime choice, not
            recorded: every judge is fitted on crops flipped at random). It, :attr:`scales` and
            :attr:`group` default to the configuration's (:data:`LOOK_FLIPS` and the others).
        scales: the crop sizes, in the circle's radii, of its second look's further looks, one at
            each, averaged in with the mirrors (``recognition.judge.scales``; a runtime choice, not
            recorded: every judge is fitted on crops of loose candidates, too large and too small).
        group: corrected circles within this many radii of an earlier one (centres) and this
            log-radius of it share its second look and its final circle (``recognition.judge.group``,
            :func:`look_groups`; 0: each its own). Many candidates of one fruit land on it after the
            first correction; their second looks would be the same.
    """

    model: Path
    threshold: float
    sha256: str
    size: int = CROP
    context: float = CONTEXT
    region_threshold: float = REGION_THRESHOLD_BEFORE
    radius_min_px: float = RADIUS_MIN_BEFORE
    grid_stride_px: float = 0.0
    summary: dict[str, Any] = field(default_factory=dict)
    centre_map: CentreMap | None = None
    small_fruit_pass: float = 0.0
    threads: int = 1
    flips: int = LOOK_FLIPS
    scales: tuple[float, ...] = LOOK_SCALES
    group: float = LOOK_GROUP
    _session: Any = field(default=None, init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if self.flips not in FLIPS:
            raise InputError(f"a judge's second look averages one of {sorted(FLIPS)} mirror images, not {self.flips}")
        if not all(s > 0 for s in self.scales):
            raise InputError(f"a judge's second look takes crops of positive sizes, not {list(self.scales)}")
        if not self.group >= 0:
            raise InputError(f"a judge's second looks are shared within 0 radii or more, not {self.group}")
        self.scales = tuple(float(s) for s in self.scales)
        if self.centre_map is not None:
            self.centre_map.threads = self.threads

    @property
    def channels(self) -> int:
        """The channels of the crops its network takes (:data:`CHANNELS`; 4 for a judge written before
        the image's extent), as its ONNX input says (the session opens on first use)."""
        return self._open().get_inputs()[0].shape[1]

    def _open(self) -> Any:
        if self._session is None:
            from litchi_torch.sessions import make_session

            session = make_session(self.model, self.threads, inputs=(INPUT,), outputs=(OUTPUT,))
            shape = tuple(session.get_inputs()[0].shape[1:])
            if shape[1:] != (self.size, self.size) or shape[0] not in KNOWN_CHANNELS:
                raise BundleError(
                    f"{self.model} takes crops of shape {shape}, not (4 or 5, {self.size}, {self.size}) as its "
                    f"record says; {_REFIT}"
                )
            self._session = session
        return self._session

    def crops(self, work: np.ndarray, fruit_map: np.ndarray, xyr: np.ndarray) -> np.ndarray:
        """``float32 (N, channels, size, size)``: its network's input for ``(N, 3)`` circles on the
        working image and map (:func:`candidate_crops` at its crop size, context and channels)."""
        return candidate_crops(work, fruit_map, xyr, self.size, self.context, self.channels)

    def run(self, crops: np.ndarray) -> np.ndarray:
        """``(N, 5)`` its network's raw outputs for ``crops`` (:meth:`crops`): the fruit logit, the
        correction ``(dx, dy, ds)`` and the log aspect (``(N, 4)`` from a judge without the aspect)."""
        return self._open().run([OUTPUT], {INPUT: crops})[0].astype(np.float64)

    def second_look(self, work: np.ndarray, fruit_map: np.ndarray, xyr: np.ndarray) -> np.ndarray:
        """``(N, 5)`` outputs for the crops of ``(N, 3)`` circles; those whose own logit exceeds
        :data:`MIRROR_LOGIT` averaged over :attr:`flips` mirror images of the crop and one crop of
        each of :attr:`scales` times the radius (one batch). A mirror's ``dx`` or ``dy`` is negated
        back and its logit and aspect kept (a mirror keeps a box's aspect); a crop of ``k`` radii
        says ``(dx, dy)`` in ``k`` radii and the size ``k exp(ds)``, so those are read back in radii
        of the circle: ``k dx``, ``k dy``, ``ds + log k``."""
        crops = self.crops(work, fruit_map, xyr)
        out = self.run(crops)
        axes = FLIPS[self.flips]
        again = out[:, 0] > MIRROR_LOGIT
        if not (axes or self.scales) or not again.any():
            return out
        picked = crops[again]
        resized = [self.crops(work, fruit_map, xyr[again] * (1.0, 1.0, k)) for k in self.scales]
        looks = self.run(np.ascontiguousarray(np.concatenate([np.flip(picked, a) for a in axes] + resized)))
        looks = looks.reshape(len(axes) + len(self.scales), len(picked), -1)
        for k, a in enumerate(axes):
            for axis in a:
                looks[k, :, _NEGATED[axis]] *= -1
        for k, scale in enumerate(self.scales, start=len(axes)):
            looks[k, :, 1:3] *= scale
            looks[k, :, 3] += math.log(scale)
        out[again] = (out[again] + looks.sum(0)) / (len(looks) + 1)
        return out

    def judge(
        self, work: np.ndarray, fruit_map: np.ndarray, xyr: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Every candidate corrected once, judged at its corrected place, and corrected again.

        Args:
            work, fruit_map: the working image and the union of the maps in use (:func:`candidate_crops`).
            xyr: ``(N, 3)`` candidate circles (px).

        Returns:
            ``(N, 3)`` corrected circles, ``(N,)`` their fruit probabilities and ``(N,)`` their
            boxes' aspects, width / height (the second look's; 1 from a judge without the aspect);
            with :attr:`group`, a group's members have its first circle's.
        """
        xyr = np.asarray(xyr, np.float64).reshape(-1, 3)
        if not len(xyr):
            return xyr, np.zeros(0), np.ones(0)
        first = self.run(self.crops(work, fruit_map, xyr))
        moved = refine_circles(xyr, first[:, 1:4])
        if self.group:
            # Each group's first circle looks for all of it: their second looks would be the same.
            firsts, member = np.unique(look_groups(moved, self.group), return_inverse=True)
            moved, p, aspect = self._look_again(work, fruit_map, moved[firsts])
            return moved[member], p[member], aspect[member]
        return self._look_again(work, fruit_map, moved)

    def _look_again(
        self, work: np.ndarray, fruit_map: np.ndarray, moved: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`judge` from the first correction on: ``moved`` ``(N, 3)`` judged and corrected again."""
        # Every candidate gets its second look: the first judges a circle where it was found, and
        # many a loose one that it calls plainly no fruit is one once moved. The second look's
        # correction, a smaller one, comes free with it. The second look decides, so it is
        # averaged over mirror images and sizes of the crops (test-time augmentation).
        second = self.second_look(work, fruit_map, moved)
        aspect = (
            np.exp(np.clip(second[:, 4], -ASPECT_LIMIT, ASPECT_LIMIT)) if second.shape[1] > 4 else np.ones(len(moved))
        )
        return refine_circles(moved, second[:, 1:4]), sigmoid(second[:, 0]), aspect

    def select(self, work: np.ndarray, fruit_map: np.ndarray, xyr: np.ndarray) -> np.ndarray:
        """``(K, 5)`` corrected circles with their probability and aspect ``(x, y, r, p, aspect)``,
        most likely first, none below the threshold (ties keep the candidates' order)."""
        moved, p, aspect = self.judge(work, fruit_map, xyr)
        idx = np.argsort(-p, kind="stable")
        idx = idx[p[idx] >= self.threshold]
        return np.column_stack([moved[idx], p[idx], aspect[idx]]).reshape(-1, 5)

    def to_dict(self) -> dict[str, Any]:
        """Its record in the bundle (the network itself is the ONNX file beside it)."""
        return {
            "kind": CNN_KIND,
            "model": self.model.name,
            "sha256": self.sha256,
            "threshold": self.threshold,
            "crop": self.size,
            "context": self.context,
            "region_threshold": self.region_threshold,
            "radius_min_px": self.radius_min_px,
            "grid_stride_px": self.grid_stride_px,
            "summary": self.summary,
            **({} if self.centre_map is None else {"centre_map": self.centre_map.to_dict()}),
            **({"small_fruit_pass": self.small_fruit_pass} if self.small_fruit_pass else {}),
        }

    @classmethod
    def from_dict(cls, data: Any, folder: Path, source: str = "judge") -> CnnJudge:
        """Raises ``BundleError`` when ``data`` is not a CNN judge or its ONNX file is missing or changed."""
        try:
            model = folder / str(data["model"])
            threshold, size, context = float(data["threshold"]), int(data["crop"]), float(data["context"])
            sha = str(data["sha256"])
            summary = dict(data.get("summary", {}))
        except (KeyError, TypeError, ValueError) as err:
            raise BundleError(f"{source} is not a CNN judge ({err}); {_REFIT}") from None
        if not 0 <= threshold < 1 or size < 8 or context <= 0:
            raise BundleError(f"{source}: threshold must be in [0, 1), crop >= 8 px and context > 0; {_REFIT}")
        if not model.is_file():
            raise BundleError(f"{source} names {model.name}, which is not in {folder}; {_REFIT}")
        if file_sha256(model) != sha:
            raise BundleError(f"{model} is not the network {source} was written with; {_REFIT}")
        grid = _number(data, "grid_stride_px", 0.0)  # judges written before the grid have none
        if not grid >= 0:
            raise BundleError(
                f"{source}: grid_stride_px must be a number >= 0, got {data.get('grid_stride_px')!r}; {_REFIT}"
            )
        small = _number(data, "small_fruit_pass", 0.0)  # judges written before the small-fruit pass have none
        if not 0 <= small <= MAX_SMALL_FRUIT_PASS:
            raise BundleError(
                f"{source}: small_fruit_pass must be in [0, {MAX_SMALL_FRUIT_PASS:g}], "
                f"got {data.get('small_fruit_pass')!r}; {_REFIT}"
            )
        region, radius = read_candidate_search(data, source)
        centre_map = CentreMap.from_dict(data["centre_map"], folder, source) if "centre_map" in data else None
        return cls(model, threshold, sha, size, context, region, radius, grid, summary, centre_map, small)
