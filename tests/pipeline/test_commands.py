"""The `litchi` commands end to end on a small synthetic set, and their one-line errors (exit 2)."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from litchi_torch.cli import main
from litchi_torch.evaluation.metrics import box_iou
from litchi_torch.evaluation.recognition_eval import MIN_VISIBLE_FRACTION
from litchi_torch.io import read_image, read_json, write_image
from litchi_torch.runtime.recognizer import Recognizer


def _scene(sets, k: int = 0) -> Path:
    return sets["test"] / "scenes" / f"{k:04d}"


def test_detect_writes_results_and_overlays(trained, synthetic_sets, tmp_path, capsys) -> None:
    _, bundle = trained
    image = _scene(synthetic_sets) / "left.png"
    out = tmp_path / "r.json"
    assert main(["detect", str(image), "--model", str(bundle), "--out", str(out), "--viz", str(tmp_path / "viz")]) == 0
    doc = read_json(out)
    assert doc["schema"] == "litchi_torch.results" and doc["version"] == 2 and doc["command"] == "detect"
    rec = doc["images"][0]
    assert {"fruit", "clusters", "per_classifier"} <= set(rec)
    for cl in rec["clusters"]:
        assert cl["category"] == "ABC"[min(len(cl["members"]), 3) - 1]
    overlay = read_image(tmp_path / "viz" / "left_detect.png")
    assert overlay.shape == read_image(image).shape and not np.array_equal(overlay, read_image(image))
    assert "fruit" in capsys.readouterr().out
    # Two images named left.png from different scenes get one overlay each.
    other = _scene(synthetic_sets, 1) / "left.png"
    argv = [
        "detect",
        str(image),
        str(other),
        "--model",
        str(bundle),
        "--out",
        str(out),
        "--viz",
        str(tmp_path / "viz2"),
    ]
    assert main(argv) == 0
    assert sorted(p.name for p in (tmp_path / "viz2").iterdir()) == ["0000_left_detect.png", "0001_left_detect.png"]


def test_version_names_the_package() -> None:
    """``litchi --version``: the installed distribution's version, in one line."""
    import subprocess
    import sys
    from importlib.metadata import version

    out = subprocess.run(
        [sys.executable, "-m", "litchi_torch.cli", "--version"], capture_output=True, text=True, check=True
    ).stdout
    assert out == f"litchi_torch {version('litchi_torch')}\n"


def test_version_without_installed_metadata(monkeypatch, capsys) -> None:
    """A source tree that is not installed falls back to the package's ``__version__``."""
    import importlib.metadata

    import litchi_torch

    def missing(name: str) -> str:
        raise importlib.metadata.PackageNotFoundError(name)

    monkeypatch.setattr(importlib.metadata, "version", missing)
    assert main(["--version"]) == 0
    assert capsys.readouterr().out == f"litchi_torch {litchi_torch.__version__}\n"


def test_locate_gives_depths_near_the_truth(trained, synthetic_sets, tmp_path) -> None:
    _, bundle = trained
    scene = _scene(synthetic_sets)
    out = tmp_path / "loc.json"
    calib = synthetic_sets["test"] / "calibration_true.yaml"
    assert (
        main(
            [
                "locate",
                str(scene / "left.png"),
                str(scene / "right.png"),
                "--calib",
                str(calib),
                "--model",
                str(bundle),
                "--out",
                str(out),
                "--viz",
                str(tmp_path),
            ]
        )
        == 0
    )
    pair = read_json(out)["pairs"][0]
    truth = read_json(scene / "truth.json")
    true_boxes = np.array([cl["box_left"] for cl in truth["clusters"]])
    z_true = np.array([cl["centre_mm"][2] for cl in truth["clusters"]])
    errors = []
    for m in pair["matches"]:
        if m["xyz_mm"] is None:
            assert m["status"] != "matched" and m["reason"]
            continue
        assert m["status"] == "matched" and m["ncc"] >= 0.6
        iou = box_iou(np.array([m["box_left_rectified"]]), true_boxes)[0]
        if iou.max() >= 0.5:  # a located true cluster
            errors.append(abs(m["xyz_mm"][2] - z_true[iou.argmax()]) / z_true[iou.argmax()])
    # At least half of the located true clusters must be within 3% of their true depth: the matcher
    # may place a few of them on the wrong fruit.
    assert errors and np.mean(np.array(errors) < 0.03) >= 0.5, errors
    assert (tmp_path / "left_locate.png").is_file()


def test_eval_prints_table1_and_table2(trained, synthetic_sets, tmp_path, capsys) -> None:
    _, bundle = trained
    out = tmp_path / "eval.json"
    assert (
        main(
            [
                "eval",
                "--model",
                str(bundle),
                "--data",
                str(synthetic_sets["test"]),
                "--stereo",
                "--out",
                str(out),
                "--quiet",
            ]
        )
        == 0
    )
    text = capsys.readouterr().out
    assert "| Condition | Litchi clusters | TP |" in text and "Table 2" in text
    assert "fruit at IoU 0.5:" in text and "AP@[.5:.95] " in text  # the library's COCO AP beside P, R, F1
    result = read_json(out)
    fruit = result["recognition"]["fruit"]
    assert fruit["ap"] == fruit["coco"]["ap50"] and 0 <= fruit["coco"]["ap50_95"] <= 1
    truths = [read_json(p) for p in sorted((synthetic_sets["test"] / "scenes").glob("*/truth.json"))]
    countable = lambda f, side: f[f"visible_fraction_{side}"] >= MIN_VISIBLE_FRACTION  # noqa: E731
    # Table 1 counts every true cluster with a countable member; most are found on these scenes.
    total = result["recognition"]["table1"]["Total"]
    actual = sum(
        any(countable(f, "left") for f in t["fruit"] if f["id"] in cl["fruit_ids"])
        for t in truths
        for cl in t["clusters"]
    )
    assert total["actual"] == total["tp"] + total["fn"] == actual > 0
    assert total["recall"] >= 0.5, total
    # Table 2 tests the clusters whose every member is countable in both views and that were found;
    # the NCC matcher places most of them, and nearly all from the true boxes.
    table2 = result["stereo"]["table2"]["Total"]
    both = sum(
        all(countable(f, "left") and countable(f, "right") for f in t["fruit"] if f["id"] in cl["fruit_ids"])
        for t in truths
        for cl in t["clusters"]
    )
    assert table2["true_clusters"] == table2["truth_boxes_tested"] == both > 0
    assert 0 < table2["tested"] <= both and 0 < table2["proposed"] <= table2["tested"]
    # (7 clusters: 5 of 7 is 0.71; docs/results.md has the rates on 60 scenes.)
    assert table2["proposed_rate"] >= 0.5 and table2["truth_boxes_rate"] >= 0.7, table2


#: A --set of a key in the layout before the configuration's sub-sections: refused with its new path.
OLD_KEY_SET = "recognition.head_flips=1"  # a key of the layout before the sub-sections


@pytest.mark.parametrize(
    "argv, message",
    [
        (["detect", "nope.png", "--model", "BUNDLE", "--out", "x.json"], "image not found"),
        (["detect", "IMAGE", "--model", "/nonexistent", "--out", "x.json"], "model bundle not found"),
        (["detect", "IMAGE", "--model", "BUNDLE", "--out", "x.json", "--fruit-diameter", "0.5"], "fruit diameter"),
        (
            ["locate", "IMAGE", "IMAGE", "--calib", "missing.yaml", "--model", "BUNDLE", "--out", "x.json"],
            "missing.yaml",
        ),
        (["train", "--data", "/nonexistent/folder", "--out", "b"], "nonexistent"),
        (["synth", "--out", "s", "--scenes", "0"], "scenes"),
        (
            ["calibrate", "--left", "l*.png", "--right", "r*.png", "--out", "c.yaml", "--min-views", "2"],
            "argument --min-views: must be from 3 to 10000, got 2",
        ),
        (
            ["calibrate", "--left", "IMAGE", "--right", "IMAGE", "--out", "taken/c.yaml"],
            "cannot write taken/c.yaml: a file stands",
        ),
        (["detect", ".", "--model", "BUNDLE", "--out", "x.json"], ". holds no images (.png"),
        (["detect", "no*.png", "--model", "BUNDLE", "--out", "x.json"], "no*.png matches no files"),
        (
            ["locate", "IMAGE", "--calib", "c.yaml", "--model", "BUNDLE"],
            "give a LEFT and a RIGHT image file, or only folders of pairs",
        ),
        (["locate", ".", "--calib", "c.yaml", "--model", "BUNDLE"], "holds no stereo pairs: name the views"),
        (["locate", "--ray", "pairs", "--calib", "c.yaml"], "takes local, auto or ray://HOST:PORT, got 'pairs'"),
        (["detect", "IMAGE", "--jsonl", "--out", "r.json"], "--jsonl writes JSON Lines, but --out r.json ends .json"),
        (["detect", "IMAGE", "--model", "IMAGE", "--out", "x.json"], "is a file; a model bundle is the folder"),
        (["demo", "--out", "d", "--pairs", "0"], "--pairs: must be from 1 to 600"),
        (["bench", "features", "--threads", "0"], "threads"),
        (["bench", "pipeline", "--model", "BUNDLE", "--config", "c.yaml"], "--set SECTION.KEY=VALUE, not --config"),
        (["bench", "pipeline", "--model", "BUNDLE", "--set", "recognition.judge.flips=3"], "recognition.judge.flips"),
        (
            ["eval", "--model", "BUNDLE", "--data", "IMAGE", "--set", OLD_KEY_SET],
            "is a key of an older layout: it is now 'recognition.judge.flips'",
        ),
        (
            ["detect", "IMAGE", "--model", "BUNDLE", "--out", "x.json", "--set", "recognition.judge.scales=[0]"],
            "'recognition.judge.scales[0]' = 0.0 is out of range",
        ),
        (
            ["detect", "IMAGE", "--model", "BUNDLE", "--out", "x.json", "--set", "recognition.judge.scales=1.1"],
            "'recognition.judge.scales' must be a list",
        ),
        (
            ["detect", "IMAGE", "--model", "BUNDLE", "--out", "x.json", "--set", "recognition.judge.group=-0.1"],
            "'recognition.judge.group' = -0.1 is out of range",
        ),
        (["bench", "features", "--set", "features.window=7"], "features.window"),
        (
            ["detect", "IMAGE", "--model", "BUNDLE", "--out", "x.json", "--set", "recognition.nope=1"],
            "unknown key 'recognition.nope'",
        ),
        (
            ["detect", "IMAGE", "--model", "BUNDLE", "--out", "x.json", "--set", "features.stride=2"],
            "--set features.stride: fixed when",
        ),
        (
            ["eval", "--model", "BUNDLE", "--data", "IMAGE", "--set", "classifiers.knn_k=3"],
            "--set classifiers.knn_k: fixed when",
        ),
        (
            [
                "detect",
                "IMAGE",
                "--model",
                "BUNDLE",
                "--out",
                "x.json",
                "--set",
                "recognition.clusters.link_distance_px=.nan",
            ],
            "must be a finite number",
        ),
        (["detect", "IMAGE", "--model", "BUNDLE", "--out", "x.json", "--set", "image_nms=1"], "SECTION.KEY=VALUE"),
        (
            ["eval", "--model", "BUNDLE", "--data", "IMAGE", "--set", "recognition.candidates.nms=lots"],
            "recognition.candidates.nms",
        ),
        (["detect", "IMAGE", "--model", "BUNDLE", "--out", "x.json", "--fruit-diameter", "big"], "'auto'"),
        (["detect", "IMAGE", "--model", "BUNDLE", "--out", "x.json", "--fruit-aspect", "9"], "fruit aspect"),
        (
            ["detect", "IMAGE", "--model", "BUNDLE", "--out", "taken/r.json"],
            "cannot write taken/r.json: a file stands in its path where a folder must be (taken)",
        ),
        (
            ["detect", "IMAGE", "--model", "BUNDLE", "--out", "x.json", "--viz", "taken"],
            "cannot write taken: a file stands in its path where a folder must be;",
        ),
        (["train", "--data", "SYNTH", "--out", "taken/b"], "cannot write taken: a file stands"),
        (["fit-scorer", "--model", "BUNDLE", "--data", "SYNTH"], "'fit-scorer' is now called 'fit-judge'"),
        (["detect", "IMAGE", "--model", "BUNDLE", "--out", "x.json", "--fusion", "scored"], "now called 'judge'"),
    ],
)
def test_user_mistakes_are_one_line_exit_2(
    argv, message, trained, synthetic_sets, tmp_path, capsys, monkeypatch
) -> None:
    _, bundle = trained
    monkeypatch.chdir(tmp_path)
    image = str(_scene(synthetic_sets) / "left.png")
    (tmp_path / "taken").write_text("a file where a folder must be")
    argv = [
        {"BUNDLE": str(bundle), "IMAGE": image, "SYNTH": f"synthetic:{synthetic_sets['test']}"}.get(a, a) for a in argv
    ]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and message in err, err
    assert not (tmp_path / "x.json").exists()


def test_outputs_never_replace_what_a_user_keeps(synthetic_sets, tmp_path, capsys, monkeypatch) -> None:
    """A bundle or a synthetic set replaces only an earlier one (or an empty folder): a folder or
    file of the user's standing there is refused before the work, and left as it was."""
    monkeypatch.chdir(tmp_path)
    keep = tmp_path / "mine"
    keep.mkdir()
    (keep / "notes.txt").write_text("precious")
    (tmp_path / "file.txt").write_text("precious too")
    data = f"synthetic:{synthetic_sets['test']}"
    for argv, message in [
        (["train", "--data", data, "--out", "mine"], "mine is there and is not a model bundle, so it is not replaced"),
        (["train", "--data", data, "--out", "file.txt"], "file.txt is there and is not a model bundle"),
        (["train", "--data", data, "--out", "."], "name a new folder for it"),
        (["synth", "--out", "mine", "--scenes", "1"], "mine is there and is not a synthetic dataset"),
    ]:
        assert main(argv) == 2, argv
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and message in err, err
    assert sorted(p.name for p in keep.iterdir()) == ["notes.txt"] and (keep / "notes.txt").read_text() == "precious"
    assert (tmp_path / "file.txt").read_text() == "precious too"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file.txt", "mine"]  # no temporary folder left
    # A set written again replaces the earlier one whole: no scene of it is left over.
    assert main(["synth", "--out", "set", "--scenes", "2"]) == 0
    assert main(["synth", "--out", "set", "--scenes", "1", "--seed", "5"]) == 0
    assert sorted(p.name for p in (tmp_path / "set" / "scenes").iterdir()) == ["0000"]
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]


def test_a_bad_image_among_several_leaves_no_results(trained, synthetic_sets, tmp_path, capsys) -> None:
    """detect names the image at fault (here a grey one, which has no colour to read) and writes
    neither the results nor the overlays of the images before it."""
    _, bundle = trained
    good = _scene(synthetic_sets) / "left.png"
    grey = tmp_path / "grey.png"
    write_image(grey, np.repeat(read_image(good).mean(axis=2, keepdims=True).astype(np.uint8), 3, axis=2))
    viz = tmp_path / "viz"
    argv = [
        "detect",
        str(good),
        str(grey),
        "--model",
        str(bundle),
        "--out",
        str(tmp_path / "r.json"),
        "--viz",
        str(viz),
        "--quiet",
    ]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and f"{grey}: the image is grey" in err, err
    assert not (tmp_path / "r.json").exists() and list(viz.iterdir()) == []
    assert main(["detect", str(good), "--model", str(bundle), "--out", str(viz), "--viz", str(viz)]) == 2
    assert "give the overlays a folder of their own" in capsys.readouterr().err


def test_warnings_about_the_data_are_one_line(tmp_path, capsys) -> None:
    """A warning about the user's data prints as one line, as the errors do (no source line): a
    malformed label that ``--lenient`` skips, through the hook every command runs under."""
    image = np.full((120, 160, 3), (40, 120, 40), np.uint8)
    cv2.circle(image, (60, 60), 15, (200, 30, 40), -1)
    for folder in ("images", "labels"):
        (tmp_path / "yolo" / folder).mkdir(parents=True)
    for name, label in (("a", "0 0.375 0.5 0.19 0.25"), ("b", "0 0.375 0.5 nan 0.25")):
        write_image(tmp_path / "yolo" / "images" / f"{name}.png", image)
        (tmp_path / "yolo" / "labels" / f"{name}.txt").write_text(label + "\n")
    assert main(["eval", "--data", str(tmp_path / "yolo"), "--lenient", "--quiet"]) == 0
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("litchi eval: warning: ") and "b.txt:1" in lines[0], lines


def test_export_rewrites_the_graph_only_when_it_agrees(trained, tmp_path, capsys) -> None:
    """export writes a graph that onnxruntime runs as torch does; a refused check leaves the old one."""
    import shutil

    _, bundle = trained
    copy = tmp_path / "bundle"
    shutil.copytree(bundle, copy)
    (copy / "model.onnx").write_bytes(b"an old graph")
    assert main(["export", "--model", str(copy), "--check-size", "100000x100"]) == 2
    assert "--check-size sides must be" in capsys.readouterr().err
    assert (copy / "model.onnx").read_bytes() == b"an old graph"
    assert main(["export", "--model", str(copy), "--check-size", "96x80"]) == 0
    assert "onnxruntime vs torch at 96x80" in capsys.readouterr().out
    rgb = np.random.default_rng(0).random((1, 3, 120, 160), dtype=np.float32)
    for new, old in zip(
        Recognizer(copy).session.run(None, {"rgb": rgb}),
        Recognizer(bundle).session.run(None, {"rgb": rgb}),
        strict=True,
    ):
        np.testing.assert_allclose(new, old, atol=1e-5)


def test_locate_refuses_a_calibration_for_another_size(trained, synthetic_sets, tmp_path, capsys) -> None:
    import cv2

    _, bundle = trained
    scene = _scene(synthetic_sets)
    small = tmp_path / "small.png"
    cv2.imwrite(str(small), cv2.resize(cv2.imread(str(scene / "left.png")), (320, 240)))
    calib = synthetic_sets["test"] / "calibration_true.yaml"
    assert (
        main(
            [
                "locate",
                str(small),
                str(small),
                "--calib",
                str(calib),
                "--model",
                str(bundle),
                "--out",
                str(tmp_path / "x.json"),
            ]
        )
        == 2
    )
    assert "640x480" in capsys.readouterr().err


def test_results_schema_is_json(trained, synthetic_sets, tmp_path) -> None:
    _, bundle = trained
    out = tmp_path / "r.json"
    main(["detect", str(_scene(synthetic_sets) / "left.png"), "--model", str(bundle), "--out", str(out)])
    image = json.loads(out.read_text())["images"][0]
    assert image["fruit_diameter_px"] == 40.0 and image["fruit_aspect"] == 1.0 and image["judged"] is False
    for f in image["fruit"]:  # the label: the circle's square, clipped to the image
        want = [
            max(0.0, f["x"] - f["r"]),
            max(0.0, f["y"] - f["r"]),
            min(639.0, f["x"] + f["r"]),
            min(479.0, f["y"] + f["r"]),
        ]
        assert f["box"] == pytest.approx(want, abs=0.02)


def test_single_classifier_and_ablation(trained, synthetic_sets) -> None:
    from litchi_torch.data.datasets import load_dataset
    from litchi_torch.errors import InputError
    from litchi_torch.evaluation.ablation import VARIANTS, run_ablation
    from litchi_torch.runtime.recognizer import Recognizer

    _, bundle = trained
    image = read_image(_scene(synthetic_sets) / "left.png")
    alone = Recognizer(bundle, classifiers=["svm"]).recognise(image)
    assert set(alone.per_classifier) == {"svm"} and all(c.sources == {"svm"} for c in alone.fruit)
    with pytest.raises(InputError, match="classifiers must be some of"):
        Recognizer(bundle, classifiers=["forest"])
    rows = run_ablation(Recognizer(bundle), load_dataset(str(synthetic_sets["test"]))[:1])
    # The bundle has neither a judge nor a detector.
    assert [r["variant"] for r in rows] == [v[0] for v in VARIANTS if v[1] not in ("judge", "detector")]
    assert all(0.0 <= r["clusters_f1"] <= 1.0 and r["ms_per_image"] > 0 for r in rows)


def test_demo_runs_end_to_end(tmp_path, capsys) -> None:
    """``litchi demo``, the one command that needs no data: the packaged model on held-out pairs
    of every condition, Table 1, Table 2 and why a cluster was not matched."""
    assert main(["demo", "--out", str(tmp_path / "demo"), "--pairs", "6"]) == 0
    out = capsys.readouterr().out
    assert "Table 1" in out and "Table 2" in out and "a stereo pair in" in out
    for condition in ("SFP", "SFN", "SBP", "SBN", "CP", "CN"):
        assert f"| {condition} |" in out
    doc = read_json(tmp_path / "demo" / "result.json")
    assert doc["command"] == "locate" and len(doc["pairs"]) == 6
    reasons = [m["reason"] for p in doc["pairs"] for m in p["matches"] if m["status"] != "matched"]
    assert all(f"{m}" in out for m in reasons)  # each cluster not matched says why
    for name in ("locate_0000.png", "locate_0005.png", "features.png"):
        assert (tmp_path / "demo" / name).is_file(), name
