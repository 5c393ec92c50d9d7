"""Fruit and cluster recognition with an exported bundle: onnxruntime + numpy + OpenCV, no torch.

Scale. The paper works where a fruit is about 40 px across (section 2.3) and every pixel constant
(window, dilation, radii, merge and cluster distances) is given there. Rather than rebuilding the
graph for another fruit size, the image is resized so that the expected fruit diameter becomes the
bundle's window: ``scale = fit(working size) * window / fruit_diameter_px``. All constants then hold
as in the paper, and results are mapped back to the pixels of the image the user passed in.

Aspect. Where fruit are stretched in the image (``image.fruit_aspect`` = height / width, or its
estimate, :mod:`~litchi_torch.recognition.aspect`), the height is resized by ``scale / aspect``
instead, so that the fruit are round at the working size; the labels map back as rectangles.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from litchi_torch.config import Config, with_overrides
from litchi_torch.errors import BundleError, ConfigError, InputError
from litchi_torch.feature_maps import FEATURE_NAMES
from litchi_torch.io import check_rgb_uint8
from litchi_torch.recognition import (
    Circle,
    Cluster,
    cluster_fruit,
    detect_circles_distance,
    estimate_fruit_aspect,
    find_circles,
    fuse_or,
    fuse_vote,
    image_circle_candidates,
    upsample_to,
)
from litchi_torch.recognition.candidates import CandidateSet, candidate_set
from litchi_torch.recognition.judge.cnn import CandidateHead, grid_candidates
from litchi_torch.recognition.judge.logistic import CandidateScorer, candidate_features, read_scorer
from litchi_torch.runtime.bundle import GRAPH, Manifest, read_manifest
from litchi_torch.sessions import make_session

__all__ = ["AUTO", "FUSIONS", "CandidateView", "Recognition", "Recognizer", "resolve_fusion", "working_scale"]

FUSIONS = ("or", "vote", "learned", "scored")
#: The default fusion's name: see :func:`resolve_fusion`.
AUTO = "auto"
#: The smallest expected fruit (px across its narrower side, in the input image) an image is
#: recognised at: a smaller one is enlarged over ten times to the window, where the circles come
#: from noise and compression blocks, not fruit (8x12 px of noise gave several "fruit").
MIN_FRUIT_PX = 4.0


def resolve_fusion(fusion: str, judge: CandidateScorer | CandidateHead | None, cfg: Config) -> str:
    """The fusion ``fusion`` names: itself, or for :data:`AUTO` ``scored`` when ``judge`` is a CNN
    head and ``cfg``'s circles are the image's, else ``cfg``'s own (``classifiers.fusion``).

    Why: judging alone, a CNN head finds fruit and places them better than the classifiers' labels
    do, on real photographs and synthetic scenes alike (README, "Which fusion to use"), so a bundle
    that has one uses it. The logistic scorer stays behind the fusion, as it was measured; the
    mask-only circle methods give a judge nothing to judge.
    """
    if fusion != AUTO:
        return fusion
    if isinstance(judge, CandidateHead) and cfg.recognition.circle_method == "image":
        return "scored"
    return cfg.classifiers.fusion


def working_scale(width: int, height: int, cfg: Config) -> tuple[float, float]:
    """Resize factors ``(x, y)`` from an input image to the graph's input (see the module
    docstring); ``y = x / image.fruit_aspect``."""
    ic = cfg.image
    sx = _fit(width, height, cfg) * cfg.features.window / ic.fruit_diameter_px
    return sx, sx / ic.fruit_aspect


def _aspect_limits(width: int, height: int, cfg: Config) -> tuple[float, float]:
    """The fruit aspects, within [1/4, 4], at which the working image stays at least one window
    high and wide (a tall aspect shrinks the height, a flat one the width)."""
    ic = cfg.image
    # From working_scale: height h * window / d * min(W_w / (w a), H_w / h) >= window and
    # width w * window / d * min(W_w / w, H_w a / h) >= window.
    d = ic.fruit_diameter_px
    return max(0.25, d * height / (width * ic.working_height)), min(4.0, height * ic.working_width / (d * width))


def _check_fruit_fits(image: np.ndarray, cfg: Config) -> None:
    """Refuse an image in which a fruit of ``cfg``'s size would be under :data:`MIN_FRUIT_PX`.

    Raises:
        InputError: it would be.
    """
    h, w = image.shape[:2]
    fw, fh = (cfg.features.window / s for s in working_scale(w, h, cfg))
    if min(fw, fh) < MIN_FRUIT_PX:
        raise InputError(
            f"image of {w}x{h} px is too small: a fruit of the expected size would be {fw:.1f}x{fh:.1f} px in it, under the "
            f"{MIN_FRUIT_PX:g} px the recogniser needs; pass a larger image, or a larger --fruit-diameter if its fruit are larger"
        )


def _check_colour(image: np.ndarray) -> None:
    """Refuse a grey image (its three channels equal everywhere): every colour feature (R-B, Cb,
    b*) is flat in it, so the classifiers see no fruit and the answer would be a silent none.

    Raises:
        InputError: it is grey.
    """
    grey = lambda a: np.array_equal(a[..., 0], a[..., 1]) and np.array_equal(a[..., 1], a[..., 2])  # noqa: E731
    # A sparse look first: a colour photograph differs there at once, so the full check is rare.
    if grey(image[::7, ::7]) and grey(image):
        raise InputError(
            "the image is grey (its three channels are equal): the recogniser reads colour (R-B, Cb, b*); pass the camera's colour image"
        )


def _fit(width: int, height: int, cfg: Config) -> float:
    """The factor that fits the image, unstretched by ``image.fruit_aspect``, into the working size."""
    ic = cfg.image
    return min(ic.working_width / width, ic.working_height * ic.fruit_aspect / height)


@dataclass(frozen=True)
class CandidateView:
    """An image's candidates as a judge of candidates sees them (:meth:`Recognizer.image_candidates`).

    Attributes:
        work: ``uint8 (h, w, 3)`` working image.
        maps: the fruit maps in use at its pixels.
        union: their element-wise maximum ``(h, w)``.
        cands: every candidate of the image searches, in working px.
        scales: input px -> working px ``(x, y)``.
        grid: ``(M, 3)`` a CNN head's grid candidates (:func:`~litchi_torch.recognition.judge.cnn.grid_candidates`; none when off).
    """

    work: np.ndarray
    maps: dict[str, np.ndarray]
    union: np.ndarray
    cands: CandidateSet
    scales: tuple[float, float]
    grid: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))

    @property
    def head_xyr(self) -> np.ndarray:
        """``(N + M, 3)``: the circles a CNN head judges (:func:`_head_circles`)."""
        return _head_circles(self.cands, self.grid)


def _head_circles(cands: CandidateSet, grid: np.ndarray, proposals: np.ndarray | None = None) -> np.ndarray:
    """``(N + M + K, 3)``: the circles a CNN head judges, the searches', the grid's, then its
    centre map's peaks (:mod:`~litchi_torch.recognition.judge.centres`)."""
    return np.vstack([cands.xyr.reshape(-1, 3), grid, np.zeros((0, 3)) if proposals is None else proposals])


@dataclass
class Recognition:
    """Recognition of one image, in the pixels of the image that was passed in.

    Attributes:
        fruit: fused fruit circles; ``sources`` names the classifiers that found each.
        clusters: A / B / C clusters; ``members`` index ``fruit``.
        per_classifier: each classifier's own circles (for overlays and ablations).
        scale: input px -> working px factor along x (along y it is ``scale / fruit_aspect``).
        image_size: ``(width, height)`` of the input image (px).
        fusion: the label fusion used.
        fruit_diameter_px: the expected fruit diameter used, at the working size (px): the
            configured one, or this image's estimate (``image.estimate_fruit_diameter``).
        fruit_aspect: the fruit height / width in the input image used: the configured one, or
            this image's estimate (``image.estimate_fruit_aspect``).
        scored: whether the bundle's judge of candidates (logistic scorer or CNN head) chose the
            circles (then a fruit's score is its probability; else its share of the disk in the mask).
        timing_ms: time per stage.
    """

    fruit: list[Circle]
    clusters: list[Cluster]
    per_classifier: dict[str, list[Circle]]
    scale: float
    image_size: tuple[int, int]
    fusion: str
    fruit_diameter_px: float = 40.0
    fruit_aspect: float = 1.0
    scored: bool = False
    timing_ms: dict[str, float] = field(default_factory=dict)


#: The ``classifiers`` keys read after the graph (thresholds and the label fusion); the others, as
#: all of ``features`` and ``training``, were fixed when the bundle was trained.
_RUN_TIME_CLASSIFIER_KEYS = frozenset({"probability_threshold", "vote_min", "fusion"})


def _check_run_time_overrides(overrides: dict[str, Any], bundle: Path) -> None:
    """Refuse ``--set`` values that the bundle's graph fixed: the post-processing would read the new
    value (a feature stride, a window) while the graph kept the old one, a silently wrong answer.

    Raises:
        ConfigError: names the first such key and how to change it (train again).
    """
    for section, keys in overrides.items():
        for key in keys if isinstance(keys, dict) else ():
            if section in ("features", "training") or (
                section == "classifiers" and key not in _RUN_TIME_CLASSIFIER_KEYS
            ):
                raise ConfigError(
                    f"--set {section}.{key}: fixed when {bundle} was trained, so it cannot change at run time; "
                    f"train a bundle with it (`litchi train --config` a YAML that sets it)"
                )


def _px_to_input(v: float | np.ndarray, scale: float) -> float | np.ndarray:
    """A working-px coordinate in input px (pixel centres: x_in + 0.5 = (x_work + 0.5) / scale)."""
    return (v + 0.5) / scale - 0.5


def _to_input(circle: Circle, sx: float, sy: float) -> Circle:
    """A working-px circle in input px, for scales ``(sx, sy)``; ``r`` becomes the half-width.

    Its label keeps its mask extent, if any; where ``sx != sy``, or its box is not square, the
    circle's box becomes the label (``extent``), scaled.
    """
    box = circle.box if circle.extent is not None or sx != sy or circle.aspect != 1.0 else None
    return dataclasses.replace(
        circle,
        x=_px_to_input(circle.x, sx),
        y=_px_to_input(circle.y, sy),
        r=circle.r / sx,
        extent=None if box is None else _box_px_to_input(box, sx, sy),
    )


def _box_px_to_input(box: tuple[float, float, float, float], sx: float, sy: float) -> tuple[float, float, float, float]:
    x1, y1, x2, y2 = box
    return (_px_to_input(x1, sx), _px_to_input(y1, sy), _px_to_input(x2, sx), _px_to_input(y2, sy))


def _is_set(overrides: dict[str, Any], path: str) -> bool:
    """Whether the nested ``overrides`` (``--set`` values) set the dotted key ``path``."""
    node: Any = overrides
    for part in path.split("."):
        if not isinstance(node, dict) or part not in node:
            return False
        node = node[part]
    return True


def _candidate_search(
    cfg: Config,
    judge: CandidateScorer | CandidateHead | None,
    region: float | None,
    radius_min: float | None,
    overrides: dict[str, Any],
    grid: float | None = None,
    grid_region: float | None = None,
) -> tuple[float, float, float, Config]:
    """Where a judge's candidates are searched, the stride of a head's grid candidates and where
    they stand, and ``cfg`` with their smallest radius (and a head's small-fruit pass).

    A judge sees its candidates as it was fitted to see them (``litchi fit-scorer
    --region-threshold --radius-min --grid-stride``); ``region``, ``radius_min`` and ``grid`` set
    them for fitting one (a grid only for a CNN head; 0 without one). The grid stands where the
    candidates are searched unless ``grid_region`` says otherwise (for fitting). A
    ``--set recognition.candidates.radius_min_px`` (or ``recognition.judge.small_fruit_pass``) in
    ``overrides`` keeps its value. Without a judge the region is the masks' and the radius the
    configuration's.

    Raises:
        InputError: a region threshold is outside [0, 1), the radius outside 1 px..the largest
            radius, or the grid stride neither 0 nor 5..200 px.
    """
    if grid is None:
        grid = judge.grid_stride_px if isinstance(judge, CandidateHead) else 0.0
    if grid and not 5 <= grid <= 200:
        raise InputError(f"the grid candidates' stride must be 0 (none) or 5..200 px at a 40 px fruit, got {grid}")
    if region is None:
        region = judge.region_threshold if judge is not None else cfg.classifiers.probability_threshold
    for what, value in (("candidates'", region), ("grid candidates'", grid_region)):
        if value is not None and not 0 <= value < 1:
            raise InputError(f"the {what} region threshold must be in [0, 1), got {value}")
    if radius_min is None and judge is not None and not _is_set(overrides, "recognition.candidates.radius_min_px"):
        radius_min = judge.radius_min_px
    if (
        isinstance(judge, CandidateHead)
        and judge.small_fruit_pass
        and not _is_set(overrides, "recognition.judge.small_fruit_pass")
    ):
        # A head fitted with the small-fruit pass judges it at inference too.
        cfg = dataclasses.replace(
            cfg,
            recognition=dataclasses.replace(
                cfg.recognition,
                judge=dataclasses.replace(cfg.recognition.judge, small_fruit_pass=judge.small_fruit_pass),
            ),
        )
    if radius_min is not None:
        r_max = cfg.recognition.candidates.radius_max_px
        if not 1 <= radius_min <= r_max:
            raise InputError(f"the candidates' smallest radius must be 1..{r_max:g} px, got {radius_min}")
        cfg = dataclasses.replace(
            cfg,
            recognition=dataclasses.replace(
                cfg.recognition,
                candidates=dataclasses.replace(cfg.recognition.candidates, radius_min_px=float(radius_min)),
            ),
        )
    return float(region), float(grid), float(region if grid_region is None else grid_region), cfg


class Recognizer:
    """Loads a bundle once and recognises fruit and clusters in RGB images.

    Args:
        bundle: the model bundle folder.
        threads: onnxruntime intra-op threads (1 is the embedded figure).
        fusion: ``or`` (the paper's, at label level), ``vote``, ``learned`` (the graph's fused map),
            ``scored`` (the bundle's candidate scorer alone judges the image's circles, reading
            every classifier's map; no mask must also hold the disk) or ``auto`` (the default):
            ``scored`` when a CNN head is in use and the circles are the image's, else the bundle's
            own fusion (:func:`resolve_fusion`).
        fruit_diameter_px: expected fruit diameter at the working size (px), or ``"auto"`` to
            estimate it per image (:meth:`estimate_fruit_diameter`); default from the bundle.
        circle_method: override ``recognition.circle_method`` (``image``, ``distance`` or ``hough``).
        fruit_aspect: fruit height / width in the input images, or ``"auto"`` to estimate it per
            image (:meth:`estimate_fruit_aspect`); default from the bundle.
        classifiers: the classifiers whose labels are fused (default all four); one name gives that
            classifier alone, for ablations.
        overrides: nested ``{section: {key: value}}`` replacing values of the bundle's configuration
            (applied first; ``ConfigError`` when one is unknown or invalid).
        candidate_region: a judge's candidates are searched where the union of the maps exceeds
            this, in [0, 1); default the judge's own ``region_threshold`` (the masks' threshold
            without a judge). For fitting a judge (:mod:`~litchi_torch.training.judge.fit`).
        candidate_radius_min: the image circles' smallest radius (``recognition.candidates.radius_min_px``,
            px at a 40 px fruit); default the judge's own ``radius_min_px`` unless ``overrides``
            sets it (the configuration's without a judge). For fitting a judge.
        candidate_grid: the stride of a CNN head's grid candidates (px at a 40 px fruit, 0 = none);
            default the head's own ``grid_stride_px`` (0 without a head). For fitting a head.
        candidate_grid_region: the grid candidates stand where the union of the maps exceeds this;
            default where the searches look (``candidate_region``). For fitting a head
            (:data:`~litchi_torch.recognition.judge.cnn.GRID_FIT_THRESHOLD`).

    Raises:
        BundleError: the bundle is missing, of another version, or has no learned fusion when asked.
    """

    def __init__(
        self,
        bundle: str | Path,
        threads: int = 1,
        fusion: str | None = None,
        fruit_diameter_px: float | str | None = None,
        circle_method: str | None = None,
        classifiers: list[str] | tuple[str, ...] | None = None,
        overrides: dict[str, Any] | None = None,
        fruit_aspect: float | str | None = None,
        candidate_region: float | None = None,
        candidate_radius_min: float | None = None,
        candidate_grid: float | None = None,
        candidate_grid_region: float | None = None,
    ) -> None:
        self.bundle = Path(bundle)
        self.manifest: Manifest = read_manifest(bundle, FEATURE_NAMES)
        self.overrides = overrides or {}
        _check_run_time_overrides(self.overrides, self.bundle)
        cfg = with_overrides(self.manifest.config, self.overrides, "--set") if overrides else self.manifest.config
        if fruit_diameter_px == "auto":
            cfg = dataclasses.replace(cfg, image=dataclasses.replace(cfg.image, estimate_fruit_diameter=True))
        elif fruit_diameter_px is not None:
            cfg = cfg.with_fruit_diameter(float(fruit_diameter_px))
        if fruit_aspect == "auto":
            cfg = dataclasses.replace(cfg, image=dataclasses.replace(cfg.image, estimate_fruit_aspect=True))
        elif fruit_aspect is not None:
            cfg = cfg.with_fruit_aspect(float(fruit_aspect))
        if circle_method is not None:
            if circle_method not in ("distance", "hough", "image"):
                raise InputError(f"circle method must be 'distance', 'hough' or 'image', got '{circle_method}'")
            cfg = dataclasses.replace(
                cfg, recognition=dataclasses.replace(cfg.recognition, circle_method=circle_method)
            )
        fusion = fusion or AUTO
        if fusion not in (*FUSIONS, AUTO):
            raise InputError(f"fusion must be one of {', '.join((*FUSIONS, AUTO))}, got '{fusion}'")
        names = list(self.manifest.classifiers)
        self.classifiers = list(classifiers or names)
        unknown = sorted(set(self.classifiers) - set(names))
        if unknown or not self.classifiers:
            raise InputError(f"classifiers must be some of {names}, got {self.classifiers}")
        self.threads = threads
        self.session = make_session(Path(bundle) / GRAPH, threads, inputs=("rgb",), outputs=("probs", "fused"))
        # The bundle's learned candidate scorer (`litchi fit-scorer`), if it has one and it is in use.
        rc = cfg.recognition.judge
        self.scorer = read_scorer(bundle, threads, rc.flips, rc.scales, rc.group) if rc.enabled else None
        self.candidate_region, self.candidate_grid, self.candidate_grid_region, cfg = _candidate_search(
            cfg,
            self.scorer,
            candidate_region,
            candidate_radius_min,
            self.overrides,
            candidate_grid,
            candidate_grid_region,
        )
        self.cfg = cfg
        # Post-processing runs on the rescaled image, where a fruit is `window` px across.
        self.work_cfg = cfg.with_fruit_diameter(float(cfg.features.window))
        self.fusion = resolve_fusion(fusion, self.scorer, cfg)
        if self.fusion == "learned" and not self.manifest.training.get("fusion_tiles", {}).get("fit"):
            raise BundleError(
                f"{bundle} has no learned fusion (it was trained without pixel masks); use --fusion or|vote"
            )
        if self.fusion == "scored":
            if self.scorer is None:
                raise BundleError(
                    f"{bundle} has no candidate scorer in use; fit one with `litchi fit-scorer` or use --fusion or|vote|learned"
                )
            if cfg.recognition.circle_method != "image":
                raise InputError(
                    f"--fusion scored judges the image's candidate circles; it needs --circle-method image, not {cfg.recognition.circle_method}"
                )
        if cfg.recognition.judge.small_fruit_pass and not (
            isinstance(self.scorer, CandidateHead) and cfg.recognition.circle_method == "image"
        ):
            raise InputError(
                "recognition.judge.small_fruit_pass needs a bundle with a CNN head in use (`litchi fit-scorer`) and --circle-method image; set it to 0"
            )

    def working_image(self, image: np.ndarray, cfg: Config | None = None) -> tuple[np.ndarray, tuple[float, float]]:
        """The image resized so that a fruit of ``cfg.image.fruit_diameter_px`` (default: this
        recogniser's) is ``features.window`` px across and round, and the scales ``(x, y)``."""
        image = check_rgb_uint8(image)
        cfg = cfg or self.cfg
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

    def probability_maps(self, work: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Run the graph on a working image: ``probs (4, h, w)`` and ``fused (h, w)`` on the feature grid."""
        x = np.ascontiguousarray(work.transpose(2, 0, 1)[None], dtype=np.float32) / np.float32(255.0)
        probs, fused = self.session.run(None, {"rgb": x})
        return probs[0], fused[0, 0]

    def _maps(self, work: np.ndarray) -> dict[str, np.ndarray]:
        """The fruit maps that post-processing uses, at the working image's pixels: ``learned``, or
        one per classifier in use."""
        probs, fused = self.probability_maps(work)
        fc, work_hw = self.work_cfg.features, work.shape[:2]
        if self.fusion == "learned":
            return {"learned": upsample_to(fused, work_hw, window=fc.window, stride=fc.stride)}
        return {
            name: upsample_to(probs[k], work_hw, window=fc.window, stride=fc.stride)
            for k, name in enumerate(self.manifest.classifiers)
            if name in self.classifiers
        }

    def image_candidates(
        self, image: np.ndarray, diameter_share: float = 1.0, image_cfg: Config | None = None
    ) -> CandidateView:
        """Every candidate circle of an image, as a judge of candidates sees them (every blob, no
        rim test), with the working image and maps they were found on.

        Args:
            image: ``uint8 (H, W, 3)`` RGB, at this recogniser's (or its estimated) size and aspect.
            diameter_share: the working image is made for fruit this share of that size (the
                small-fruit pass's enlarged image, ``recognition.judge.small_fruit_pass``; 1 = the first pass).
            image_cfg: the image's configuration, if already known (:meth:`image_config`: the
                size estimate is the costly part).
        """
        cfg = self.image_config(image) if image_cfg is None else image_cfg
        work, scales = self.working_image(image, cfg.with_fruit_diameter(cfg.image.fruit_diameter_px * diameter_share))
        maps = self._maps(work)
        union = _union_map(maps)
        return CandidateView(work, maps, union, self._judged_candidates(work, union), scales, self._grid(union))

    @property
    def candidate_search(self) -> dict[str, float]:
        """Where this recogniser searches a judge's candidates, as a judge records it:
        ``{"region_threshold", "radius_min_px"}`` (:func:`~litchi_torch.recognition.judge.logistic.write_scorer`)."""
        return {
            "region_threshold": self.candidate_region,
            "radius_min_px": self.cfg.recognition.candidates.radius_min_px,
        }

    def _judged_candidates(self, work: np.ndarray, union: np.ndarray) -> CandidateSet:
        """Every candidate a judge sees: searched where the union of the maps exceeds
        ``candidate_region``. Below the masks' threshold, it also shows the judge fruit that the
        classifiers see only faintly (on the validation quarter of yisama train, 76 of 206 fruit
        without a candidate lay outside the masks; README)."""
        return candidate_set(work, self.work_cfg, union > self.candidate_region, rim_test=False)

    def _grid(self, union: np.ndarray) -> np.ndarray:
        """``(M, 3)`` grid candidates for a CNN head at the working scale, where the union exceeds
        ``candidate_grid_region``; none when off."""
        if not self.candidate_grid:
            return np.zeros((0, 3))
        wc = self.work_cfg
        return grid_candidates(
            union, wc.image.fruit_diameter_px / 2, wc.px(self.candidate_grid), self.candidate_grid_region
        )

    def _proposals(self, work: np.ndarray, union: np.ndarray) -> np.ndarray:
        """``(K, 3)`` the peaks of a CNN head's centre map at the working scale; none without one."""
        if not isinstance(self.scorer, CandidateHead) or self.scorer.proposals is None:
            return np.zeros((0, 3))
        return self.scorer.proposals.propose(work, union, self.work_cfg.image.fruit_diameter_px)

    def candidate_features(self, cands: CandidateSet, maps: dict[str, np.ndarray]) -> np.ndarray:
        """The logistic scorer's features of ``cands`` (:func:`~litchi_torch.recognition.judge.logistic.candidate_features`)."""
        cfg = self.work_cfg
        return candidate_features(
            cands, list(maps.values()), cfg.classifiers.probability_threshold, cfg.image.fruit_diameter_px / 2
        )

    def _ordered_candidates(
        self, work: np.ndarray, maps: dict[str, np.ndarray], union: np.ndarray | None = None
    ) -> np.ndarray:
        """The circles in the order the masks take them: ``(N, 3)`` in the searches' own order, or,
        with a judge of candidates, ``(N, 4)`` with its probability, most likely first and none
        below its threshold (it judges every blob; a CNN head has also moved each circle onto
        its fruit, and adds its box's aspect: ``(N, 5)``); the probability becomes the fruit's
        score. ``union``: :func:`_union_map` of ``maps``, if already computed."""
        union = _union_map(maps) if union is None else union
        if self.scorer is None:
            return image_circle_candidates(work, self.work_cfg, self._fruit_region(maps, union))
        cands = self._judged_candidates(work, union)
        if isinstance(self.scorer, CandidateHead):
            return self.scorer.select(
                work, union, _head_circles(cands, self._grid(union), self._proposals(work, union))
            )
        features = self.candidate_features(cands, maps)
        keep = self.scorer.order(features)
        return np.column_stack([cands.xyr[keep], self.scorer.probability(features[keep])])

    def _image_candidates(
        self,
        image: np.ndarray,
        image_cfg: Config,
        work: np.ndarray,
        maps: dict[str, np.ndarray],
        union: np.ndarray,
        scale: float,
    ) -> np.ndarray:
        """The circles the masks take, in the order they take them (:meth:`_ordered_candidates`),
        with the small-fruit pass's among them when it is on (:meth:`_small_fruit_candidates`).

        Args:
            image: the input image; image_cfg: its configuration (:meth:`image_config`).
            work, maps, union: its working image at ``image_cfg`` (input px -> working px
                ``scale`` along x), the maps in use there and their union.
        """
        cands = self._ordered_candidates(work, maps, union)
        if not self.cfg.recognition.judge.small_fruit_pass:
            return cands
        return _most_likely_first(cands, self._small_fruit_candidates(image, image_cfg, scale))

    def _small_fruit_candidates(self, image: np.ndarray, image_cfg: Config, scale: float) -> np.ndarray:
        """``(K, 5)`` the CNN head's fruit ``(x, y, r, p, aspect)`` in ``image`` enlarged for small
        fruit (``recognition.judge.small_fruit_pass``), those under ``small_fruit_keep`` of the expected
        diameter and at least ``small_fruit_min_score`` likely, in the working px of the first pass
        (input px -> working px ``scale`` along x).

        Why: the head and the maps know fruit near the working size. On the validation quarter of
        yisama train, 197 of 826 fruit are under 0.6 of the estimated diameter, and 0.61 of them
        are found against 0.82-0.87 of the others (README, "A small-fruit pass"). Enlarged so that
        such a fruit is the window across, they look like the fruit the head knows; the larger
        ones stay the first pass's, since at the enlarged size the head sees parts of them.
        """
        rc = self.cfg.recognition.judge
        small_cfg = image_cfg.with_fruit_diameter(image_cfg.image.fruit_diameter_px * rc.small_fruit_pass)
        work, (small_scale, _) = self.working_image(image, small_cfg)
        found = self._ordered_candidates(work, self._maps(work))
        ratio = scale / small_scale  # the pass's px -> the first pass's (the same along y: the aspect is shared)
        keep = (found[:, 2] * ratio < rc.small_fruit_keep * self.work_cfg.image.fruit_diameter_px / 2) & (
            found[:, 3] >= rc.small_fruit_min_score
        )
        return _rescale_circles(found[keep], ratio)

    def _fruit_region(self, maps: dict[str, np.ndarray], union: np.ndarray | None = None) -> np.ndarray:
        """``bool (h, w)``: where any map says fruit (``union``: :func:`_union_map` of ``maps``, if
        already computed)."""
        return (_union_map(maps) if union is None else union) > self.cfg.classifiers.probability_threshold

    def _region_at(self, image: np.ndarray, cfg: Config) -> tuple[np.ndarray, np.ndarray]:
        """The working image at ``cfg``'s fruit size and aspect, and where any map says fruit there."""
        work, _ = self.working_image(image, cfg)
        return work, self._fruit_region(self._maps(work))

    def estimate_fruit_diameter(self, image: np.ndarray, cfg: Config | None = None) -> float | None:
        """This image's fruit diameter at the working size (px, as ``image.fruit_diameter_px``), or
        ``None`` when too few fruit were seen to tell (ours, beyond the paper).

        Photographs taken at unknown distances show fruit 3x larger in one image than in the next.
        One step recognises the image at a diameter, takes the region where any map says fruit,
        fits it with verified inscribed circles (the ``distance`` method, radii
        ``image.estimate_radius_range`` times the expected radius), and returns the area-weighted
        mean of their radii, ``sum r^3 / sum r^2``. Each circle counts by its area: counted one
        each, the many small circles (skin texture, gaps between fruit) outvote the few large
        fruit. The region is used rather than the image's circles because the maps cover a fruit
        much larger than the window whole, while its skin gives small image circles. More steps
        start each from the previous answer (``image.estimate_steps``).

        Args:
            image: ``uint8 (H, W, 3)`` RGB.
            cfg: where to start, and the fruit aspect (default: this recogniser's configuration).
        """
        cfg = cfg or self.cfg
        found = None
        for _ in range(cfg.image.estimate_steps):
            start = cfg if found is None else cfg.with_fruit_diameter(found)
            step = self._diameter_from_region(self._region_at(image, start)[1], image.shape[:2], start)
            if step is None:
                break
            found = step
        return found

    def _diameter_from_region(self, region: np.ndarray, image_hw: tuple[int, int], cfg: Config) -> float | None:
        """One step of :meth:`estimate_fruit_diameter`: the diameter that ``region`` (found at
        ``cfg.image.fruit_diameter_px``) shows."""
        ic, rc, wc = cfg.image, self.work_cfg.recognition, self.work_cfg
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
        # The working image must stay at least one window across.
        h, w = image_hw
        largest = _fit(w, h, cfg) * min(w, h / ic.fruit_aspect)
        return float(min(max(d, 4.0), largest, 1000.0))

    def estimate_fruit_aspect(self, image: np.ndarray, cfg: Config | None = None) -> float | None:
        """This image's fruit height / width (as ``image.fruit_aspect``), or ``None`` when too little
        fruit was seen to tell (ours, beyond the paper; see :mod:`~litchi_torch.recognition.aspect`).

        The image is recognised once at ``cfg``'s diameter and aspect; the edges of the fruit region
        tell how much the fruit there are still stretched, on top of that aspect. An answer within
        ``image.aspect_tolerance`` of round is 1.

        Args:
            image: ``uint8 (H, W, 3)`` RGB.
            cfg: the diameter and aspect to look at it with (default: this recogniser's configuration).
        """
        cfg = cfg or self.cfg
        work, region = self._region_at(image, cfg)
        residual = estimate_fruit_aspect(
            work, region, self.work_cfg.px(self.work_cfg.recognition.candidates.blur_sigma_px)
        )
        if residual is None:
            return None
        lo, hi = _aspect_limits(image.shape[1], image.shape[0], cfg)
        aspect = min(max(cfg.image.fruit_aspect * residual, lo), hi)
        # Litchi are a little oval themselves, and a circle fits them as well as an ellipse would.
        return 1.0 if abs(math.log(aspect)) <= math.log(cfg.image.aspect_tolerance) else float(aspect)

    def image_config(self, image: np.ndarray) -> Config:
        """The configuration this image is recognised with: this recogniser's, with the fruit aspect
        and the fruit diameter estimated where ``image.estimate_*`` ask for it.

        The aspect is estimated first, at the configured size, then the size on the image that
        estimate unstretched, then the aspect again (``image.aspect_steps``) at that size and on
        that image: the first estimate leans towards round, and the classifiers' region is better
        at the right size.

        Raises:
            InputError: ``image`` is not ``uint8 (H, W, 3)``, is grey, or a fruit of the configured
                size would be under :data:`MIN_FRUIT_PX` in it (estimates start from that size).
        """
        cfg = self.cfg
        _check_fruit_fits(check_rgb_uint8(image), cfg)
        _check_colour(image)
        ic = cfg.image
        steps = ic.aspect_steps if ic.estimate_fruit_aspect else 0
        if steps:
            cfg = self._with_estimated_aspect(image, cfg)
        if ic.estimate_fruit_diameter:
            diameter = self.estimate_fruit_diameter(image, cfg)
            if diameter is not None:
                cfg = cfg.with_fruit_diameter(diameter)
        for _ in range(steps - 1):
            cfg = self._with_estimated_aspect(image, cfg)
        return cfg

    def _with_estimated_aspect(self, image: np.ndarray, cfg: Config) -> Config:
        aspect = self.estimate_fruit_aspect(image, cfg)
        return cfg if aspect is None else cfg.with_fruit_aspect(aspect)

    def recognise(self, image: np.ndarray) -> Recognition:
        """Fruit circles and clusters of one ``uint8 (H, W, 3)`` RGB image (input pixel coordinates)."""
        t0 = time.perf_counter()
        image_cfg = self.image_config(image)
        work, (sx, sy) = self.working_image(image, image_cfg)
        maps = self._maps(work)
        t1 = time.perf_counter()
        cfg = self.work_cfg
        work_hw = work.shape[:2]
        per: dict[str, list[Circle]] = {}
        cands = None
        union = _union_map(maps)
        if cfg.recognition.circle_method == "image":
            # The image's own circles, searched once where any map says fruit, shared by the masks.
            cands = self._image_candidates(image, image_cfg, work, maps, union, sx)
        if self.fusion == "learned":
            fruit = find_circles(maps["learned"], cfg, source="learned", candidates=cands)
        elif self.fusion == "scored":
            # One label set, the scorer's: its features read every map, so no mask must also hold
            # the disk; the union of the maps gives the fruit's mask boxes. A judge's circles sit
            # on their fruit, so the same-circle merge would mostly join small touching fruit
            # (README, "The same fruit twice").
            scored_cfg = dataclasses.replace(
                cfg,
                recognition=dataclasses.replace(
                    cfg.recognition, candidates=dataclasses.replace(cfg.recognition.candidates, min_fill=0.0)
                ),
            )
            fruit = find_circles(
                union, scored_cfg, source="scored", candidates=cands, merge=cfg.recognition.judge.merge
            )
        else:
            for name, prob in maps.items():
                per[name] = find_circles(prob, cfg, source=name, candidates=cands)
            merge = cfg.px(cfg.recognition.merge_distance_px)
            fruit = fuse_or(per, merge) if self.fusion == "or" else fuse_vote(per, merge, cfg.classifiers.vote_min)
        clusters_work = cluster_fruit(
            fruit, work_hw, cfg.px(cfg.recognition.clusters.link_distance_px), cfg.recognition.clusters.label_source
        )
        if cfg.recognition.label_source == "circle":
            # The mask boxes were for the cluster boxes only; the fruit labels are the circles' squares.
            fruit = [dataclasses.replace(c, extent=None) for c in fruit]
            per = {k: [dataclasses.replace(c, extent=None) for c in v] for k, v in per.items()}
        t2 = time.perf_counter()
        h, w = image.shape[:2]
        fruit_in = [_to_input(c, sx, sy) for c in fruit]
        clusters = [
            dataclasses.replace(
                cl,
                box=_box_to_input(cl.box, sx, sy, w, h),
                seen_box=None if cl.seen_box is None else _box_to_input(cl.seen_box, sx, sy, w, h),
            )
            for cl in clusters_work
        ]
        return Recognition(
            fruit=fruit_in,
            clusters=clusters,
            per_classifier={k: [_to_input(c, sx, sy) for c in v] for k, v in per.items()},
            scale=sx,
            image_size=(w, h),
            fusion=self.fusion,
            fruit_diameter_px=image_cfg.image.fruit_diameter_px,
            fruit_aspect=image_cfg.image.fruit_aspect,
            scored=self.scorer is not None and cfg.recognition.circle_method == "image",
            timing_ms={"graph": (t1 - t0) * 1e3, "postprocess": (t2 - t1) * 1e3},
        )


def _rescale_circles(rows: np.ndarray, ratio: float) -> np.ndarray:
    """``(N, C)`` circles ``(x, y, r, ...)`` of one working image in the px of another, ``ratio``
    times its size (pixel centres, as :func:`_px_to_input`); the other columns are kept."""
    out = np.array(rows, np.float64)  # a copy
    out[:, :2] = _px_to_input(out[:, :2], 1.0 / ratio)
    out[:, 2] *= ratio
    return out


def _most_likely_first(first: np.ndarray, second: np.ndarray) -> np.ndarray:
    """``(N + M, C)`` two lists of judged circles ``(x, y, r, p, ...)`` as one, most likely first;
    ties keep ``first``'s before ``second``'s and each list's own order."""
    rows = np.vstack([first, second])
    return rows[np.argsort(-rows[:, 3], kind="stable")]


def _union_map(maps: dict[str, np.ndarray]) -> np.ndarray:
    """``(h, w)``: the element-wise maximum of the maps (not ``np.max`` over a stacked copy of
    them, which moves 4x the memory)."""
    return functools.reduce(np.maximum, maps.values())


def _box_to_input(
    box: tuple[float, float, float, float], sx: float, sy: float, width: int, height: int
) -> tuple[float, float, float, float]:
    """A working-px box in input px, clipped to the image."""
    x1, y1, x2, y2 = _box_px_to_input(box, sx, sy)
    return (max(0.0, x1), max(0.0, y1), min(width - 1.0, x2), min(height - 1.0, y2))
