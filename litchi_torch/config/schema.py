"""The configuration's schema: one frozen dataclass per section, its defaults read from the packaged YAML.

Each leaf is declared with :func:`_f` (its type by annotation, its inclusive range and meaning);
:func:`_section` gives it the value of ``litchi_torch/defaults.yaml`` at the section's path and
fails at import when the YAML and the class disagree on a key. A sub-section is a field whose type
is another section's dataclass. Loading files over these defaults is in
:mod:`litchi_torch.config.loading`.
"""

from __future__ import annotations

import dataclasses
import math
import typing
from collections.abc import Callable
from dataclasses import dataclass, field
from importlib import resources
from typing import Any, Literal

import yaml

from litchi_torch.errors import ConfigError

#: The packaged defaults, a resource of :mod:`litchi_torch`.
_PACKAGE = "litchi_torch"
DEFAULTS_RESOURCE = "defaults.yaml"
#: The fruit diameter (px) at which the paper's pixel constants hold (section 2.3).
REFERENCE_FRUIT_DIAMETER_PX = 40.0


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
    resource = resources.files(_PACKAGE).joinpath(DEFAULTS_RESOURCE)
    return yaml.safe_load(resource.read_text(encoding="utf-8")), f"{_PACKAGE}/{DEFAULTS_RESOURCE}"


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
    knn_prototypes: int = _f(
        0, 100000, "prototypes the kNN bank is compressed to, each class its share (0 = every training vector)"
    )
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
    """The learned judge of candidate circles (CNN or logistic judge, ``litchi fit-judge``; ours)."""

    enabled: bool = _f(
        doc="image method: order and judge the candidates by the bundle's judge, when it has one (litchi fit-judge)"
    )
    merge: bool = _f(
        doc="fusion judge: also merge the judge's circles by the same-circle rule (recognition.merge_distance_px); "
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


@_section("recognition.detector")
class DetectorConfig:
    """The learned fruit detector (``litchi fit-detector``; ours): how an image is shown to it and
    how its peaks become fruit. Pixel values are the input image's, not at 40 px fruit."""

    max_side_px: int = _f(64, 8192, "an image whose longer side is over this is reduced to it before the detector (px)")
    nms_iou: float = _f(0, 1, "of two fruit boxes that overlap by more than this IoU, the less likely goes")
    max_fruit: int = _f(1, 100000, "the most fruit kept per image (the most likely)")
    link_diameters: float = _f(
        0, 20, "fruit it finds whose centres are closer than this many times their median diameter are one cluster"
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
    detector: DetectorConfig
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
    outside_weight: float = _f(
        0.01, 1, "NCC weight of a cluster box's pixels away from its recognised fruit (1 = plain NCC)"
    )
    support_colour_lab: float = _f(
        0, 1000, "adaptive support weights: CIELab distance to the box centre's colour that weighs e^-1 (0 = off)"
    )
    support_spatial_share: float = _f(
        0.01, 10, "adaptive support weights: distance from the box centre that weighs e^-2, as a share of its side"
    )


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
