"""The typed configuration: defaults equal the paper's constants; every mistake names key and file."""

from __future__ import annotations

import pytest

from litchi_torch.config import DEFAULT_CONFIG_PATH, Config, config_to_dict, load_config
from litchi_torch.errors import ConfigError


def test_paper_yaml_matches_the_paper() -> None:
    cfg = load_config()
    assert (cfg.image.working_width, cfg.image.working_height) == (640, 480)  # sec. 2.2
    assert cfg.features.window == 40 and cfg.training.fruit_patches == 150  # sec. 2.4.2
    assert cfg.classifiers.bp_hidden == 7  # eq. 5
    assert cfg.recognition.dilation_radius_px == 10 and cfg.recognition.merge_distance_px == 15  # 2.4.3
    assert cfg.recognition.cluster_distance_px == 40  # 2.3 / 2.4.4
    assert cfg.stereo.ncc_threshold == 0.6 and cfg.stereo.baseline_mm == 200  # 2.5.2 / 2.1
    assert cfg.stereo.board_pattern == [11, 8] and cfg.stereo.board_views == 15  # 2.1
    assert cfg.recognition.missed_fraction == 0.25  # 3.1


def test_every_key_of_paper_yaml_has_a_section_comment() -> None:
    lines = [ln for ln in DEFAULT_CONFIG_PATH.read_text().splitlines() if ln.startswith("  ") and ":" in ln]
    assert lines and all("#" in ln for ln in lines), [ln for ln in lines if "#" not in ln]


def test_yaml_covers_every_field() -> None:
    import yaml

    data = yaml.safe_load(DEFAULT_CONFIG_PATH.read_text())
    for section, values in config_to_dict(Config()).items():
        assert set(values) == set(data[section]), section


def test_pixel_constants_scale_with_fruit_diameter() -> None:
    cfg = load_config().with_fruit_diameter(80)
    assert cfg.px(cfg.recognition.cluster_distance_px) == 80.0
    assert cfg.px(cfg.recognition.merge_distance_px) == 30.0


@pytest.mark.parametrize(
    "text, message",
    [
        ("features:\n  windw: 40\n", "unknown key 'features.windw'"),
        ("features:\n  window: forty\n", "'features.window' must be an integer"),
        ("stereo:\n  ncc_threshold: 3.0\n", r"'stereo.ncc_threshold' = 3.0 is out of range"),
        ("classifiers:\n  fusion: and\n", "'classifiers.fusion' must be one of"),
        ("features:\n  window: 42\n", "multiple of features.stride"),
        ("image: [1, 2]\n", "'image' must be a mapping"),
        ("features: {window: 40\n", "not valid YAML"),
        ("training:\n  near_miss_distance_px: [8.0, 2.0]\n", r"near_miss_distance_px must be \[nearest, farthest\]"),
        ("training:\n  near_miss_share: 1.5\n", r"'training.near_miss_share' = 1.5 is out of range"),
        ("training:\n  fruit_window: crop\n", "'training.fruit_window' must be one of"),
        (
            "recognition:\n  cluster_distance_px: .nan\n",
            "'recognition.cluster_distance_px' must be a finite number, got nan",
        ),
        ("image:\n  fruit_diameter_px: .inf\n", "'image.fruit_diameter_px' must be a finite number, got inf"),
    ],
)
def test_bad_config_names_key_and_file(tmp_path, text: str, message: str) -> None:
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    with pytest.raises(ConfigError, match=message) as info:
        load_config(path)
    assert str(path) in str(info.value)


def test_missing_file(tmp_path) -> None:
    with pytest.raises(ConfigError, match="not found"):
        load_config(tmp_path / "none.yaml")
    with pytest.raises(ConfigError, match="cannot read the config file .*: Is a directory; pass a YAML file"):
        load_config(tmp_path)


def test_overrides_are_validated() -> None:
    assert load_config(overrides={"training": {"seed": 3}}).training.seed == 3
    with pytest.raises(ConfigError, match="training.seed"):
        load_config(overrides={"training": {"seed": -1}})
