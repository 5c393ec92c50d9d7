"""Typed configuration: every constant of the paper and every choice of ours, in one validated tree.

A configuration is a tree of frozen dataclasses whose defaults are the packaged YAML
``litchi_torch/defaults.yaml`` (read with :mod:`importlib.resources`, so an installed wheel has
them too; ``configs/paper.yaml`` is the same file). The dataclasses hold each key's type, range and
meaning, the YAML its value and where it comes from: a key lacking in either fails at import.
:func:`load_config` reads a YAML file over the defaults and rejects unknown keys, wrong types and
out-of-range values with a :class:`~litchi_torch.errors.ConfigError` that names the key and the
file; a key of the layout before the sub-sections (:data:`RENAMED_KEYS`) is named with its new path.

Sections follow their readers: ``recognition`` (with ``masks``, ``circles``, ``candidates``,
``judge`` and ``clusters``), ``stereo`` (``calibration``, ``matching``), ``metrics`` (evaluation
only) and ``synthetic`` (the renderer only, its rig included).

Pixel constants of the paper are given at the paper's working size, where a fruit is about 40 px
across (section 2.3). :meth:`Config.px` scales them to another expected fruit diameter, so one
configuration serves images of any resolution.

Example:
    >>> cfg = load_config()
    >>> cfg.recognition.clusters.link_distance_px
    44.0
    >>> cfg.with_fruit_diameter(80).px(cfg.recognition.clusters.link_distance_px)
    88.0
"""

from __future__ import annotations

import copy
import dataclasses
import math
import typing
from collections.abc import Callable
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any, Literal

import yaml

from litchi_torch.errors import ConfigError

__all__ = [
    "Config",
    "ImageConfig",
    "FeatureConfig",
    "ClassifierConfig",
    "MaskConfig",
    "CircleConfig",
    "CandidateConfig",
    "JudgeConfig",
    "ClusterConfig",
    "RecognitionConfig",
    "StereoCalibrationConfig",
    "StereoMatchingConfig",
    "StereoConfig",
    "MetricsConfig",
    "TrainingConfig",
    "SyntheticConfig",
    "DEFAULTS_RESOURCE",
    "RENAMED_KEYS",
    "load_config",
    "with_overrides",
    "config_from_dict",
    "config_to_dict",
    "upgrade_config_dict",
]

#: The packaged defaults, a resource of :mod:`litchi_torch`.
DEFAULTS_RESOURCE = "defaults.yaml"
#: The fruit diameter (px) at which the paper's pixel constants hold (section 2.3).
REFERENCE_FRUIT_DIAMETER_PX = 40.0

#: Key paths of the layout before the sub-sections -> their paths now (None: removed, read nowhere).
#: Bundles store their configuration, so :func:`upgrade_config_dict` maps theirs; a user's YAML
#: with an old key gets a :class:`ConfigError` naming the new one.
RENAMED_KEYS: dict[str, str | None] = {
    "recognition.dilation_radius_px": "recognition.masks.dilation_radius_px",
    "recognition.mask_morphology": "recognition.masks.morphology",
    "recognition.closing_radius_px": "recognition.masks.closing_radius_px",
    "recognition.min_blob_fraction": "recognition.masks.min_blob_fraction",
    "recognition.fill_holes": "recognition.masks.fill_holes",
    "recognition.hough_radius_min_px": "recognition.circles.radius_min_px",
    "recognition.hough_radius_max_px": "recognition.circles.radius_max_px",
    "recognition.radius_widen": "recognition.circles.radius_widen",
    "recognition.hough_sensitivity": "recognition.circles.hough_sensitivity",
    "recognition.min_new_fraction": "recognition.circles.min_new_fraction",
    "recognition.min_support": "recognition.circles.min_support",
    "recognition.min_fill": "recognition.circles.min_fill",
    "recognition.hough_candidates": "recognition.circles.hough_candidates",
    "recognition.image_radius_min_px": "recognition.candidates.radius_min_px",
    "recognition.image_radius_max_px": "recognition.candidates.radius_max_px",
    "recognition.image_blur_sigma_px": "recognition.candidates.blur_sigma_px",
    "recognition.image_canny_high": "recognition.candidates.canny_high",
    "recognition.image_circularity": "recognition.candidates.circularity",
    "recognition.image_min_fill": "recognition.candidates.min_fill",
    "recognition.image_nms": "recognition.candidates.nms",
    "recognition.image_mask_weight": "recognition.candidates.mask_weight",
    "recognition.image_fine_radius_max_px": "recognition.candidates.fine_radius_max_px",
    "recognition.image_fine_circularity": "recognition.candidates.fine_circularity",
    "recognition.image_fine_blur_sigma_px": "recognition.candidates.fine_blur_sigma_px",
    "recognition.image_blob_scales": "recognition.candidates.blob_scales",
    "recognition.image_blob_rim_share": "recognition.candidates.blob_rim_share",
    "recognition.image_blob_rim_drop": "recognition.candidates.blob_rim_drop",
    "recognition.candidate_scorer": "recognition.judge.enabled",
    "recognition.scored_merge": "recognition.judge.merge",
    "recognition.head_flips": "recognition.judge.flips",
    "recognition.head_scales": "recognition.judge.scales",
    "recognition.head_group": "recognition.judge.group",
    "recognition.small_fruit_pass": "recognition.judge.small_fruit_pass",
    "recognition.small_fruit_keep": "recognition.judge.small_fruit_keep",
    "recognition.small_fruit_min_score": "recognition.judge.small_fruit_min_score",
    "recognition.link_distance_px": "recognition.clusters.link_distance_px",
    "recognition.cluster_label_source": "recognition.clusters.label_source",
    "recognition.cluster_distance_px": "synthetic.cluster_distance_px",
    "recognition.missed_fraction": "metrics.missed_fraction",
    "recognition.iou_threshold": "metrics.iou_threshold",
    "stereo.baseline_mm": "synthetic.baseline_mm",
    "stereo.focal_length_mm": "synthetic.focal_length_mm",
    "stereo.pixel_size_um": "synthetic.pixel_size_um",
    "stereo.sensor_width": "synthetic.sensor_width",
    "stereo.sensor_height": "synthetic.sensor_height",
    "stereo.board_views": "synthetic.board_views",
    "stereo.board_pattern": "stereo.calibration.board_pattern",
    "stereo.square_mm": "stereo.calibration.square_mm",
    "stereo.min_calibration_views": "stereo.calibration.min_views",
    "stereo.rectify_alpha": "stereo.calibration.rectify_alpha",
    "stereo.ncc_threshold": "stereo.matching.ncc_threshold",
    "stereo.min_depth_mm": "stereo.matching.min_depth_mm",
    "stereo.max_depth_mm": "stereo.matching.max_depth_mm",
    "stereo.row_tolerance_px": "stereo.matching.row_tolerance_px",
    "stereo.subpixel": "stereo.matching.subpixel",
    "stereo.match_channel": "stereo.matching.channel",
    "stereo.match_blur_sigma_px": "stereo.matching.blur_sigma_px",
    "stereo.ordering_constraint": "stereo.matching.ordering_constraint",
    "stereo.size_prior": "stereo.matching.size_prior",
    "stereo.fruit_fallback": "stereo.matching.fruit_fallback",
    "stereo.max_mean_difference": "stereo.matching.max_mean_difference",
    "stereo.consistency_px": "stereo.matching.consistency_px",
    "stereo.fruit_diameter_range_mm": "stereo.matching.fruit_diameter_range_mm",
    "stereo.radius_tolerance": "stereo.matching.radius_tolerance",
    "features.directionality_bins": None,
}


def _check_value(value: Any, tp: Any, key: str, lo: float | None, hi: float | None, where: str) -> Any:
    """Validate one leaf value against its annotated type and range; return it normalised."""
    origin = typing.get_origin(tp)
    if origin is Literal:
        choices = typing.get_args(tp)
        if value not in choices:
            raise ConfigError(f"{where}: '{key}' must be one of {list(choices)}, got {value!r}")
        return value
    if origin is list:
        (item_tp,) = typing.get_args(tp)
        if not isinstance(value, list):
            raise ConfigError(f"{where}: '{key}' must be a list, got {type(value).__name__}")
        return [_check_value(v, item_tp, f"{key}[{i}]", lo, hi, where) for i, v in enumerate(value)]
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{where}: '{key}' must be true or false, got {value!r}")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{where}: '{key}' must be an integer, got {value!r}")
    elif tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{where}: '{key}' must be a number, got {value!r}")
        value = float(value)
        if not math.isfinite(value):  # NaN passes every range check below
            raise ConfigError(f"{where}: '{key}' must be a finite number, got {value}")
    elif tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{where}: '{key}' must be a string, got {value!r}")
        return value
    if (lo is not None and value < lo) or (hi is not None and value > hi):
        raise ConfigError(f"{where}: '{key}' = {value} is out of range [{lo}, {hi}]")
    return value


def _packaged_defaults() -> tuple[dict[str, Any], str]:
    """The packaged defaults as nested dicts, and where they were read (for messages)."""
    resource = resources.files(__package__).joinpath(DEFAULTS_RESOURCE)
    return yaml.safe_load(resource.read_text(encoding="utf-8")), f"{__package__}/{DEFAULTS_RESOURCE}"


_DEFAULTS, _DEFAULTS_WHERE = _packaged_defaults()


def _f(lo: float | None = None, hi: float | None = None, doc: str = "") -> Any:
    """A leaf field with an inclusive valid range checked by the loader; :func:`_section` gives it
    its default."""
    return field(metadata={"lo": lo, "hi": hi, "doc": doc})


def _section(path: str) -> Callable[[type], type]:
    """Make a class a frozen dataclass whose defaults are the packaged YAML's values at ``path``
    (dotted, ``""`` for the whole tree); a sub-section's default is its own dataclass's.

    Raises:
        ConfigError: the YAML lacks a key of the class, has one the class lacks, or a value is invalid.
    """

    def wrap(cls: type) -> type:
        values: Any = _DEFAULTS
        for part in filter(None, path.split(".")):
            values = values.get(part) if isinstance(values, dict) else None
        if not isinstance(values, dict):
            raise ConfigError(f"{_DEFAULTS_WHERE}: '{path}' must be a mapping")
        hints = typing.get_type_hints(cls)
        extra = sorted(set(values) - set(hints))
        if extra:
            raise ConfigError(f"{_DEFAULTS_WHERE}: '{_join(path, extra[0])}' is not a key of {cls.__name__}")
        for name, tp in hints.items():
            key = _join(path, name)
            if dataclasses.is_dataclass(tp):
                setattr(cls, name, field(default_factory=tp))
                continue
            if name not in values:
                raise ConfigError(f"{_DEFAULTS_WHERE}: '{key}' is missing")
            meta = cls.__dict__[name].metadata
            value = _check_value(values[name], tp, key, meta["lo"], meta["hi"], _DEFAULTS_WHERE)
            kind = {"default_factory": lambda v=value: list(v)} if isinstance(value, list) else {"default": value}
            setattr(cls, name, field(metadata=meta, **kind))
        return dataclass(frozen=True)(cls)

    return wrap


def _join(prefix: str, key: str) -> str:
    return f"{prefix}.{key}" if prefix else key


@_section("image")
class ImageConfig:
    """Working image geometry (paper section 2.2-2.3)."""

    working_width: int = _f(32, 8192, "width the pipeline resizes each image to (px)")
    working_height: int = _f(32, 8192, "height the pipeline resizes each image to (px)")
    fruit_diameter_px: float = _f(4, 1000, "expected fruit diameter at the working size (px)")
    estimate_fruit_diameter: bool = _f(doc="estimate each image's fruit diameter from its own circles (ours)")
    estimate_radius_range: list[float] = _f(0.05, 20, "radii searched for the estimate, times the expected radius")
    estimate_min_fruit: int = _f(1, 1000, "fewest fruit an estimate needs; with fewer the configured diameter holds")
    estimate_steps: int = _f(1, 20, "estimation steps, each starting from the previous answer")
    fruit_aspect: float = _f(
        0.25, 4, "fruit height / width in the input image; 1 = round, 1.5 = stretched 1.5x vertically"
    )
    estimate_fruit_aspect: bool = _f(doc="estimate each image's fruit aspect from its edges (ours)")
    aspect_tolerance: float = _f(1, 4, "an estimated aspect within this factor of round counts as round")
    aspect_steps: int = _f(
        1, 10, "aspect estimation steps: the first at the configured size, the next after the size estimate"
    )


@_section("features")
class FeatureConfig:
    """Colour components and Tamura texture approximations (section 2.4.1)."""

    window: int = _f(8, 256, "side of the square texture / colour window (px)")
    stride: int = _f(1, 16, "output stride of the feature map (px); must divide window")
    colour_window: int = _f(4, 256, "side of the centred window the colour means cover (px); <= window")
    coarseness_max_k: int = _f(1, 6, "largest coarseness scale k (windows 2^1..2^k px)")
    edge_threshold: float = _f(0, 255, "t, gradient magnitude threshold on a 0..255 scale")
    line_distance: int = _f(1, 16, "d, co-occurrence distance along the edge (px)")
    regularity_subwindows: int = _f(2, 8, "sub-windows per side for regularity")
    contrast_power: float = _f(0, 1, "n in F_con = sigma / alpha4^n")
    coarseness_temperature: float = _f(1e-5, 1, "softmax temperature of the soft S_best arg-max (grey 0..1)")
    edge_softness: float = _f(1e-3, 16, "width of the sigmoid edge threshold (grey levels, 0..255)")
    illumination_norm: Literal["none", "grey_world", "local_contrast"] = _f(
        doc="optional normalisation before the features (paper's future work)"
    )


@_section("classifiers")
class ClassifierConfig:
    """The four classifiers and their fusion (sections 2.4.2-2.4.3)."""

    knn_k: int = _f(1, 101, "k of the cosine kNN (paper: not given)")
    knn_soft_temperature: float = _f(1e-4, 10, "temperature of the soft, differentiable kNN")
    knn_soft: bool = _f(doc="use the soft kNN (softmax over the top-k similarities) instead of the vote")
    knn_grid_step: int = _f(1, 4, "the kNN votes every this many feature cells, bilinear in between (speed)")
    bayes_var_smoothing: float = _f(0, 1, "share of the largest feature variance added to every variance")
    bp_hidden: int = _f(1, 64, "J, hidden sigmoid units of the BP net (eq. 5)")
    bp_epochs: int = _f(1, 100000, "full-batch training epochs of the BP net")
    bp_lr: float = _f(1e-6, 10, "Adam learning rate of the BP net")
    svm_c: float = _f(1e-6, 1e6, "soft-margin penalty C of the linear SVM")
    svm_epochs: int = _f(1, 100000, "training epochs of the linear SVM")
    svm_loss: Literal["squared_hinge", "hinge"] = _f(doc="soft-margin loss of the linear SVM")
    fusion: Literal["or", "vote", "learned"] = _f(doc="how the four classifiers are fused")
    vote_min: int = _f(1, 4, "classifiers that must agree under majority vote")
    fusion_hidden: int = _f(1, 64, "hidden channels of the learned fusion")
    fusion_epochs: int = _f(1, 100000, "full-batch training epochs of the learned fusion")
    fusion_lr: float = _f(1e-6, 10, "learning rate of the learned fusion")
    probability_threshold: float = _f(0, 1, "probability above which a pixel is fruit")


@_section("recognition.masks")
class MaskConfig:
    """The classifiers' fruit masks (section 2.4.3). Pixel values are at 40 px fruit."""

    morphology: Literal["close", "dilate"] = _f(
        doc="disk closing keeps fruit size (ours); dilate grows blobs by the radius (paper)"
    )
    dilation_radius_px: float = _f(0, 200, "radius of the disk dilation (paper: disk 10)")
    closing_radius_px: float = _f(0, 200, "radius of the disk closing (ours); 0 = no morphology")
    min_blob_fraction: float = _f(0, 1, "blobs below this share of a fruit's area are dropped")
    fill_holes: bool = _f(doc="fill every enclosed hole of the mask after the morphology")


@_section("recognition.circles")
class CircleConfig:
    """The circles of a mask: the paper's HoughCircles and our distance peaks (section 2.4.3)."""

    radius_min_px: float = _f(1, 500, "smallest circle radius searched in a mask (px)")
    radius_max_px: float = _f(1, 500, "largest circle radius searched in a mask (px)")
    radius_widen: float = _f(1, 4, "the radius range is widened by this factor both ways")
    hough_sensitivity: float = _f(0, 1, "imfindcircles sensitivity (paper: 0.97)")
    min_new_fraction: float = _f(0, 1, "distance method: share of a new disk not yet covered")
    min_support: float = _f(0, 1, "distance method: share of a circle's outline on the boundary")
    min_fill: float = _f(0, 1, "distance method: share of a circle's disk inside the mask")
    hough_candidates: bool = _f(doc="distance method: also verify HoughCircles circles as candidates")


@_section("recognition.candidates")
class CandidateConfig:
    """The image method's candidate circles, from the image's edges and bright blobs (ours)."""

    radius_min_px: float = _f(1, 500, "smallest circle radius searched (px; a judge of candidates records its own)")
    radius_max_px: float = _f(1, 500, "largest circle radius searched (px)")
    blur_sigma_px: float = _f(0, 50, "blur of the edge channel, hides the skin texture (px)")
    canny_high: float = _f(1, 1000, "Canny high threshold of HoughCircles (0..255 levels)")
    circularity: float = _f(0.01, 1, "HOUGH_GRADIENT_ALT circle perfectness (param2)")
    min_fill: float = _f(0, 1, "share of a circle's disk inside the classifier's mask")
    nms: float = _f(0, 2, "centres closer than this times the larger radius are one fruit")
    mask_weight: float = _f(0, 1, "weight of the blurred fruit region in the searched channel (0 = edges only)")
    fine_radius_max_px: float = _f(
        0, 500, "second search at 2x resolution for radii radius_min_px..this (px); 0 = none"
    )
    fine_circularity: float = _f(0.01, 1, "HOUGH_GRADIENT_ALT param2 of the second search")
    fine_blur_sigma_px: float = _f(0, 50, "blur of the edge channel for the second search (px)")
    blob_scales: int = _f(
        0, 32, "scales of the bright-blob candidates (scale-normalised LoG) over the radius range; 0 = none"
    )
    blob_rim_share: float = _f(0, 1, "share of a blob's rim where the edge channel falls outward steeply enough")
    blob_rim_drop: float = _f(0, 255, "outward fall of the edge channel that counts as rim (0..255 levels per px)")


@_section("recognition.judge")
class JudgeConfig:
    """The learned judge of candidate circles (CNN head or logistic scorer, ``litchi fit-scorer``; ours)."""

    enabled: bool = _f(
        doc="image method: order and judge the candidates by the bundle's judge, when it has one (litchi fit-scorer)"
    )
    merge: bool = _f(
        doc="fusion scored: also merge the judge's circles by the same-circle rule (recognition.merge_distance_px); "
        "off: the centre rule candidates.nms alone tells the same fruit"
    )
    flips: Literal[1, 2, 4] = _f(
        doc="a CNN head's second look averages this many mirror images of each crop (1 = none, the fastest)"
    )
    scales: list[float] = _f(
        0.5,
        2,
        "a CNN head's second look also takes one look at a crop of each of these times the circle's radius, "
        "averaged in with the mirrors ([] = none)",
    )
    group: float = _f(
        0,
        0.5,
        "a CNN head's second look is taken once for corrected circles within this many radii and this log-radius "
        "of an earlier one, which share it (0 = each its own, slower)",
    )
    small_fruit_pass: float = _f(
        0,
        0.95,
        "a CNN head also judges the image enlarged so that a fruit this share of the expected diameter is the "
        "window across (0 = off)",
    )
    small_fruit_keep: float = _f(
        0.05, 1, "of that pass, the fruit under this share of the expected diameter join the first pass's candidates"
    )
    small_fruit_min_score: float = _f(
        0, 1, "of those, only the ones the head judged at least this likely join (0 = all the head keeps)"
    )


@_section("recognition.clusters")
class ClusterConfig:
    """A / B / C clusters of recognised fruit (section 2.4.4). Pixel values are at 40 px fruit."""

    link_distance_px: float = _f(
        0, 1000, "recognised fruit whose circle centres are closer are linked into one cluster (px)"
    )
    label_source: Literal["circle", "mask", "union"] = _f(
        doc="cluster box: union of the members' circle squares (paper), of their mask boxes, or of both (ours)"
    )


@_section("recognition")
class RecognitionConfig:
    """Masks, circles, labels and clusters (sections 2.4.3-2.4.4). Pixel values are at 40 px fruit."""

    circle_method: Literal["distance", "hough", "image"] = _f(
        doc="distance-transform peaks (ours), HoughCircles of the mask (paper) or of the image's edges (ours)"
    )
    merge_distance_px: float = _f(0, 500, "circles whose centres are closer are one (px)")
    label_source: Literal["circle", "mask"] = _f(
        doc="fruit label: the circle's square (paper; a CNN head's aspect shapes it) or the box of the mask pixels "
        "it owns (ours)",
    )
    label_reach: float = _f(1, 4, "mask labels: owned pixels lie within this many radii of the centre")
    masks: MaskConfig
    circles: CircleConfig
    candidates: CandidateConfig
    judge: JudgeConfig
    clusters: ClusterConfig


@_section("stereo.calibration")
class StereoCalibrationConfig:
    """The chessboard calibration of the rig (section 2.1; ``litchi calibrate``)."""

    board_pattern: list[int] = _f(2, 100, "inner corners of the chessboard (cols, rows)")
    square_mm: float = _f(0.1, 1000, "chessboard square size (mm)")
    min_views: int = _f(3, 200, "fewest chessboard pairs a calibration accepts")
    rectify_alpha: float = _f(0, 1, "stereoRectify free scaling: 0 crops to valid pixels, 1 keeps all")


@_section("stereo.matching")
class StereoMatchingConfig:
    """NCC matching of the clusters in the right view (section 2.5)."""

    ncc_threshold: float = _f(-1, 1, "a match needs at least this NCC (section 2.5.2)")
    min_depth_mm: float = _f(1, 1e6, "nearest fruit searched for (mm); sets the max disparity")
    max_depth_mm: float = _f(1, 1e6, "farthest fruit searched for (mm); sets the min disparity")
    row_tolerance_px: int = _f(0, 50, "rows searched above and below the epipolar row (px)")
    subpixel: bool = _f(doc="refine the NCC peak with a parabola (beyond the paper)")
    channel: Literal["grey", "r_minus_b", "r_minus_g"] = _f(doc="image NCC compares (paper: grey)")
    blur_sigma_px: float = _f(0, 100, "Gaussian blur of both views before NCC (px at 40 px fruit; 0 = off)")
    ordering_constraint: bool = _f(doc="matches keep the clusters' left-to-right order (section 2.5.2)")
    size_prior: bool = _f(doc="search each cluster only at the disparities its fruit's pixel size allows")
    fruit_diameter_range_mm: list[float] = _f(1, 1000, "smallest and largest real fruit diameter (mm)")
    fruit_fallback: bool = _f(doc="a cluster whose box finds no match is matched by its fruit (ours)")
    max_mean_difference: float = _f(0, 1, "a match whose mean differs from the box's by more is rejected (ours)")
    consistency_px: int = _f(
        0,
        1000,
        "a match's right window, matched back into the left view, must land within this of the box (px; 0 = off; ours)",
    )
    radius_tolerance: float = _f(0, 0.9, "relative error allowed on a recognised fruit radius")


@_section("stereo")
class StereoConfig:
    """The rig's calibration and NCC matching (sections 2.1, 2.5)."""

    calibration: StereoCalibrationConfig
    matching: StereoMatchingConfig


@_section("metrics")
class MetricsConfig:
    """What the evaluation counts as found (section 3.1); the recogniser never reads it."""

    missed_fraction: float = _f(0, 1, "a fruit recognised below this share of its area is missed")
    iou_threshold: float = _f(0, 1, "IoU for box-level true positives")


@_section("training")
class TrainingConfig:
    """Patch sampling and training (section 2.4.2)."""

    patch_size: int = _f(8, 256, "side of a training patch (px)")
    fruit_patches: int = _f(1, 1000000, "fruit patches to sample (paper: 150)")
    background_patches: int = _f(1, 1000000, "non-fruit patches to sample")
    background_max_overlap: float = _f(0, 1, "largest share of a non-fruit patch on annotated fruit")
    fruit_window: Literal["box", "median", "expected"] = _f(
        doc="fruit crop: the fruit's box (paper) | a fruit-scale window at the image's median | expected fruit size",
    )
    near_miss_share: float = _f(0, 1, "share of non-fruit patches centred just outside a fruit's outline")
    hard_negatives: int = _f(
        0,
        100000,
        "non-fruit windows the first fit calls fruit, added for a second fit "
        "(0 = off; scaled down with a patch shortfall)",
    )
    near_miss_distance_px: list[float] = _f(
        0, 1000, "[nearest, farthest] distance of a near-miss centre from fruit (px at a 40 px window)"
    )
    heldout_fraction: float = _f(0, 0.9, "share of patches held out for the report")
    seed: int = _f(0, 2**31 - 1, "seed of every random choice in training")
    finetune_epochs: int = _f(0, 10000, "end-to-end fine-tuning epochs on whole images (0 = off)")
    finetune_lr: float = _f(1e-6, 10, "learning rate of end-to-end fine-tuning")

    def __post_init__(self) -> None:
        d = self.near_miss_distance_px
        if len(d) != 2 or d[0] > d[1]:
            raise ConfigError(f"training.near_miss_distance_px must be [nearest, farthest], got {d}")


@_section("synthetic")
class SyntheticConfig:
    """The synthetic orchard renderer and its rig (the paper's cameras, section 2.1; our addition)."""

    baseline_mm: float = _f(1, 10000, "distance between the camera centres (mm)")
    focal_length_mm: float = _f(0.1, 1000, "lens focal length (mm)")
    pixel_size_um: float = _f(0.1, 100, "sensor pixel pitch (um)")
    sensor_width: int = _f(16, 16384, "sensor width (px)")
    sensor_height: int = _f(16, 16384, "sensor height (px)")
    board_views: int = _f(3, 200, "views of the calibration board rendered (paper: 15)")
    cluster_distance_px: float = _f(
        0, 1000, "the paper's cluster rule for the truth: fruit whose centres are closer share a cluster (px)"
    )
    fruit_diameter_mm: float = _f(5, 100, "mean litchi diameter (mm)")
    depth_range_mm: list[float] = _f(50, 1e5, "fruit distance from the cameras (mm)")
    camera_rotation_deg: float = _f(0, 10, "small rotation of the right camera (deg)")
    distortion_k1: float = _f(-1, 1, "radial distortion k1 of both cameras")
    distortion_p1: float = _f(-0.1, 0.1, "tangential distortion p1 of both cameras")
    depth_shape: list[float] = _f(0.1, 100, "Beta(a, b) of the bunch depth within depth_range_mm")
    min_fruit: int = _f(1, 100, "fewest fruit in a scene")
    max_fruit: int = _f(1, 100, "most fruit in a scene")
    bunch_size_weights: list[float] = _f(0, 100, "weights of bunch sizes 1, 2, 3...")
    canopy_leaves: int = _f(0, 10000, "leaves of the canopy behind the fruit (mean)")
    blur_sigma_px: float = _f(0, 10, "optical blur (Gaussian sigma, px at 640x480)")
    noise_std: float = _f(0, 0.2, "sensor noise (std, image values in [0, 1])")


@_section("")
class Config:
    """The whole configuration. Sections mirror the pipeline's stages."""

    image: ImageConfig
    features: FeatureConfig
    classifiers: ClassifierConfig
    recognition: RecognitionConfig
    stereo: StereoConfig
    metrics: MetricsConfig
    training: TrainingConfig
    synthetic: SyntheticConfig

    def __post_init__(self) -> None:
        f = self.features
        if f.window % f.stride:
            raise ConfigError(f"features.window ({f.window}) must be a multiple of features.stride ({f.stride})")
        if f.colour_window > f.window or (f.window - f.colour_window) % (2 * f.stride):
            # Centred on the texture window's cell centre only when both span an even or an odd
            # number of strides.
            raise ConfigError(
                f"features.colour_window ({f.colour_window}) must be at most features.window ({f.window}) and "
                f"differ from it by a multiple of 2 x features.stride ({2 * f.stride})"
            )
        c = self.recognition.circles
        if c.radius_min_px > c.radius_max_px:
            raise ConfigError("recognition.circles.radius_min_px must not exceed recognition.circles.radius_max_px")
        m = self.stereo.matching
        if m.min_depth_mm >= m.max_depth_mm:
            raise ConfigError("stereo.matching.min_depth_mm must be below stereo.matching.max_depth_mm")
        r = self.image.estimate_radius_range
        if len(r) != 2 or r[0] >= r[1]:
            raise ConfigError(f"image.estimate_radius_range must be [smallest, largest], got {r}")
        d = m.fruit_diameter_range_mm
        if len(d) != 2 or d[0] > d[1]:
            raise ConfigError(f"stereo.matching.fruit_diameter_range_mm must be [smallest, largest], got {d}")

    @property
    def scale(self) -> float:
        """Expected fruit diameter over the paper's 40 px: the factor for every pixel constant."""
        return self.image.fruit_diameter_px / REFERENCE_FRUIT_DIAMETER_PX

    def px(self, value_at_40px: float) -> float:
        """Scale a pixel constant given at a 40 px fruit diameter to the configured diameter."""
        return float(value_at_40px) * self.scale

    def with_fruit_diameter(self, diameter_px: float) -> Config:
        """A copy with another expected fruit diameter (px)."""
        if not 4 <= diameter_px <= 1000:
            raise ConfigError(f"fruit diameter must be within [4, 1000] px, got {diameter_px}")
        return dataclasses.replace(self, image=dataclasses.replace(self.image, fruit_diameter_px=float(diameter_px)))

    def with_fruit_aspect(self, aspect: float) -> Config:
        """A copy with another fruit aspect (height / width in the input image)."""
        if not 0.25 <= aspect <= 4:
            raise ConfigError(f"fruit aspect must be within [0.25, 4], got {aspect}")
        return dataclasses.replace(self, image=dataclasses.replace(self.image, fruit_aspect=float(aspect)))


def _unknown_key(key: str, known: list[str], where: str) -> ConfigError:
    """The error for an unknown key: its new path if it was renamed, else the known keys there."""
    if key in RENAMED_KEYS:
        new = RENAMED_KEYS[key]
        now = f"it is now '{new}'" if new else "it was removed (nothing read it); delete it"
        return ConfigError(f"{where}: '{key}' is a key of an older layout: {now}")
    return ConfigError(f"{where}: unknown key '{key}'; known keys here: {', '.join(known)}")


def _build(cls: type, data: Any, prefix: str, where: str) -> Any:
    if not isinstance(data, dict):
        raise ConfigError(f"{where}: '{prefix or 'top level'}' must be a mapping, got {type(data).__name__}")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - set(fields))
    if unknown:
        raise _unknown_key(_join(prefix, unknown[0]), sorted(fields), where)
    kwargs: dict[str, Any] = {}
    for name, value in data.items():
        key = _join(prefix, name)
        tp = hints[name]
        if dataclasses.is_dataclass(tp):
            kwargs[name] = _build(tp, value, key, where)
        else:
            meta = fields[name].metadata
            kwargs[name] = _check_value(value, tp, key, meta.get("lo"), meta.get("hi"), where)
    try:
        return cls(**kwargs)
    except ConfigError as exc:
        raise ConfigError(f"{where}: {exc}") from None


def config_from_dict(data: dict[str, Any] | None, where: str = "<dict>") -> Config:
    """Build a validated :class:`Config` from a nested mapping (missing keys take the defaults)."""
    return _build(Config, data or {}, "", where)


def config_to_dict(cfg: Config) -> dict[str, Any]:
    """The configuration as plain nested dicts (for manifests and YAML)."""
    return dataclasses.asdict(cfg)


def upgrade_config_dict(data: dict[str, Any] | None) -> dict[str, Any]:
    """A stored configuration (nested dicts, e.g. a bundle manifest's) in the current layout.

    Keys of the layout before the sub-sections move to their paths in :data:`RENAMED_KEYS`, removed
    ones are dropped, every other key stays as it is (so a current configuration passes unchanged).
    The result is validated by :func:`config_from_dict` as any other.

    Raises:
        ConfigError: a key is set at both its old and its new path.
    """
    out = copy.deepcopy(data) if isinstance(data, dict) else {}
    for old, new in RENAMED_KEYS.items():
        section, key = old.split(".")
        values = out.get(section)
        if not isinstance(values, dict) or key not in values:
            continue
        value = values.pop(key)
        if new is None:
            continue
        *parents, leaf = new.split(".")
        node = out
        for part in parents:
            node = node.setdefault(part, {})
            if not isinstance(node, dict):
                break
        else:
            if leaf in node:
                raise ConfigError(f"'{old}' and '{new}' are both set; '{old}' is the older name of '{new}'")
            node[leaf] = value
    return out


def with_overrides(cfg: Config, overrides: dict[str, Any], where: str = "overrides") -> Config:
    """``cfg`` with some values replaced, given as nested ``{section: {key: value}}`` (sub-sections
    nest further, ``{"recognition": {"judge": {"enabled": False}}}``) and validated as a file's
    values are (a bundle's configuration with command-line ``--set`` values)."""
    return config_from_dict(_merge(config_to_dict(cfg), overrides), where)


def load_config(path: str | Path | None = None, overrides: dict[str, Any] | None = None) -> Config:
    """Load and validate a YAML configuration.

    Args:
        path: a YAML file over the packaged defaults; ``None``: the packaged defaults alone.
        overrides: nested mapping merged over the file's values (for command-line options).

    Raises:
        ConfigError: the file is missing or not YAML, or a key is unknown, renamed, mistyped or out
            of range.
    """
    where = str(path) if path is not None else _DEFAULTS_WHERE
    data: Any = {}
    if path is not None:
        try:
            data = yaml.safe_load(Path(path).read_text(encoding="utf-8")) or {}
        except FileNotFoundError:
            raise ConfigError(f"config file not found: {where}") from None
        except OSError as exc:  # a folder, no permission
            raise ConfigError(f"cannot read the config file {where}: {exc.strerror or exc}; pass a YAML file") from None
        except (yaml.YAMLError, UnicodeDecodeError) as exc:
            raise ConfigError(f"{where}: not valid YAML ({str(exc).splitlines()[0]})") from None
    if overrides:
        data = _merge(data, overrides)
    return config_from_dict(data, where)


def _merge(base: Any, over: dict[str, Any]) -> dict[str, Any]:
    out = dict(base) if isinstance(base, dict) else {}
    for key, value in over.items():
        out[key] = _merge(out.get(key), value) if isinstance(value, dict) else value
    return out
