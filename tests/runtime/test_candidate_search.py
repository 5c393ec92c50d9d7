"""Where a judge's candidates are searched: the search a recogniser makes by default, with and
without a judge, what a judge's record and ``--set`` change, and the values refused."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest

from litchi_torch.config import load_config
from litchi_torch.errors import InputError
from litchi_torch.recognition.judge.cnn import CnnJudge
from litchi_torch.runtime.candidates import CandidateSearch, default_search, judge_config, with_radius_min


def _cnn(**fields) -> CnnJudge:
    """A judge record (its network is never opened here)."""
    return CnnJudge(Path("judge.onnx"), 0.5, "0" * 64, **fields)


def test_without_a_judge_the_search_is_the_masks() -> None:
    cfg = load_config()
    search = default_search(None, cfg)
    assert search == CandidateSearch(0.5, cfg.recognition.candidates.radius_min_px, 0.0, 0.5)
    assert judge_config(cfg, None, {}) == cfg


def test_a_cnn_judge_searches_as_it_was_fitted_unless_set() -> None:
    cfg = load_config()
    cnn = _cnn(region_threshold=0.3, radius_min_px=6.0, grid_stride_px=20.0, small_fruit_pass=0.6)
    seen = judge_config(cfg, cnn, {})
    assert seen.recognition.candidates.radius_min_px == 6.0 and seen.recognition.judge.small_fruit_pass == 0.6
    assert default_search(cnn, seen) == CandidateSearch(0.3, 6.0, 20.0, 0.3)
    given = {"recognition": {"candidates": {"radius_min_px": 12.0}, "judge": {"small_fruit_pass": 0.0}}}
    kept = judge_config(cfg, cnn, given)  # the overrides are in cfg already; their keys say so
    assert kept.recognition == cfg.recognition


def test_a_search_holds_floats_and_refuses_bad_values() -> None:
    search = CandidateSearch(0, 6, 20, 0)
    assert all(type(v) is float for v in dataclasses.astuple(search))
    assert search.judge_record() == {"region_threshold": 0.0, "radius_min_px": 6.0}
    for bad, message in (
        ({"region_threshold": 1.0}, "candidates' region threshold"),
        ({"grid_region_threshold": -0.1}, "grid candidates' region threshold"),
        ({"grid_stride_px": 3.0}, "stride must be 0 \\(none\\) or 5..200"),
    ):
        with pytest.raises(InputError, match=message):
            dataclasses.replace(search, **bad)
    cfg = load_config()
    assert with_radius_min(cfg, 7).recognition.candidates.radius_min_px == 7.0
    for radius in (0.5, cfg.recognition.candidates.radius_max_px + 1):
        with pytest.raises(InputError, match="smallest radius must be 1.."):
            with_radius_min(cfg, radius)
