"""The typed configuration: defaults equal the paper's constants; every mistake names key and file."""

from __future__ import annotations

import json
from importlib import resources
from pathlib import Path

import pytest
import yaml

from litchi_torch.config import Config, config_from_dict, config_to_dict, load_config, with_overrides
from litchi_torch.errors import BundleError, ConfigError
from litchi_torch.runtime.bundle import read_manifest

ROOT = Path(__file__).resolve().parents[2]
PAPER_YAML = ROOT / "configs" / "paper.yaml"
#: configs/paper.yaml as the code wrote and read it before the configuration had sub-sections.
PAPER_BEFORE_SECTIONS = Path(__file__).parent / "data" / "paper_before_sections.yaml"


def _packaged_text() -> str:
    return resources.files("litchi_torch").joinpath("defaults.yaml").read_text(encoding="utf-8")


def _leaves(tree: dict, prefix: str = "") -> dict[str, object]:
    """``{"a.b.c": value}`` of a nested mapping."""
    out: dict[str, object] = {}
    for key, value in tree.items():
        path = f"{prefix}.{key}" if prefix else key
        out.update(_leaves(value, path) if isinstance(value, dict) else {path: value})
    return out


def test_paper_yaml_matches_the_paper() -> None:
    cfg = load_config()
    assert (cfg.image.working_width, cfg.image.working_height) == (640, 480)  # sec. 2.2
    assert cfg.features.window == 40 and cfg.training.fruit_patches == 150  # sec. 2.4.2
    assert cfg.classifiers.bp_hidden == 7  # eq. 5
    assert cfg.recognition.masks.dilation_radius_px == 10 and cfg.recognition.merge_distance_px == 15  # 2.4.3
    assert cfg.synthetic.cluster_distance_px == 40  # 2.3 / 2.4.4
    assert cfg.stereo.matching.ncc_threshold == 0.6 and cfg.synthetic.baseline_mm == 200  # 2.5.2 / 2.1
    assert cfg.stereo.calibration.board_pattern == [11, 8] and cfg.synthetic.board_views == 15  # 2.1
    assert cfg.metrics.missed_fraction == 0.25  # 3.1


def test_every_key_of_paper_yaml_has_a_section_comment() -> None:
    lines = [ln for ln in _packaged_text().splitlines() if ln.startswith("  ") and not ln.rstrip().endswith(":")]
    assert lines and all("#" in ln for ln in lines), [ln for ln in lines if "#" not in ln]


def test_packaged_defaults_are_every_default_value() -> None:
    """The dataclasses' defaults, the packaged YAML and configs/paper.yaml hold the same values,
    key by key, and configs/paper.yaml is the packaged file byte for byte."""
    packaged = yaml.safe_load(_packaged_text())
    assert _leaves(config_to_dict(Config())) == _leaves(packaged)
    assert _leaves(config_to_dict(load_config(PAPER_YAML))) == _leaves(packaged)
    assert PAPER_YAML.read_text(encoding="utf-8") == _packaged_text()


def test_pixel_constants_scale_with_fruit_diameter() -> None:
    cfg = load_config().with_fruit_diameter(80)
    assert cfg.px(cfg.recognition.clusters.link_distance_px) == 88.0
    assert cfg.px(cfg.recognition.merge_distance_px) == 30.0


@pytest.mark.parametrize(
    "text, message",
    [
        ("features:\n  windw: 40\n", "unknown key 'features.windw'"),
        ("features:\n  window: forty\n", "'features.window' must be an integer"),
        ("stereo:\n  matching:\n    ncc_threshold: 3.0\n", r"'stereo.matching.ncc_threshold' = 3.0 is out of range"),
        (
            "recognition:\n  judge:\n    flip: 2\n",
            "unknown key 'recognition.judge.flip'; known keys here: enabled, flips",
        ),
        ("recognition:\n  judge: 2\n", "'recognition.judge' must be a mapping"),
        (
            "recognition:\n  head_flips: 2\n",
            "'recognition.head_flips' is a key of an older layout: it is now 'recognition.judge.flips'",
        ),
        ("stereo:\n  match_channel: grey\n", "it is now 'stereo.matching.channel'"),
        ("features:\n  directionality_bins: 16\n", "'features.directionality_bins' .* removed"),
        ("classifiers:\n  fusion: and\n", "'classifiers.fusion' must be one of"),
        ("features:\n  window: 42\n", "multiple of features.stride"),
        ("image: [1, 2]\n", "'image' must be a mapping"),
        ("features: {window: 40\n", "not valid YAML"),
        ("training:\n  near_miss_distance_px: [8.0, 2.0]\n", r"near_miss_distance_px must be \[nearest, farthest\]"),
        ("training:\n  near_miss_share: 1.5\n", r"'training.near_miss_share' = 1.5 is out of range"),
        ("training:\n  fruit_window: crop\n", "'training.fruit_window' must be one of"),
        (
            "synthetic:\n  cluster_distance_px: .nan\n",
            "'synthetic.cluster_distance_px' must be a finite number, got nan",
        ),
        ("image:\n  fruit_diameter_px: .inf\n", "'image.fruit_diameter_px' must be a finite number, got inf"),
    ],
)
def test_bad_config_names_key_and_file(tmp_path, text: str, message: str) -> None:
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    with pytest.raises(ConfigError, match=message) as info:
        load_config(path)
    assert str(path) in str(info.value) and "\n" not in str(info.value)


def test_missing_file(tmp_path) -> None:
    with pytest.raises(ConfigError, match="not found"):
        load_config(tmp_path / "none.yaml")
    with pytest.raises(ConfigError, match="cannot read the config file .*: Is a directory; pass a YAML file"):
        load_config(tmp_path)


def test_overrides_are_validated() -> None:
    assert load_config(overrides={"training": {"seed": 3}}).training.seed == 3
    with pytest.raises(ConfigError, match="training.seed"):
        load_config(overrides={"training": {"seed": -1}})


def test_nested_overrides_reach_sub_sections() -> None:
    overrides = {"recognition": {"judge": {"enabled": False, "flips": 2}}, "image": {"fruit_aspect": 2}}
    cfg = with_overrides(Config(), overrides)
    assert (cfg.recognition.judge.enabled, cfg.recognition.judge.flips, cfg.image.fruit_aspect) == (False, 2, 2.0)
    assert cfg.recognition.judge.scales == [0.87, 1.15]  # the rest of the sub-section keeps its values
    with pytest.raises(ConfigError, match="it is now 'recognition.judge.enabled'"):
        with_overrides(Config(), {"recognition": {"candidate_scorer": False}})


def _old_bundle(folder: Path, config: dict) -> Path:
    """A bundle folder whose manifest stores ``config`` as the code before the sub-sections wrote it."""
    folder.mkdir()
    manifest = {
        "format": "litchi_torch.bundle",
        "version": 1,
        "feature_names": [],
        "classifiers": ["bayes", "knn", "bp", "svm"],
        "config": config,
    }
    (folder / "manifest.json").write_text(json.dumps(manifest))
    (folder / "model.onnx").write_bytes(b"")
    return folder


def test_an_old_layout_manifest_loads_with_the_same_values(tmp_path) -> None:
    old = yaml.safe_load(PAPER_BEFORE_SECTIONS.read_text(encoding="utf-8"))
    # The file holds the defaults of its time; the matcher's blur has been 1 px since.
    then = load_config(overrides={"stereo": {"matching": {"blur_sigma_px": 4.0}}})
    assert read_manifest(_old_bundle(tmp_path / "paper", old), check_graph=False).config == then
    changed = {
        "recognition": {
            "head_flips": 2,
            "head_scales": [],
            "candidate_scorer": False,
            "scored_merge": True,
            "image_nms": 0.5,
            "image_radius_min_px": 6.0,
            "mask_morphology": "dilate",
            "hough_radius_min_px": 12.0,
            "cluster_label_source": "mask",
            "link_distance_px": 60.0,
            "cluster_distance_px": 50.0,
            "iou_threshold": 0.3,
            "merge_distance_px": 12.0,
        },
        "stereo": {
            "baseline_mm": 120.0,
            "board_views": 20,
            "min_calibration_views": 5,
            "match_channel": "grey",
            "ncc_threshold": 0.7,
        },
        "features": {"directionality_bins": 8, "window": 40},
    }
    cfg = read_manifest(_old_bundle(tmp_path / "changed", changed), check_graph=False).config
    rc = cfg.recognition
    assert (rc.judge.flips, rc.judge.scales, rc.judge.enabled, rc.judge.merge) == (2, [], False, True)
    assert (rc.candidates.nms, rc.candidates.radius_min_px, rc.masks.morphology) == (0.5, 6.0, "dilate")
    assert (rc.circles.radius_min_px, rc.clusters.label_source, rc.clusters.link_distance_px) == (12.0, "mask", 60.0)
    assert (cfg.synthetic.cluster_distance_px, cfg.metrics.iou_threshold, rc.merge_distance_px) == (50.0, 0.3, 12.0)
    assert (cfg.synthetic.baseline_mm, cfg.synthetic.board_views, cfg.stereo.calibration.min_views) == (120.0, 20, 5)
    assert (cfg.stereo.matching.channel, cfg.stereo.matching.ncc_threshold) == ("grey", 0.7)
    # A manifest in the current layout reads as it was written.
    current = config_to_dict(cfg)
    assert (
        read_manifest(_old_bundle(tmp_path / "current", current), check_graph=False).config
        == cfg
        == config_from_dict(current)
    )


def test_a_manifest_with_a_key_at_its_old_and_new_path_is_refused(tmp_path) -> None:
    both = {"recognition": {"head_flips": 2, "judge": {"flips": 1}}}
    with pytest.raises(BundleError, match="'recognition.head_flips' and 'recognition.judge.flips' are both set"):
        read_manifest(_old_bundle(tmp_path / "both", both), check_graph=False)
