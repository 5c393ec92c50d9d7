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

from litchi_torch.config.loading import config_from_dict, config_to_dict, load_config, with_overrides
from litchi_torch.config.migration import RENAMED_KEYS, upgrade_config_dict
from litchi_torch.config.schema import (
    DEFAULTS_RESOURCE,
    REFERENCE_FRUIT_DIAMETER_PX,
    CandidateConfig,
    CircleConfig,
    ClassifierConfig,
    ClusterConfig,
    Config,
    FeatureConfig,
    ImageConfig,
    JudgeConfig,
    MaskConfig,
    MetricsConfig,
    RecognitionConfig,
    StereoCalibrationConfig,
    StereoConfig,
    StereoMatchingConfig,
    SyntheticConfig,
    TrainingConfig,
)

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
    "REFERENCE_FRUIT_DIAMETER_PX",
    "RENAMED_KEYS",
    "load_config",
    "with_overrides",
    "config_from_dict",
    "config_to_dict",
    "upgrade_config_dict",
]
