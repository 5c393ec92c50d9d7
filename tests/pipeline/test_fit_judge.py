"""`litchi fit-judge` end to end on synthetic scenes: the judge it writes (a logistic judge, a
CNN judge with a grid or a centre map) and how the recogniser then uses it."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from litchi_torch.cli import main
from litchi_torch.errors import InputError
from litchi_torch.io import read_image, read_json
from litchi_torch.recognition.candidates import candidate_set
from litchi_torch.recognition.judge.centres import FINE_SCALE, PEAK_THRESHOLD, CentreMap, map_peaks
from litchi_torch.recognition.judge.cnn import GRID_FIT_THRESHOLD, CnnJudge, grid_candidates
from litchi_torch.recognition.judge.files import CENTRE_MODEL_FILE, JUDGE_FILE, JUDGE_MODEL_FILE, read_judge
from litchi_torch.recognition.judge.logistic import LogisticJudge
from litchi_torch.runtime.recognizer import Recognizer


def test_fit_judge_logistic_writes_a_judge_the_recogniser_uses(bundle_copy, synthetic_sets, capsys) -> None:
    data = f"synthetic:{synthetic_sets['train']}"
    assert main(["fit-judge", "--model", str(bundle_copy), "--data", data, "--kind", "logistic", "--quiet"]) == 0
    out = capsys.readouterr().out
    assert "AUC" in out and JUDGE_FILE in out
    judge = read_judge(bundle_copy)
    assert (
        judge is not None and judge.summary["images"] == 6 and 0 < judge.summary["fruit"] < judge.summary["candidates"]
    )
    assert judge.summary["auc"] > 0.8  # on the scenes it was fitted on
    rec = Recognizer(bundle_copy)
    assert rec.judge == judge
    image = read_image(next(iter(sorted((synthetic_sets["test"] / "scenes").iterdir()))) / "left.png")
    found = rec.recognise(image)
    assert found.fruit and found.judged  # it still finds fruit, scored by their probabilities
    assert all(0 < c.score < 1 for c in found.fruit)
    assert Recognizer(bundle_copy, overrides={"recognition": {"judge": {"enabled": False}}}).judge is None


def test_fit_judge_cnn_writes_a_judge_the_recogniser_uses(bundle_copy, synthetic_sets, capsys) -> None:
    """The default kind: a CNN judge (judge.json naming judge.onnx) that moves and judges the
    candidates (without its centre map exactly the searches' circles, no grid; fitted here without
    the enlarged views, which a test below fits; with photometric augmentation, the default); a
    logistic fit afterwards replaces it, refuses --augment, and a damaged judge is a one-line error."""
    data = f"synthetic:{synthetic_sets['train']}"
    assert (
        main(
            [
                "fit-judge",
                "--model",
                str(bundle_copy),
                "--data",
                data,
                "--epochs",
                "3",
                "--no-centre-map",
                "--enlarged-views",
                "0",
                "--quiet",
            ]
        )
        == 0
    )
    out = capsys.readouterr().out
    assert "CNN judge" in out and JUDGE_FILE in out
    judge = read_judge(bundle_copy)
    assert (
        isinstance(judge, CnnJudge)
        and judge.threshold == 0.5
        and (judge.region_threshold, judge.radius_min_px) == (0.3, 6.0)
    )
    assert (
        judge.summary["region_threshold"] == 0.3
        and judge.summary["radius_min_px"] == 6.0
        and judge.grid_stride_px == 0.0
    )
    assert (
        judge.summary["images"] == 6
        and judge.summary["epochs"] == 3
        and 0 < judge.summary["fruit"] < judge.summary["candidates"]
    )
    assert judge.summary["augment"] is True and judge.centre_map is None  # photometric augmentation by default
    assert judge.summary["enlarged_views"] == 0.0 and judge.summary["soft_labels"] is False
    assert judge.summary["crops"] > judge.summary["candidates"]  # the second looks
    rec = Recognizer(bundle_copy)
    assert isinstance(rec.judge, CnnJudge) and rec.judge.flips == 4 and rec.judge.scales == (0.87, 1.15)
    plain = Recognizer(bundle_copy, overrides={"recognition": {"judge": {"flips": 1, "scales": []}}}).judge
    assert (plain.flips, plain.scales) == (
        1,
        (),
    ) and rec.judge.group == 0.1  # the fastest; shared second looks by default
    assert Recognizer(bundle_copy, overrides={"recognition": {"judge": {"group": 0}}}).judge.group == 0.0
    # The default fusion, auto, is the judge judging alone; without the judge, or without the image's
    # circles, it is the bundle's own; a fusion named is kept.
    assert rec.fusion == "judge" and Recognizer(bundle_copy, fusion="or").fusion == "or"
    assert Recognizer(bundle_copy, overrides={"recognition": {"judge": {"enabled": False}}}).fusion == "or"
    assert Recognizer(bundle_copy, circle_method="distance").fusion == "or"
    assert (
        rec.work_cfg.recognition.candidates.radius_min_px == 6.0
        and Recognizer(
            bundle_copy, overrides={"recognition": {"judge": {"enabled": False}}}
        ).work_cfg.recognition.candidates.radius_min_px
        == 9.0
    )
    scene = next(iter(sorted((synthetic_sets["test"] / "scenes").iterdir())))
    image = read_image(scene / "left.png")
    work, _ = rec.working_image(image)
    maps = rec.maps(work)
    ordered = rec.finder.ordered(work, maps)
    union = np.maximum.reduce(list(maps.values()))
    every = candidate_set(work, rec.work_cfg, union > 0.3, rim_test=False).xyr  # the judge's region
    moved, p, aspect = rec.judge.judge(work, union, every)
    keep = np.argsort(-p, kind="stable")[: len(ordered)]
    np.testing.assert_allclose(ordered, np.column_stack([moved[keep], p[keep], aspect[keep]]))  # moved, judged, ordered
    assert (ordered[:, 3] >= 0.5).all()
    found = Recognizer(bundle_copy, fusion="judge").recognise(image)
    assert found.judged and all(0.5 <= c.score < 1 for c in found.fruit)
    assert [c.box for c in rec.recognise(image).fruit] == [c.box for c in found.fruit]
    table = bundle_copy.parent / "table.json"
    assert (
        main(
            [
                "eval",
                "--model",
                str(bundle_copy),
                "--data",
                f"synthetic:{synthetic_sets['test']}",
                "--quiet",
                "--out",
                str(table),
            ]
        )
        == 0
    )
    assert (
        "judge of candidates: cnn (threshold 0.5, candidates from 6 px where the maps exceed 0.3, fitted on 6 images)"
        in capsys.readouterr().out
    )
    recorded = read_json(table)["judge"]
    assert (
        recorded["kind"] == "cnn"
        and recorded["region_threshold"] == 0.3
        and recorded["radius_min_px"] == 6.0
        and recorded["summary"]["epochs"] == 3
    )
    (bundle_copy / JUDGE_MODEL_FILE).write_bytes(b"damaged")
    assert (
        main(
            [
                "detect",
                str(scene / "left.png"),
                "--model",
                str(bundle_copy),
                "--out",
                str(bundle_copy.parent / "r.json"),
            ]
        )
        == 2
    )
    assert main(["eval", "--model", str(bundle_copy), "--data", data, "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert (
        len(err) == 2
        and all("not the network" in line for line in err)
        and not (bundle_copy.parent / "r.json").exists()
    )
    assert main(["fit-judge", "--model", str(bundle_copy), "--data", data, "--kind", "logistic", "--quiet"]) == 0
    assert isinstance(read_judge(bundle_copy), LogisticJudge) and not (bundle_copy / JUDGE_MODEL_FILE).exists()
    assert (
        main(["fit-judge", "--model", str(bundle_copy), "--data", data, "--kind", "logistic", "--augment", "--quiet"])
        == 2
    )
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "--augment" in err and "use --kind cnn" in err
    assert Recognizer(bundle_copy).fusion == "or"  # auto judges alone only with a CNN judge


def test_fit_judge_grid_stride_gives_the_judge_grid_candidates(bundle_copy, synthetic_sets, capsys) -> None:
    """``--grid-stride`` (here with ``--no-augment``) fits the judge on the searches' circles and a grid of
    expected-size ones, and the judge keeps judging both; the logistic judge and a tiny stride refuse it in one line."""
    data = f"synthetic:{synthetic_sets['train']}"
    assert (
        main(
            [
                "fit-judge",
                "--model",
                str(bundle_copy),
                "--data",
                data,
                "--epochs",
                "1",
                "--grid-stride",
                "20",
                "--no-augment",
                "--no-centre-map",
                "--enlarged-views",
                "0",
                "--quiet",
            ]
        )
        == 0
    )
    capsys.readouterr()
    judge = read_judge(bundle_copy)
    assert isinstance(judge, CnnJudge) and judge.grid_stride_px == 20.0 and judge.summary["grid_stride_px"] == 20.0
    assert judge.summary["augment"] is False
    assert judge.summary["grid_region_threshold"] == GRID_FIT_THRESHOLD  # fitted on a wider grid
    rec = Recognizer(bundle_copy)
    image = read_image(next(iter(sorted((synthetic_sets["test"] / "scenes").iterdir()))) / "left.png")
    view = rec.image_candidates(image)
    assert rec.search.grid_stride_px == 20.0
    gridless = rec.with_search(dataclasses.replace(rec.search, grid_stride_px=0))
    assert gridless.search.grid_stride_px == 0.0 and gridless.image_candidates(image).grid.shape == (0, 3)
    # At inference the grid stands where the searches look (the judge's region threshold, 0.3).
    grid = grid_candidates(view.union, rec.work_cfg.image.fruit_diameter_px / 2, 20.0, threshold=0.3)
    assert len(grid) > 0 and np.array_equal(view.grid, grid)
    wide = rec.with_search(dataclasses.replace(rec.search, grid_region_threshold=GRID_FIT_THRESHOLD))
    wide = wide.image_candidates(image).grid
    np.testing.assert_array_equal(
        wide, grid_candidates(view.union, rec.work_cfg.image.fruit_diameter_px / 2, 20.0, GRID_FIT_THRESHOLD)
    )
    assert len(wide) > len(grid)
    with pytest.raises(InputError, match="grid candidates' region threshold"):
        dataclasses.replace(rec.search, grid_region_threshold=1.0)
    assert np.array_equal(view.cnn_xyr, np.vstack([view.cands.xyr, grid]))
    ordered = rec.finder.ordered(view.work, view.maps, view.union)
    moved, p, aspect = rec.judge.judge(view.work, view.union, view.cnn_xyr)
    keep = np.argsort(-p, kind="stable")[: len(ordered)]
    np.testing.assert_allclose(ordered, np.column_stack([moved[keep], p[keep], aspect[keep]]))
    for extra, message in ((["--kind", "logistic"], "use --kind cnn"), ([], "stride must be 0 (none) or 5..200")):
        stride = "20" if extra else "3"
        assert (
            main(["fit-judge", "--model", str(bundle_copy), "--data", data, "--grid-stride", stride, "--quiet", *extra])
            == 2
        )
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and message in err, err
    assert read_judge(bundle_copy).grid_stride_px == 20.0  # the refused fits wrote nothing
    assert main(["eval", "--model", str(bundle_copy), "--data", data, "--quiet"]) == 0
    assert "where the maps exceed 0.3, a grid every 20 px, fitted on 6 images" in capsys.readouterr().out


def test_fit_judge_gives_the_cnn_judge_a_centre_map(bundle_copy, synthetic_sets, capsys) -> None:
    """By default a centre map is fitted beside the CNN judge (centres.onnx, recorded in judge.json)
    with its fine pass (``--fine-scale 0``: without); the judge judges the map's peaks (the working
    image's first, then the fine pass's) after the searches' circles, and a refit with
    ``--no-centre-map`` removes it."""
    data = f"synthetic:{synthetic_sets['train']}"
    args = [
        "fit-judge",
        "--model",
        str(bundle_copy),
        "--data",
        data,
        "--epochs",
        "1",
        "--enlarged-views",
        "0",
        "--quiet",
    ]
    assert main([*args, "--fine-scale", "0"]) == 0
    assert read_judge(bundle_copy).centre_map.fine_scale == 0.0
    assert main(args) == 0
    assert capsys.readouterr().out.strip().endswith(f"{JUDGE_FILE} and its centre map")
    judge = read_judge(bundle_copy)
    assert (
        isinstance(judge, CnnJudge) and isinstance(judge.centre_map, CentreMap) and judge.summary["centre_map"] is True
    )
    assert judge.centre_map.model == bundle_copy / CENTRE_MODEL_FILE and judge.centre_map.threshold == PEAK_THRESHOLD
    assert judge.centre_map.fine_scale == FINE_SCALE == judge.summary["fine_scale"]
    rec = Recognizer(bundle_copy)
    # Fitted on six scenes, the map's best cells lie near the default threshold (0.2-0.25), and on
    # some machines and thread counts below it: a lower one shows peaks everywhere.
    rec.judge.centre_map.threshold = 0.05
    image = read_image(next(iter(sorted((synthetic_sets["test"] / "scenes").iterdir()))) / "left.png")
    view = rec.image_candidates(image)
    diameter = rec.work_cfg.image.fruit_diameter_px
    peaks = rec.judge.centre_map.circles(view.work, view.union, diameter)
    coarse = map_peaks(rec.judge.centre_map.run(view.work, view.union), diameter, 0.05)[:, :3]
    assert len(coarse) > 0  # the scenes' fruit are big and plain: even a short fit finds some
    np.testing.assert_array_equal(peaks[: len(coarse)], coarse)  # the working image's peaks first, then the fine pass's
    ordered = rec.finder.ordered(view.work, view.maps, view.union)
    moved, p, aspect = rec.judge.judge(view.work, view.union, np.vstack([view.cnn_xyr, peaks]))
    keep = np.argsort(-p, kind="stable")[: len(ordered)]
    np.testing.assert_allclose(ordered, np.column_stack([moved[keep], p[keep], aspect[keep]]))
    assert main(["eval", "--model", str(bundle_copy), "--data", data, "--quiet"]) == 0
    assert (
        f"a centre map's peaks from {PEAK_THRESHOLD:g} (and at {FINE_SCALE:g}x), fitted on 6 images"
        in capsys.readouterr().out
    )
    assert (
        main(
            ["fit-judge", "--model", str(bundle_copy), "--data", data, "--centre-map", "--kind", "logistic", "--quiet"]
        )
        == 2
    )
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "use --kind cnn" in err
    for bad in ("1", "-2", "5"):
        assert main(["fit-judge", "--model", str(bundle_copy), "--data", data, "--fine-scale", bad, "--quiet"]) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and "--fine-scale must be 0" in err
    assert (
        main(
            [
                "fit-judge",
                "--model",
                str(bundle_copy),
                "--data",
                data,
                "--epochs",
                "1",
                "--no-centre-map",
                "--enlarged-views",
                "0",
                "--quiet",
            ]
        )
        == 0
    )
    assert read_judge(bundle_copy).centre_map is None and not (bundle_copy / CENTRE_MODEL_FILE).exists()


def test_fit_judge_help_groups_its_options(capsys) -> None:
    """`litchi fit-judge --help`: the options in four groups, each help saying what the option does."""
    assert main(["fit-judge", "--help"]) == 0
    out = capsys.readouterr().out
    groups = ["what is fitted:", "the candidates it sees:", "the logistic judge:", "the CNN judge:"]
    at = [out.find(g) for g in groups]
    assert min(at) > 0 and at == sorted(at), out
    cnn = out[at[3] :]
    assert all(option in cnn for option in ("--centre-map", "--networks", "--grid-stride", "--augment"))
    assert "--l2" in out[at[2] : at[3]] and "--region-threshold" in out[at[1] : at[2]]
    assert "cnn:" not in out and "F1" not in out and "README" not in out  # the group says which; no figures
