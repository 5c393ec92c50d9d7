"""detect and locate on folders: defaults, JSON Lines, several workers and Ray, all with one answer.

They run the packaged model (no ``--model``), as a newcomer does."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from litchi_torch.cli import main
from litchi_torch.runtime.results import read_results


def _without_timing(record: dict) -> dict:
    """A record without its clock readings (``timing_ms``, also of the left view of a pair)."""
    out = {k: v for k, v in record.items() if k != "timing_ms"}
    if "left_rectified" in out:
        out["left_rectified"] = _without_timing(out["left_rectified"])
    return out


def _records(path: Path, key: str) -> list[dict]:
    return [_without_timing(r) for r in read_results(path)[key]]


@pytest.fixture(scope="module")
def pairs(synthetic_sets, tmp_path_factory) -> Path:
    """A folder of stereo pairs named by the rule: ``NAME_left.png`` with ``NAME_right.png``."""
    folder = tmp_path_factory.mktemp("pairs")
    for set_name in ("test", "train"):
        for scene in sorted((synthetic_sets[set_name] / "scenes").iterdir())[:2]:
            for view in ("left", "right"):
                shutil.copy(scene / f"{view}.png", folder / f"{set_name}{scene.name}_{view}.png")
    return folder


def test_detect_with_no_option_writes_results_and_overlays_here(pairs, tmp_path, monkeypatch, capsys) -> None:
    monkeypatch.chdir(tmp_path)
    image = pairs / "test0000_left.png"
    assert main(["detect", str(image)]) == 0
    doc = read_results(tmp_path / "detect.json")
    assert doc["command"] == "detect" and doc["images"][0]["image"] == str(image)
    assert [p.name for p in (tmp_path / "detect_overlays").iterdir()] == ["test0000_left_detect.png"]
    assert "results: detect.json; overlays in detect_overlays" in capsys.readouterr().out


def test_detect_on_a_glob_with_two_workers_gives_the_one_worker_answer(pairs, tmp_path) -> None:
    glob = str(pairs / "*.png")
    assert main(["detect", glob, "--out", str(tmp_path / "one.json"), "--no-viz", "--quiet"]) == 0
    two = tmp_path / "two.jsonl"
    assert main(["detect", glob, "--out", str(two), "--jsonl", "--workers", "2", "--quiet"]) == 0
    one_records = _records(tmp_path / "one.json", "images")
    assert len(one_records) == 8 and one_records == _records(two, "images")
    lines = two.read_text().splitlines()  # a header, then one image per line
    assert len(lines) == 9 and json.loads(lines[0])["lines"] == "images"
    assert len(list((tmp_path / "two_overlays").glob("*_detect.png"))) == 8
    assert not (tmp_path / "one_overlays").exists()


def test_locate_on_a_folder_of_pairs(synthetic_sets, pairs, tmp_path, capsys) -> None:
    calib = synthetic_sets["test"] / "calibration_true.yaml"
    out = tmp_path / "one.json"
    assert main(["locate", str(pairs), "--calib", str(calib), "--out", str(out), "--quiet", "--no-viz"]) == 0
    assert "4 pairs:" in capsys.readouterr().out
    records = _records(out, "pairs")
    names = [f"{s}{k:04d}" for s in ("test", "train") for k in range(2)]
    assert [r["left_rectified"]["image"] for r in records] == [str(pairs / f"{n}_left.png") for n in names]
    assert [r["right"] for r in records] == [str(pairs / f"{n}_right.png") for n in names]
    two = tmp_path / "two.jsonl"
    argv = ["locate", str(pairs), "--calib", str(calib), "--out", str(two), "--jsonl", "--workers", "2", "--quiet"]
    assert main(argv) == 0
    assert _records(two, "pairs") == records


@pytest.mark.slow
def test_locate_on_ray_gives_the_single_process_answer(synthetic_sets, pairs, tmp_path) -> None:
    """Ray Data on this machine (a local Ray cluster of two actors), in a process of its own."""
    pytest.importorskip("ray.data", reason="the ray extra is not installed")
    calib = synthetic_sets["test"] / "calibration_true.yaml"
    common = ["locate", str(pairs), "--calib", str(calib), "--quiet", "--no-viz"]
    assert main([*common, "--out", str(tmp_path / "one.json")]) == 0
    ray_out = tmp_path / "ray.jsonl"
    argv = [*common, "--out", str(ray_out), "--jsonl", "--ray", "--workers", "2"]
    run = subprocess.run([sys.executable, "-m", "litchi_torch.cli", *argv], capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    assert _records(ray_out, "pairs") == _records(tmp_path / "one.json", "pairs")
