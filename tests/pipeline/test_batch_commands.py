"""detect and locate on folders: defaults, JSON Lines, several workers and Ray, all with one answer.

They run the packaged model (no ``--model``), as a newcomer does."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from litchi_torch.cli import main
from litchi_torch.io import read_image, write_image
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


@pytest.fixture
def ray_local():
    """Ray Data on this machine (a local Ray cluster), shut down after the test."""
    ray = pytest.importorskip("ray", reason="the ray extra is not installed")
    yield
    ray.shutdown()


@pytest.mark.slow
def test_locate_on_ray_gives_the_single_process_answer(synthetic_sets, pairs, tmp_path, ray_local, capsys) -> None:
    """Two Ray actors give the single-process records; a grey pair among them (a user mistake
    inside an actor) is the one-line error it is in one process, naming the pair."""
    calib = synthetic_sets["test"] / "calibration_true.yaml"
    common = ["locate", str(pairs), "--calib", str(calib), "--quiet", "--no-viz"]
    assert main([*common, "--out", str(tmp_path / "one.json")]) == 0
    ray_out = tmp_path / "ray.jsonl"
    assert main([*common, "--out", str(ray_out), "--ray", "--workers", "2"]) == 0
    assert _records(ray_out, "pairs") == _records(tmp_path / "one.json", "pairs")
    grey = tmp_path / "grey"
    shutil.copytree(pairs, grey)
    left = grey / "test0000_left.png"
    write_image(left, np.repeat(read_image(left).mean(axis=2, keepdims=True).astype(np.uint8), 3, axis=2))
    capsys.readouterr()
    argv = ["locate", str(grey), "--calib", str(calib), "--quiet", "--out", str(tmp_path / "g.json"), "--ray"]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith(f"litchi locate: error: {left}: the image is grey"), err
    assert not (tmp_path / "g.json").exists()


def test_overlays_are_the_same_with_two_workers(pairs, tmp_path) -> None:
    images = sorted(str(p) for p in pairs.glob("*_left.png"))
    for workers in ("1", "2"):
        assert (
            main(["detect", *images, "--out", str(tmp_path / f"w{workers}.json"), "--workers", workers, "--quiet"]) == 0
        )
    one, two = sorted((tmp_path / "w1_overlays").iterdir()), sorted((tmp_path / "w2_overlays").iterdir())
    assert [p.name for p in one] == [p.name for p in two] and len(one) == len(images)
    assert all(a.read_bytes() == b.read_bytes() for a, b in zip(one, two))


def test_no_output_inside_a_folder_of_inputs(synthetic_sets, pairs, tmp_path, monkeypatch, capsys) -> None:
    """Overlays inside the folder of pairs would be read as views by the next run: refused, as
    an overlay folder that is the folder of images is."""
    calib = synthetic_sets["test"] / "calibration_true.yaml"
    work = tmp_path / "pairs"
    shutil.copytree(pairs, work)
    monkeypatch.chdir(work)
    assert main(["locate", ".", "--calib", str(calib), "--quiet"]) == 2
    assert "lies inside the input ." in capsys.readouterr().err
    assert main(["detect", str(work), "--viz", str(work), "--out", str(tmp_path / "r.json"), "--quiet"]) == 2
    assert "choose an output apart from the inputs" in capsys.readouterr().err
    assert sorted(p.name for p in work.iterdir()) == sorted(p.name for p in pairs.iterdir())


def test_bench_memory_measures_the_torch_free_runtime_in_its_own_process(capsys) -> None:
    """``litchi bench memory``: a peak per fusion above the imports' own, from a process that
    never imports torch, and the bundle's size on disk."""
    from litchi_torch.evaluation.pipeline_bench import bench_memory
    from litchi_torch.runtime.bundle import DEFAULT_BUNDLE

    result = bench_memory((640, 480), [1], DEFAULT_BUNDLE)
    assert [r["fusion"] for r in result["rows"]] == ["or", "learned", "detector"]
    # The parent holds torch (hundreds of MB): a child that inherited its peak would read the same.
    assert all(30 < r["imports_mb"] < r["peak_mb"] < 1000 for r in result["rows"]), result["rows"]
    size = sum(p.stat().st_size for p in Path(DEFAULT_BUNDLE).iterdir()) / 2**20
    assert f"bundle on disk: {size:.1f} MB" in result["reference"]
