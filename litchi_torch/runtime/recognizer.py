"""Fruit and cluster recognition with an exported bundle: onnxruntime + numpy + OpenCV, no torch.

:class:`Recognizer` composes the stages, each in its own module: the configuration an image is
recognised with (:mod:`~litchi_torch.runtime.estimates`), its working image, where a fruit is the
bundle's window across, and the way back to input px (:mod:`~litchi_torch.runtime.coordinates`),
the graph's fruit maps there, the candidate circles (:mod:`~litchi_torch.runtime.candidates`), the
label fusion (:mod:`~litchi_torch.runtime.fusion`) and the A / B / C clusters
(:func:`~litchi_torch.recognition.clusters.cluster_fruit`).
"""

from __future__ import annotations

import copy
import dataclasses
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from litchi_torch.config import Config, with_overrides
from litchi_torch.errors import BundleError, ConfigError, InputError
from litchi_torch.feature_maps import FEATURE_NAMES
from litchi_torch.io import check_rgb_uint8
from litchi_torch.recognition import Circle, Cluster, cluster_fruit, upsample_to
from litchi_torch.recognition.detector import Detector, read_detector
from litchi_torch.recognition.judge.cnn import CnnJudge
from litchi_torch.recognition.judge.files import read_judge
from litchi_torch.runtime import coordinates, estimates
from litchi_torch.runtime.bundle import DEFAULT_BUNDLE, GRAPH, Manifest, read_manifest
from litchi_torch.runtime.candidates import (
    CandidateFinder,
    CandidateSearch,
    CandidateView,
    default_search,
    judge_config,
    with_radius_min,
)
from litchi_torch.runtime.coordinates import circle_to_input, cluster_to_input, working_config, working_scale
from litchi_torch.runtime.fusion import (
    AUTO,
    FUSIONS,
    fruit_region,
    fuse_labels,
    fusion_name,
    resolve_fusion,
    union_map,
)
from litchi_torch.sessions import make_session

__all__ = ["AUTO", "FUSIONS", "Recognition", "Recognizer", "resolve_fusion", "working_scale"]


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
            configured one, or this image's estimate (``image.estimate_fruit_diameter``); the
            detector's: the median diameter of the fruit it found, in input px (scale 1).
        fruit_aspect: the fruit height / width in the input image used: the configured one, or
            this image's estimate (``image.estimate_fruit_aspect``).
        judged: whether the bundle's judge of candidates chose the circles (then a fruit's score is
            its probability; else its share of the disk in the mask).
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
    judged: bool = False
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


def _with_options(
    cfg: Config, fruit_diameter_px: float | str | None, fruit_aspect: float | str | None, circle_method: str | None
) -> Config:
    """``cfg`` with a recogniser's options: a fruit diameter and aspect, each a value or ``"auto"``
    (estimated per image), and a circle method (see :class:`Recognizer`); ``None`` keeps ``cfg``'s.

    Raises:
        InputError: an unknown circle method; ``ConfigError`` for a diameter or aspect out of range.
    """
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
        cfg = dataclasses.replace(cfg, recognition=dataclasses.replace(cfg.recognition, circle_method=circle_method))
    return cfg


class Recognizer:
    """Loads a bundle once and recognises fruit and clusters in RGB images.

    Args:
        bundle: the model bundle folder (default: the packaged one,
            :data:`~litchi_torch.runtime.bundle.DEFAULT_BUNDLE`).
        threads: onnxruntime intra-op threads (1 is the embedded figure).
        fusion: ``or`` (the paper's, at label level), ``vote``, ``learned`` (the graph's fused map),
            ``judge`` (the bundle's judge of candidates alone judges the image's circles, reading
            every classifier's map; no mask must also hold the disk) or ``auto`` (the default):
            ``judge`` when a CNN judge is in use and the circles are the image's, else the bundle's
            own fusion (:func:`~litchi_torch.runtime.fusion.resolve_fusion`); ``detector`` (the
            bundle's learned detector alone, on the whole image; ``auto`` when it has one and no
            CNN judge). An
            earlier version's name (``scored``) is read as the current one.
        fruit_diameter_px: expected fruit diameter at the working size (px), or ``"auto"`` to
            estimate it per image (:meth:`estimate_fruit_diameter`); default from the bundle.
        circle_method: override ``recognition.circle_method`` (``image``, ``distance`` or ``hough``).
        classifiers: the classifiers whose labels are fused (default all four); one name gives that
            classifier alone, for ablations.
        overrides: nested ``{section: {key: value}}`` replacing values of the bundle's configuration
            (applied first; ``ConfigError`` when one is unknown or invalid).
        fruit_aspect: fruit height / width in the input images, or ``"auto"`` to estimate it per
            image (:meth:`estimate_fruit_aspect`); default from the bundle.

    Attributes:
        cfg: the configuration images are recognised with, before their estimates.
        work_cfg: ``cfg`` at the working size, where a fruit is ``features.window`` px across.
        judge: the bundle's judge of candidates in use (``litchi fit-judge``), or ``None``.
        detector: the bundle's fruit detector (``litchi fit-detector``), or ``None``.
        search: where its candidates are searched (:class:`~litchi_torch.runtime.candidates.CandidateSearch`:
            as it was fitted; :meth:`with_search` for another).
        finder: the candidate stage (:class:`~litchi_torch.runtime.candidates.CandidateFinder`).
        fusion: the label fusion in use (never ``auto``).

    Raises:
        BundleError: the bundle is missing, of another version, or has no learned fusion when asked.
    """

    def __init__(
        self,
        bundle: str | Path = DEFAULT_BUNDLE,
        threads: int = 1,
        fusion: str | None = None,
        fruit_diameter_px: float | str | None = None,
        circle_method: str | None = None,
        classifiers: list[str] | tuple[str, ...] | None = None,
        overrides: dict[str, Any] | None = None,
        fruit_aspect: float | str | None = None,
    ) -> None:
        self.bundle = Path(bundle)
        self.manifest: Manifest = read_manifest(bundle, FEATURE_NAMES)
        self.overrides = overrides or {}
        _check_run_time_overrides(self.overrides, self.bundle)
        cfg = with_overrides(self.manifest.config, self.overrides, "--set") if overrides else self.manifest.config
        cfg = _with_options(cfg, fruit_diameter_px, fruit_aspect, circle_method)
        fusion = fusion_name(fusion or AUTO)
        if fusion not in (*FUSIONS, AUTO):
            raise InputError(f"fusion must be one of {', '.join((*FUSIONS, AUTO))}, got '{fusion}'")
        names = list(self.manifest.classifiers)
        self.classifiers = list(classifiers or names)
        unknown = sorted(set(self.classifiers) - set(names))
        if unknown or not self.classifiers:
            raise InputError(f"classifiers must be some of {names}, got {self.classifiers}")
        self.threads = threads
        self.session = make_session(Path(bundle) / GRAPH, threads, inputs=("rgb",), outputs=("probs", "fused"))
        # The bundle's judge of candidates, if it has one and it is in use.
        rc = cfg.recognition.judge
        self.judge = read_judge(bundle, threads, rc.flips, rc.scales, rc.group) if rc.enabled else None
        cfg = judge_config(cfg, self.judge, self.overrides)
        self._use_search(default_search(self.judge, cfg), cfg)
        self.detector: Detector | None = read_detector(bundle, threads)
        self.fusion = resolve_fusion(fusion, self.judge, cfg, self.detector is not None)
        self._check_fusion()

    def _use_search(self, search: CandidateSearch, cfg: Config) -> None:
        self.search, self.cfg = search, cfg
        # Post-processing runs on the rescaled image, where a fruit is `window` px across.
        self.work_cfg = working_config(cfg)
        self.finder = CandidateFinder(self.judge, search, self.work_cfg, self.maps)

    def _check_fusion(self) -> None:
        """Refuse a fusion or small-fruit pass that this bundle and configuration cannot run.

        Raises:
            BundleError: ``learned`` without a learned fusion, ``judge`` without a judge.
            InputError: ``judge`` or the small-fruit pass without the image's circles (the pass
                also needs a CNN judge).
        """
        bundle, rc = self.bundle, self.cfg.recognition
        if self.fusion == "detector" and self.detector is None:
            raise BundleError(
                f"{bundle} has no detector; fit one with `litchi fit-detector` or use --fusion or|vote|learned"
            )
        if self.fusion == "learned" and not self.manifest.training.get("fusion_tiles", {}).get("fit"):
            raise BundleError(
                f"{bundle} has no learned fusion (it was trained without pixel masks); use --fusion or|vote"
            )
        if self.fusion == "judge":
            if self.judge is None:
                raise BundleError(
                    f"{bundle} has no judge of candidates in use; fit one with `litchi fit-judge` "
                    "or use --fusion or|vote|learned"
                )
            if rc.circle_method != "image":
                raise InputError(
                    "--fusion judge judges the image's candidate circles; it needs --circle-method image, "
                    f"not {rc.circle_method}"
                )
        if rc.judge.small_fruit_pass and not (isinstance(self.judge, CnnJudge) and rc.circle_method == "image"):
            raise InputError(
                "recognition.judge.small_fruit_pass needs a bundle with a CNN judge in use (`litchi fit-judge`) "
                "and --circle-method image; set it to 0"
            )

    def with_search(self, search: CandidateSearch) -> Recognizer:
        """This recogniser searching a judge's candidates as ``search`` says, its session and judge
        shared: a judge is fitted on the candidates it will see at inference
        (:mod:`~litchi_torch.training.judge.fit`, ``litchi fit-judge --region-threshold
        --radius-min --grid-stride``). ``search.radius_min_px`` replaces the configuration's
        smallest radius, a ``--set`` one included.

        Raises:
            InputError: the radius is outside 1 px..``recognition.candidates.radius_max_px``.
        """
        other = copy.copy(self)
        other._use_search(search, with_radius_min(self.cfg, search.radius_min_px))
        return other

    def working_image(self, image: np.ndarray, cfg: Config | None = None) -> tuple[np.ndarray, tuple[float, float]]:
        """The image resized so that a fruit of ``cfg.image.fruit_diameter_px`` (default: this
        recogniser's) is ``features.window`` px across and round, and the scales ``(x, y)``
        (:func:`~litchi_torch.runtime.coordinates.working_image`)."""
        return coordinates.working_image(image, cfg or self.cfg)

    def probability_maps(self, work: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Run the graph on a working image: ``probs (4, h, w)`` and ``fused (h, w)`` on the feature grid."""
        x = np.ascontiguousarray(work.transpose(2, 0, 1)[None], dtype=np.float32) / np.float32(255.0)
        probs, fused = self.session.run(None, {"rgb": x})
        return probs[0], fused[0, 0]

    def maps(self, work: np.ndarray) -> dict[str, np.ndarray]:
        """The fruit maps that post-processing uses, ``(h, w)`` each at the ``uint8 (h, w, 3)``
        working image's pixels: ``learned`` alone for that fusion, else one per classifier in use,
        in the bundle's order."""
        probs, fused = self.probability_maps(work)
        fc, work_hw = self.work_cfg.features, work.shape[:2]
        if self.fusion == "learned":
            return {"learned": upsample_to(fused, work_hw, window=fc.window, stride=fc.stride)}
        return {
            name: upsample_to(probs[k], work_hw, window=fc.window, stride=fc.stride)
            for k, name in enumerate(self.manifest.classifiers)
            if name in self.classifiers
        }

    def fruit_region(self, image: np.ndarray, cfg: Config) -> tuple[np.ndarray, np.ndarray]:
        """The working image of ``image`` at ``cfg``'s fruit size and aspect, ``uint8 (h, w, 3)``, and
        ``bool (h, w)`` where any map says fruit there: how the estimates look at an image
        (:data:`~litchi_torch.runtime.estimates.RegionAt`)."""
        work, _ = self.working_image(image, cfg)
        return work, fruit_region(union_map(self.maps(work)), self.cfg)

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
        return self.finder.view(work, self.maps(work), scales)

    def estimate_fruit_diameter(self, image: np.ndarray, cfg: Config | None = None) -> float | None:
        """This image's fruit diameter at the working size (px, as ``image.fruit_diameter_px``), or
        ``None`` when too few fruit were seen to tell (:func:`~litchi_torch.runtime.estimates.estimate_diameter`).

        Args:
            image: ``uint8 (H, W, 3)`` RGB.
            cfg: where to start, and the fruit aspect (default: this recogniser's configuration).
        """
        return estimates.estimate_diameter(image, cfg or self.cfg, self.fruit_region)

    def estimate_fruit_aspect(self, image: np.ndarray, cfg: Config | None = None) -> float | None:
        """This image's fruit height / width (as ``image.fruit_aspect``), or ``None`` when too little
        fruit was seen to tell (:func:`~litchi_torch.runtime.estimates.estimate_aspect`).

        Args:
            image: ``uint8 (H, W, 3)`` RGB.
            cfg: the diameter and aspect to look at it with (default: this recogniser's configuration).
        """
        return estimates.estimate_aspect(image, cfg or self.cfg, self.fruit_region)

    def image_config(self, image: np.ndarray) -> Config:
        """The configuration this image is recognised with: this recogniser's, with the fruit aspect
        and the fruit diameter estimated where ``image.estimate_*`` ask for it
        (:func:`~litchi_torch.runtime.estimates.image_config`).

        Raises:
            InputError: ``image`` is not ``uint8 (H, W, 3)``, is grey, or a fruit of the configured
                size would be under :data:`~litchi_torch.runtime.coordinates.MIN_FRUIT_PX` in it.
        """
        return estimates.image_config(image, self.cfg, self.fruit_region)

    def recognise(self, image: np.ndarray) -> Recognition:
        """Fruit circles and clusters of one ``uint8 (H, W, 3)`` RGB image (input pixel coordinates)."""
        if self.fusion == "detector":
            return self.detect(image)
        t0 = time.perf_counter()
        image_cfg = self.image_config(image)
        work, (sx, sy) = self.working_image(image, image_cfg)
        maps = self.maps(work)
        t1 = time.perf_counter()
        cfg = self.work_cfg
        union = union_map(maps)
        cands = None
        if cfg.recognition.circle_method == "image":
            # The image's own circles, searched once where any map says fruit, shared by the masks.
            cands = self.finder.find(image, image_cfg, work, maps, union, sx)
        fruit, per = fuse_labels(maps, union, cands, cfg, self.fusion)
        clusters = cluster_fruit(
            fruit,
            work.shape[:2],
            cfg.px(cfg.recognition.clusters.link_distance_px),
            cfg.recognition.clusters.label_source,
        )
        if cfg.recognition.label_source == "circle":
            # The mask boxes were for the cluster boxes only; the fruit labels are the circles' squares.
            fruit = [dataclasses.replace(c, extent=None) for c in fruit]
            per = {k: [dataclasses.replace(c, extent=None) for c in v] for k, v in per.items()}
        t2 = time.perf_counter()
        h, w = image.shape[:2]
        return Recognition(
            fruit=[circle_to_input(c, sx, sy) for c in fruit],
            clusters=[cluster_to_input(cl, sx, sy, w, h) for cl in clusters],
            per_classifier={k: [circle_to_input(c, sx, sy) for c in v] for k, v in per.items()},
            scale=sx,
            image_size=(w, h),
            fusion=self.fusion,
            fruit_diameter_px=image_cfg.image.fruit_diameter_px,
            fruit_aspect=image_cfg.image.fruit_aspect,
            judged=self.judge is not None and cfg.recognition.circle_method == "image",
            timing_ms={"graph": (t1 - t0) * 1e3, "postprocess": (t2 - t1) * 1e3},
        )

    def detect(self, image: np.ndarray) -> Recognition:
        """Fruit and clusters of one ``uint8 (H, W, 3)`` RGB image by the bundle's detector alone
        (input px). The clusters link fruit closer than ``recognition.detector.link_diameters`` times
        the median diameter of the fruit found, so no fruit size is guessed.

        Raises:
            BundleError: the bundle has no detector.
            InputError: ``image`` is not ``uint8 (H, W, 3)`` RGB, or is grey.
        """
        if self.detector is None:
            raise BundleError(f"{self.bundle} has no detector; fit one with `litchi fit-detector`")
        estimates.check_colour(check_rgb_uint8(image))
        t0 = time.perf_counter()
        dc = self.cfg.recognition.detector
        fruit = self.detector.detect(image, dc.max_side_px, dc.nms_iou, dc.max_fruit)
        t1 = time.perf_counter()
        h, w = image.shape[:2]
        diameter = float(np.median([2 * c.r for c in fruit])) if fruit else self.cfg.image.fruit_diameter_px
        clusters = cluster_fruit(fruit, (h, w), dc.link_diameters * diameter, "mask")
        return Recognition(
            fruit=fruit,
            clusters=clusters,
            per_classifier={},
            scale=1.0,
            image_size=(w, h),
            fusion=self.fusion,
            fruit_diameter_px=diameter,
            fruit_aspect=1.0,
            timing_ms={"graph": (t1 - t0) * 1e3, "postprocess": (time.perf_counter() - t1) * 1e3},
        )
