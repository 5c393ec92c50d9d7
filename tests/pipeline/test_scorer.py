"""The candidate scorer end to end: `litchi fit-scorer` on synthetic scenes, and how the
recogniser uses a bundle's scorer."""

from __future__ import annotations

import dataclasses
import shutil

import numpy as np
import pytest

from litchi_torch.cli import main
from litchi_torch.commands.fit_scorer import ENLARGED_VIEWS
from litchi_torch.data.annotations import Sample
from litchi_torch.data.datasets import load_dataset
from litchi_torch.errors import DataError, InputError
from litchi_torch.evaluation.recognition_eval import fruit_truth_boxes
from litchi_torch.io import read_image, read_json, write_json
from litchi_torch.recognition.candidates import candidate_set
from litchi_torch.recognition.judge.centres import (
    FINE_SCALE,
    PEAK_THRESHOLD,
    PROPOSAL_MODEL_FILE,
    ProposalMap,
    map_peaks,
)
from litchi_torch.recognition.judge.cnn import GRID_FIT_THRESHOLD, HEAD_MODEL_FILE, CandidateHead, grid_candidates
from litchi_torch.recognition.judge.logistic import FEATURES, SCORER_FILE, CandidateScorer, read_scorer, write_scorer
from litchi_torch.runtime.recognizer import Recognizer
from litchi_torch.training.judge.fit import fit_bundle_scorer, scorer_samples


@pytest.fixture()
def bundle_copy(trained, tmp_path):
    _, bundle = trained
    return shutil.copytree(bundle, tmp_path / "bundle")


def _constant(p_logit: float) -> CandidateScorer:
    """A scorer that gives every candidate the same probability, sigmoid(p_logit)."""
    n = len(FEATURES)
    return CandidateScorer((0.0,) * n, (1.0,) * n, (0.0,) * n, p_logit, 0.2)


def test_fit_scorer_command_writes_a_scorer_the_recogniser_uses(bundle_copy, synthetic_sets, capsys) -> None:
    data = f"synthetic:{synthetic_sets['train']}"
    assert main(["fit-scorer", "--model", str(bundle_copy), "--data", data, "--kind", "logistic", "--quiet"]) == 0
    out = capsys.readouterr().out
    assert "AUC" in out and SCORER_FILE in out
    scorer = read_scorer(bundle_copy)
    assert (
        scorer is not None
        and scorer.summary["images"] == 6
        and 0 < scorer.summary["fruit"] < scorer.summary["candidates"]
    )
    assert scorer.summary["auc"] > 0.8  # on the scenes it was fitted on
    rec = Recognizer(bundle_copy)
    assert rec.scorer == scorer
    image = read_image(next(iter(sorted((synthetic_sets["test"] / "scenes").iterdir()))) / "left.png")
    found = rec.recognise(image)
    assert found.fruit and found.scored  # it still finds fruit, scored by their probabilities
    assert all(0 < c.score < 1 for c in found.fruit)
    assert Recognizer(bundle_copy, overrides={"recognition": {"judge": {"enabled": False}}}).scorer is None


def test_fit_scorer_cnn_writes_a_head_the_recogniser_uses(bundle_copy, synthetic_sets, capsys) -> None:
    """The default kind: a CNN head (scorer.json naming scorer.onnx) that moves and judges the
    candidates (without its centre map exactly the searches' circles, no grid; fitted here without
    the enlarged views, which a test below fits; with photometric augmentation, the default); a
    logistic fit afterwards replaces it, refuses --augment, and a damaged head is a one-line error."""
    data = f"synthetic:{synthetic_sets['train']}"
    assert (
        main(
            [
                "fit-scorer",
                "--model",
                str(bundle_copy),
                "--data",
                data,
                "--epochs",
                "3",
                "--no-proposals",
                "--enlarged-views",
                "0",
                "--quiet",
            ]
        )
        == 0
    )
    out = capsys.readouterr().out
    assert "CNN head" in out and SCORER_FILE in out
    head = read_scorer(bundle_copy)
    assert (
        isinstance(head, CandidateHead)
        and head.threshold == 0.5
        and (head.region_threshold, head.radius_min_px) == (0.3, 6.0)
    )
    assert (
        head.summary["region_threshold"] == 0.3 and head.summary["radius_min_px"] == 6.0 and head.grid_stride_px == 0.0
    )
    assert (
        head.summary["images"] == 6
        and head.summary["epochs"] == 3
        and 0 < head.summary["fruit"] < head.summary["candidates"]
    )
    assert head.summary["augment"] is True and head.proposals is None  # photometric augmentation by default
    assert head.summary["enlarged_views"] == 0.0 and head.summary["soft_labels"] is False
    assert head.summary["crops"] > head.summary["candidates"]  # the second looks
    rec = Recognizer(bundle_copy)
    assert isinstance(rec.scorer, CandidateHead) and rec.scorer.flips == 4 and rec.scorer.scales == (0.87, 1.15)
    plain = Recognizer(bundle_copy, overrides={"recognition": {"judge": {"flips": 1, "scales": []}}}).scorer
    assert (plain.flips, plain.scales) == (
        1,
        (),
    ) and rec.scorer.group == 0.1  # the fastest; shared second looks by default
    assert Recognizer(bundle_copy, overrides={"recognition": {"judge": {"group": 0}}}).scorer.group == 0.0
    # The default fusion, auto, is the head judging alone; without the head, or without the image's
    # circles, it is the bundle's own; a fusion named is kept.
    assert rec.fusion == "scored" and Recognizer(bundle_copy, fusion="or").fusion == "or"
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
    maps = rec._maps(work)
    ordered = rec._ordered_candidates(work, maps)
    union = np.maximum.reduce(list(maps.values()))
    every = candidate_set(work, rec.work_cfg, union > 0.3, rim_test=False).xyr  # the head's region
    moved, p, aspect = rec.scorer.judge(work, union, every)
    keep = np.argsort(-p, kind="stable")[: len(ordered)]
    np.testing.assert_allclose(ordered, np.column_stack([moved[keep], p[keep], aspect[keep]]))  # moved, judged, ordered
    assert (ordered[:, 3] >= 0.5).all()
    found = Recognizer(bundle_copy, fusion="scored").recognise(image)
    assert found.scored and all(0.5 <= c.score < 1 for c in found.fruit)
    assert [c.box for c in rec.recognise(image).fruit] == [c.box for c in found.fruit]
    table = bundle_copy / "table.json"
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
    (bundle_copy / HEAD_MODEL_FILE).write_bytes(b"damaged")
    assert (
        main(["detect", str(scene / "left.png"), "--model", str(bundle_copy), "--out", str(bundle_copy / "r.json")])
        == 2
    )
    assert main(["eval", "--model", str(bundle_copy), "--data", data, "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2 and all("not the network" in line for line in err) and not (bundle_copy / "r.json").exists()
    assert main(["fit-scorer", "--model", str(bundle_copy), "--data", data, "--kind", "logistic", "--quiet"]) == 0
    assert isinstance(read_scorer(bundle_copy), CandidateScorer) and not (bundle_copy / HEAD_MODEL_FILE).exists()
    assert (
        main(["fit-scorer", "--model", str(bundle_copy), "--data", data, "--kind", "logistic", "--augment", "--quiet"])
        == 2
    )
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "--augment" in err and "use --kind cnn" in err
    assert Recognizer(bundle_copy).fusion == "or"  # auto judges alone only with a CNN head


def test_fit_scorer_grid_stride_gives_the_head_grid_candidates(bundle_copy, synthetic_sets, capsys) -> None:
    """``--grid-stride`` (here with ``--no-augment``) fits the head on the searches' circles and a grid of
    expected-size ones, and the head keeps judging both; the logistic scorer and a tiny stride refuse it in one line."""
    data = f"synthetic:{synthetic_sets['train']}"
    assert (
        main(
            [
                "fit-scorer",
                "--model",
                str(bundle_copy),
                "--data",
                data,
                "--epochs",
                "1",
                "--grid-stride",
                "20",
                "--no-augment",
                "--no-proposals",
                "--enlarged-views",
                "0",
                "--quiet",
            ]
        )
        == 0
    )
    capsys.readouterr()
    head = read_scorer(bundle_copy)
    assert isinstance(head, CandidateHead) and head.grid_stride_px == 20.0 and head.summary["grid_stride_px"] == 20.0
    assert head.summary["augment"] is False
    assert head.summary["grid_region_threshold"] == GRID_FIT_THRESHOLD  # fitted on a wider grid
    rec = Recognizer(bundle_copy)
    assert rec.candidate_grid == 20.0 and Recognizer(bundle_copy, candidate_grid=0).candidate_grid == 0.0
    image = read_image(next(iter(sorted((synthetic_sets["test"] / "scenes").iterdir()))) / "left.png")
    view = rec.image_candidates(image)
    # At inference the grid stands where the searches look (the head's region threshold, 0.3).
    grid = grid_candidates(view.union, rec.work_cfg.image.fruit_diameter_px / 2, 20.0, threshold=0.3)
    assert len(grid) > 0 and np.array_equal(view.grid, grid)
    wide = Recognizer(bundle_copy, candidate_grid_region=GRID_FIT_THRESHOLD).image_candidates(image).grid
    np.testing.assert_array_equal(
        wide, grid_candidates(view.union, rec.work_cfg.image.fruit_diameter_px / 2, 20.0, GRID_FIT_THRESHOLD)
    )
    assert len(wide) > len(grid)
    with pytest.raises(InputError, match="grid candidates' region threshold"):
        Recognizer(bundle_copy, candidate_grid_region=1.0)
    assert np.array_equal(view.head_xyr, np.vstack([view.cands.xyr, grid]))
    ordered = rec._ordered_candidates(view.work, view.maps, view.union)
    moved, p, aspect = rec.scorer.judge(view.work, view.union, view.head_xyr)
    keep = np.argsort(-p, kind="stable")[: len(ordered)]
    np.testing.assert_allclose(ordered, np.column_stack([moved[keep], p[keep], aspect[keep]]))
    for extra, message in ((["--kind", "logistic"], "use --kind cnn"), ([], "stride must be 0 (none) or 5..200")):
        stride = "20" if extra else "3"
        assert (
            main(
                ["fit-scorer", "--model", str(bundle_copy), "--data", data, "--grid-stride", stride, "--quiet", *extra]
            )
            == 2
        )
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and message in err, err
    assert read_scorer(bundle_copy).grid_stride_px == 20.0  # the refused fits wrote nothing
    assert main(["eval", "--model", str(bundle_copy), "--data", data, "--quiet"]) == 0
    assert "where the maps exceed 0.3, a grid every 20 px, fitted on 6 images" in capsys.readouterr().out


def test_fit_scorer_proposals_give_the_head_a_centre_map(bundle_copy, synthetic_sets, capsys) -> None:
    """By default a centre map is fitted beside the head (proposals.onnx, recorded in scorer.json)
    with its fine pass (``--fine-scale 0``: without); the head judges the map's peaks (the working
    image's first, then the fine pass's) after the searches' circles, and a refit with
    ``--no-proposals`` removes it."""
    data = f"synthetic:{synthetic_sets['train']}"
    args = [
        "fit-scorer",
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
    assert read_scorer(bundle_copy).proposals.fine_scale == 0.0
    assert main(args) == 0
    assert capsys.readouterr().out.strip().endswith(f"{SCORER_FILE} and its centre map")
    head = read_scorer(bundle_copy)
    assert (
        isinstance(head, CandidateHead)
        and isinstance(head.proposals, ProposalMap)
        and head.summary["proposals"] is True
    )
    assert head.proposals.model == bundle_copy / PROPOSAL_MODEL_FILE and head.proposals.threshold == PEAK_THRESHOLD
    assert head.proposals.fine_scale == FINE_SCALE == head.summary["fine_scale"]
    rec = Recognizer(bundle_copy)
    # Fitted on six scenes, the map's best cells lie near the default threshold (0.2-0.25), and on
    # some machines and thread counts below it: a lower one shows peaks everywhere.
    rec.scorer.proposals.threshold = 0.05
    image = read_image(next(iter(sorted((synthetic_sets["test"] / "scenes").iterdir()))) / "left.png")
    view = rec.image_candidates(image)
    diameter = rec.work_cfg.image.fruit_diameter_px
    peaks = rec.scorer.proposals.propose(view.work, view.union, diameter)
    coarse = map_peaks(rec.scorer.proposals.run(view.work, view.union), diameter, 0.05)[:, :3]
    assert len(coarse) > 0  # the scenes' fruit are big and plain: even a short fit finds some
    np.testing.assert_array_equal(peaks[: len(coarse)], coarse)  # the working image's peaks first, then the fine pass's
    ordered = rec._ordered_candidates(view.work, view.maps, view.union)
    moved, p, aspect = rec.scorer.judge(view.work, view.union, np.vstack([view.head_xyr, peaks]))
    keep = np.argsort(-p, kind="stable")[: len(ordered)]
    np.testing.assert_allclose(ordered, np.column_stack([moved[keep], p[keep], aspect[keep]]))
    assert main(["eval", "--model", str(bundle_copy), "--data", data, "--quiet"]) == 0
    assert (
        f"a centre map's peaks from {PEAK_THRESHOLD:g} (and at {FINE_SCALE:g}x), fitted on 6 images"
        in capsys.readouterr().out
    )
    assert (
        main(
            ["fit-scorer", "--model", str(bundle_copy), "--data", data, "--proposals", "--kind", "logistic", "--quiet"]
        )
        == 2
    )
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "use --kind cnn" in err
    for bad in ("1", "-2", "5"):
        assert main(["fit-scorer", "--model", str(bundle_copy), "--data", data, "--fine-scale", bad, "--quiet"]) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and "--fine-scale must be 0" in err
    assert (
        main(
            [
                "fit-scorer",
                "--model",
                str(bundle_copy),
                "--data",
                data,
                "--epochs",
                "1",
                "--no-proposals",
                "--enlarged-views",
                "0",
                "--quiet",
            ]
        )
        == 0
    )
    assert read_scorer(bundle_copy).proposals is None and not (bundle_copy / PROPOSAL_MODEL_FILE).exists()


def test_scorer_orders_and_judges_every_candidate(bundle_copy, synthetic_sets) -> None:
    """A scorer that keeps everything passes every candidate, unfiltered blobs included, in the
    searches' order, searched where the maps' union exceeds the scorer's region threshold; one
    that keeps nothing leaves no fruit."""
    image = read_image(next(iter(sorted((synthetic_sets["test"] / "scenes").iterdir()))) / "left.png")
    write_scorer(bundle_copy, dataclasses.replace(_constant(10.0), region_threshold=0.3))
    rec = Recognizer(bundle_copy)
    work, _ = rec.working_image(image)
    maps = rec._maps(work)
    union = np.maximum.reduce(list(maps.values()))
    every = candidate_set(work, rec.work_cfg, union > 0.3, rim_test=False).xyr
    ordered = rec._ordered_candidates(work, maps)
    np.testing.assert_array_equal(ordered[:, :3], every)
    np.testing.assert_allclose(ordered[:, 3], 1 / (1 + np.exp(-10.0)))  # the probability, the fruit's score
    in_masks = candidate_set(work, rec.work_cfg, union > 0.5, rim_test=False).xyr
    assert len(in_masks) < len(every)  # the fainter region shows the judge more
    write_scorer(bundle_copy, _constant(10.0))  # a scorer written without a region: inside the masks
    np.testing.assert_array_equal(Recognizer(bundle_copy)._ordered_candidates(work, maps)[:, :3], in_masks)
    with pytest.raises(InputError, match="region threshold"):
        Recognizer(bundle_copy, candidate_region=1.0)
    with pytest.raises(InputError, match="smallest radius"):
        Recognizer(bundle_copy, candidate_radius_min=0.5)
    # A judge's smallest radius replaces the configuration's, unless --set gives one.
    write_scorer(bundle_copy, dataclasses.replace(_constant(10.0), radius_min_px=6.0))
    assert Recognizer(bundle_copy).work_cfg.recognition.candidates.radius_min_px == 6.0
    assert (
        Recognizer(
            bundle_copy, overrides={"recognition": {"candidates": {"radius_min_px": 12.0}}}
        ).work_cfg.recognition.candidates.radius_min_px
        == 12.0
    )
    write_scorer(bundle_copy, _constant(-10.0))
    assert Recognizer(bundle_copy).recognise(image).fruit == []


def _clipped_squares(xyr: np.ndarray, image_size: tuple[int, int]) -> np.ndarray:
    """``(N, 4)`` each circle's square, clipped to the pixel centres of an ``(h, w)`` image."""
    x, y, r = xyr.T
    h, w = image_size
    return np.column_stack(
        [np.clip(x - r, 0, w - 1), np.clip(y - r, 0, h - 1), np.clip(x + r, 0, w - 1), np.clip(y + r, 0, h - 1)]
    )


def test_scorer_labels_follow_the_truth(trained, synthetic_sets) -> None:
    """Labels: a candidate is a fruit when its square, clipped to the image, overlaps a true box at IoU >= 0.5."""
    from litchi_torch.evaluation.metrics import box_iou

    _, bundle = trained
    rec = Recognizer(bundle)
    sample = load_dataset(str(synthetic_sets["train"]))[0]
    features, labels = scorer_samples(rec, sample)
    image = read_image(sample.image_path)
    work, _ = rec.working_image(image)
    cands = candidate_set(
        work, rec.work_cfg, np.maximum.reduce(list(rec._maps(work).values())) > 0.5, rim_test=False
    )  # no judge: the masks
    want = box_iou(_clipped_squares(cands.xyr, work.shape[:2]), fruit_truth_boxes(sample)).max(1) >= 0.5
    assert features.shape == (len(cands.xyr), len(FEATURES)) and labels.tolist() == want.astype(float).tolist()
    assert labels.sum() > 0


def test_head_samples_follow_the_truth(trained, synthetic_sets) -> None:
    """The head's crops: every candidate, then one jittered circle per candidate near a fruit, each
    labelled by the IoU rule, with the correction that moves it onto its best fruit."""
    from litchi_torch.evaluation.metrics import box_iou
    from litchi_torch.recognition.judge.cnn import box_circles, refine_circles
    from litchi_torch.training.judge.fit import TARGET_IOU, head_samples

    _, bundle = trained
    rec = Recognizer(bundle)
    sample = load_dataset(str(synthetic_sets["train"]))[0]
    got = head_samples(rec, sample, np.random.default_rng(0))
    view = rec.image_candidates(read_image(sample.image_path))
    truth = fruit_truth_boxes(sample)  # a 640x480 scene at 40 px fruit: working px are input px
    iou = box_iou(_clipped_squares(view.cands.xyr, view.work.shape[:2]), truth)
    n_near = int((iou.max(1) >= TARGET_IOU).sum())
    assert got.candidates == len(view.cands.xyr) and len(got.labels) == got.candidates + n_near > got.candidates
    assert got.crops.shape == (len(got.labels), 5, 32, 32)
    np.testing.assert_array_equal(got.labels[: got.candidates], (iou.max(1) >= 0.5).astype(float))
    np.testing.assert_allclose(got.overlaps[: got.candidates], iou.max(1), atol=1e-12)
    np.testing.assert_array_equal(got.labels, (got.overlaps >= 0.5).astype(float))
    assert got.labels[got.candidates :].mean() > 0.7  # the second looks sit on their fruit
    # Corrections undo to the best fruit's circle, where a fruit is near.
    near = got.has_target[: got.candidates]
    best = truth[iou.argmax(1)[near]]
    moved = refine_circles(view.cands.xyr[near], got.targets[: got.candidates][near, :3])
    np.testing.assert_allclose(moved, box_circles(best), atol=1e-9)
    aspect = np.log((best[:, 2] - best[:, 0]) / (best[:, 3] - best[:, 1]))
    np.testing.assert_allclose(got.targets[: got.candidates][near, 3], aspect, atol=1e-9)  # and their boxes' shapes


def test_soft_labels_ramp_with_the_overlap() -> None:
    """IoU-aware targets: 0 up to IoU 0.35, 1 from 0.65, a straight line between through 0.5 at the
    counting rule's IoU."""
    from litchi_torch.training.judge.fit import MATCH_IOU, SOFT_LABEL_RAMP, soft_labels

    iou = np.array([0.0, 0.2, 0.35, 0.41, MATCH_IOU, 0.6, 0.65, 0.9, 1.0])
    want = [min(1.0, max(0.0, (v - 0.35) / 0.3)) for v in iou]
    assert SOFT_LABEL_RAMP == (0.35, 0.65)
    np.testing.assert_allclose(soft_labels(iou), want, atol=1e-12)
    assert soft_labels(np.array([MATCH_IOU]))[0] == pytest.approx(0.5)


def test_fit_scorer_soft_labels_teach_the_head_its_overlaps(bundle_copy, synthetic_sets, capsys, monkeypatch) -> None:
    """--soft-labels: the network learns each crop's ramped IoU with its best fruit, while the
    head's fruit count and AUC still read the 0 / 1 labels; a logistic scorer refuses it."""
    import litchi_torch.training.judge.cnn_net as candidate_net
    from litchi_torch.training.judge import fit as scorer_fit
    from litchi_torch.training.judge.fit import soft_labels

    taught: list[np.ndarray] = []
    real_fit, real_samples = candidate_net.fit_candidate_net, scorer_fit.view_head_samples
    samples: list = []

    def spy(crops, labels, *args, **kwargs):
        taught.append(np.asarray(labels))
        return real_fit(crops, labels, *args, **kwargs)

    def kept(*args, **kwargs):
        samples.append(real_samples(*args, **kwargs))
        return samples[-1]

    monkeypatch.setattr(candidate_net, "fit_candidate_net", spy)
    monkeypatch.setattr(scorer_fit, "view_head_samples", kept)
    data = f"synthetic:{synthetic_sets['train']}"
    assert (
        main(
            [
                "fit-scorer",
                "--model",
                str(bundle_copy),
                "--data",
                data,
                "--epochs",
                "1",
                "--no-proposals",
                "--enlarged-views",
                "0",
                "--soft-labels",
                "--quiet",
            ]
        )
        == 0
    )
    overlaps = np.concatenate([g.overlaps for g in samples])
    labels = np.concatenate([g.labels for g in samples])
    np.testing.assert_array_equal(labels, (overlaps >= 0.5).astype(float))
    np.testing.assert_allclose(taught[0], soft_labels(overlaps))
    assert 0 < np.mean((taught[0] > 0) & (taught[0] < 1)) < 0.5  # some crops sit between
    head = read_scorer(bundle_copy)
    first = np.concatenate([np.arange(len(g.labels)) < g.candidates for g in samples])
    assert head.summary["soft_labels"] is True and head.summary["fruit"] == int(labels[first].sum())
    capsys.readouterr()
    assert (
        main(
            [
                "fit-scorer",
                "--model",
                str(bundle_copy),
                "--data",
                data,
                "--kind",
                "logistic",
                "--soft-labels",
                "--quiet",
            ]
        )
        == 2
    )
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "--kind cnn" in err


def test_head_labels_clip_circles_to_the_image(trained, synthetic_sets) -> None:
    """A circle on a fruit cut by the image's left edge reaches past it: clipped, as its label will
    be, it covers the fruit's box at IoU 25/30 and is a fruit; unclipped it would not be (IoU 0.38)."""
    from litchi_torch.evaluation.metrics import box_iou
    from litchi_torch.training.judge.fit import view_head_samples

    _, bundle = trained
    view = Recognizer(bundle).image_candidates(read_image(load_dataset(str(synthetic_sets["train"]))[0].image_path))
    truth = np.array([[0.0, 100.0, 30.0, 160.0]])  # the right half of a 60 px fruit centred on x = 0
    circle = np.array([[-5.0, 130.0, 30.0]])
    assert box_iou(np.array([[-35.0, 100.0, 25.0, 160.0]]), truth)[0, 0] < 0.5
    got = view_head_samples(view, truth, np.random.default_rng(0), extra=circle)
    assert got.labels[got.candidates - 1] == 1.0 and got.has_target[got.candidates - 1]
    np.testing.assert_allclose(
        got.targets[got.candidates - 1], [(15 + 5) / 30, 0.0, np.log(22.5 / 30), np.log(0.5)], atol=1e-12
    )


def test_fit_scorer_heads_fits_networks_that_judge_together(bundle_copy, synthetic_sets, capsys, monkeypatch) -> None:
    """--heads 2: two networks fitted on the same crops from seeds 0 and 1 (the first the single
    head's fit), written as one graph whose output is their mean; eval names them; 0 is refused."""
    import torch

    import litchi_torch.training.judge.cnn_net as candidate_net

    fitted: list[tuple[int, np.ndarray, torch.nn.Module]] = []
    real_fit = candidate_net.fit_candidate_net

    def spy(crops, *args, seed, **kwargs):
        net = real_fit(crops, *args, seed=seed, **kwargs)
        fitted.append((seed, crops, net))
        return net

    monkeypatch.setattr(candidate_net, "fit_candidate_net", spy)
    data = f"synthetic:{synthetic_sets['train']}"
    assert (
        main(
            [
                "fit-scorer",
                "--model",
                str(bundle_copy),
                "--data",
                data,
                "--epochs",
                "1",
                "--no-proposals",
                "--heads",
                "2",
                "--enlarged-views",
                "0",
                "--quiet",
            ]
        )
        == 0
    )
    assert "CNN head of 2 networks" in capsys.readouterr().out
    assert [seed for seed, _, _ in fitted] == [0, 1] and fitted[0][1] is fitted[1][1]
    head = read_scorer(bundle_copy)
    assert isinstance(head, CandidateHead) and head.summary["heads"] == 2 and head.summary["seed"] == 0
    crops = fitted[0][1][:16]
    with torch.no_grad():
        want = np.mean([net(torch.from_numpy(crops)).numpy() for _, _, net in fitted], 0)
    np.testing.assert_allclose(head._run(crops), want, atol=1e-5)
    assert main(["eval", "--model", str(bundle_copy), "--data", f"synthetic:{synthetic_sets['test']}", "--quiet"]) == 0
    assert "judge of candidates: cnn of 2 networks (threshold" in capsys.readouterr().out
    assert main(["fit-scorer", "--model", str(bundle_copy), "--data", data, "--heads", "0", "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "--heads" in err
    assert (
        main(
            ["fit-scorer", "--model", str(bundle_copy), "--data", data, "--heads", "2", "--kind", "logistic", "--quiet"]
        )
        == 2
    )
    assert "--kind cnn" in capsys.readouterr().err


def _fit_candidates(bundle, scenes, shares) -> int:
    """How many candidates a head's fit sees on the scenes at each of ``shares`` of the fruit size,
    counted with a recogniser as the fit makes it (its defaults, without a judge)."""
    fitting = Recognizer(
        bundle, overrides={"recognition": {"judge": {"enabled": False}}}, candidate_region=0.3, candidate_radius_min=6.0
    )
    images = [read_image(sm.image_path) for sm in load_dataset(str(scenes))]
    return sum(len(fitting.image_candidates(im, share).head_xyr) for im in images for share in shares)


def test_small_fruit_pass_fits_and_judges_the_enlarged_image_too(bundle_copy, synthetic_sets, trained, capsys) -> None:
    """``fit-scorer --small-fruit-pass 0.6``: the head is also fitted on every image enlarged so that
    a fruit 0.6 of the expected size is the window across, and records the pass, which inference
    then runs (``recognition.judge.small_fruit_pass``): of the enlarged image's fruit, those under
    ``small_fruit_keep`` of the expected diameter join the first pass's candidates in its px, most
    likely first, and the masks take them from there. Bad values and a bundle without a CNN head
    are one-line errors."""
    from litchi_torch.errors import BundleError, ConfigError
    from litchi_torch.recognition.circles import select_in_mask

    data = f"synthetic:{synthetic_sets['train']}"
    f, keep = 0.6, 0.75
    argv = ["fit-scorer", "--model", str(bundle_copy), "--data", data, "--epochs", "3", "--no-proposals", "--quiet"]
    assert main([*argv, "--threshold", "0.05", "--small-fruit-pass", str(f)]) == 0
    head = read_scorer(bundle_copy)
    assert head.small_fruit_pass == f and head.summary["enlarged_views"] == f and head.summary["images"] == 6
    # It learned from both passes' candidates, as a fit's recogniser sees them.
    assert head.summary["candidates"] == _fit_candidates(bundle_copy, synthetic_sets["train"], (1.0, f))
    image = read_image(next(iter(sorted((synthetic_sets["test"] / "scenes").iterdir()))) / "left.png")
    assert (
        Recognizer(bundle_copy).cfg.recognition.judge.small_fruit_min_score == 0.9
    )  # the pass's fruit join from 0.9 by default
    rec = Recognizer(
        bundle_copy, overrides={"recognition": {"judge": {"small_fruit_min_score": 0.0}}}
    )  # all of them, to see the merge
    assert (
        rec.cfg.recognition.judge.small_fruit_pass == f and rec.cfg.recognition.judge.small_fruit_keep == keep
    )  # the head's pass
    off = {"recognition": {"judge": {"small_fruit_pass": 0.0}}}
    assert Recognizer(bundle_copy, overrides=off).cfg.recognition.judge.small_fruit_pass == 0.0  # --set turns it off
    work, (sx, _) = rec.working_image(image)
    maps = rec._maps(work)
    union = np.maximum.reduce(list(maps.values()))
    merged = rec._image_candidates(image, rec.cfg, work, maps, union, sx)
    # The two passes recognised on their own, the second as a recogniser expecting the smaller fruit.
    first = Recognizer(bundle_copy, overrides=off)._ordered_candidates(work, maps)
    enlarged = Recognizer(bundle_copy, fruit_diameter_px=rec.cfg.image.fruit_diameter_px * f, overrides=off)
    big, (s2, _) = enlarged.working_image(image)
    assert big.shape[1] == round(image.shape[1] * sx / f)
    second = enlarged._ordered_candidates(big, enlarged._maps(big))
    # Into input px by the pixel-centre rule, then into the first pass's px.
    xy = ((second[:, :2] + 0.5) / s2 - 0.5 + 0.5) * sx - 0.5
    r = second[:, 2] / s2 * sx
    small = r < keep * 20.0  # a 40 px fruit at the first pass's working size
    assert 0 < small.sum() < len(second)  # some of the pass's fruit are small, some not
    mapped = np.column_stack([xy, r, second[:, 3:]])
    both = np.vstack([first, mapped[small]])
    expected = both[np.argsort(-both[:, 3], kind="stable")]
    np.testing.assert_allclose(merged, expected)
    # With small_fruit_min_score, only the pass's fruit at least that likely join; the first pass's stay.
    bar = float(np.median(second[small, 3]))
    strict = Recognizer(bundle_copy, overrides={"recognition": {"judge": {"small_fruit_min_score": bar}}})
    likely = np.vstack([first, mapped[small & (second[:, 3] >= bar)]])
    assert len(first) < len(likely) < len(both)
    np.testing.assert_allclose(
        strict._image_candidates(image, strict.cfg, work, maps, union, sx),
        likely[np.argsort(-likely[:, 3], kind="stable")],
    )
    # Judged alone (the default fusion with a head), the centre rule keeps what it keeps of them.
    kept = select_in_mask(expected, np.zeros(work.shape[:2], np.uint8), 0.0, rec.work_cfg.recognition.candidates.nms)
    found = rec.recognise(image).fruit
    np.testing.assert_allclose([(c.x, c.y, c.r, c.score, c.aspect) for c in found], kept)
    assert any(
        np.isclose(expected[len(first) :, :3], row[:3]).all(1).any() for row in kept
    )  # the pass's own among them
    assert main(["eval", "--model", str(bundle_copy), "--data", f"synthetic:{synthetic_sets['test']}", "--quiet"]) == 0
    assert (
        ", a small-fruit pass at 0.6 of the fruit size, fitted on 6 images and on them enlarged for fruit 0.6 of the size)"
        in capsys.readouterr().out
    )
    for bad, flag in (
        (["--small-fruit-pass", "1.5"], "--small-fruit-pass"),
        (["--small-fruit-pass", "0.6", "--kind", "logistic"], "--small-fruit-pass"),
        (["--small-fruit-pass", "0.6", "--enlarged-views", "0.5"], "--enlarged-views"),
        (["--enlarged-views", "1.5"], "--enlarged-views"),
        (["--enlarged-views", "0.6", "--kind", "logistic"], "--enlarged-views"),
    ):
        assert main([*argv, *bad]) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and flag in err
    _, plain = trained
    with pytest.raises(InputError, match="small_fruit_pass needs a bundle with a CNN head"):
        Recognizer(plain, overrides={"recognition": {"judge": {"small_fruit_pass": f}}})
    with pytest.raises(ConfigError, match="small_fruit_pass"):
        Recognizer(bundle_copy, overrides={"recognition": {"judge": {"small_fruit_pass": 1.0}}})
    record = read_json(bundle_copy / SCORER_FILE)
    write_json(bundle_copy / SCORER_FILE, {**record, "small_fruit_pass": 2.0})
    with pytest.raises(BundleError, match="small_fruit_pass must be in"):
        read_scorer(bundle_copy)


def test_enlarged_views_fit_the_head_on_the_enlarged_image_but_inference_on_the_first_pass(
    bundle_copy, synthetic_sets, capsys
) -> None:
    """``fit-scorer``'s default enlarged views (``--enlarged-views 0.6``): the head learns from both
    views' candidates, as with the small-fruit pass, but records no pass: inference judges the
    first pass alone."""
    f = ENLARGED_VIEWS
    argv = [
        "fit-scorer",
        "--model",
        str(bundle_copy),
        "--data",
        f"synthetic:{synthetic_sets['train']}",
        "--epochs",
        "3",
        "--no-proposals",
    ]
    assert f == 0.6 and main([*argv, "--quiet", "--threshold", "0.05"]) == 0
    head = read_scorer(bundle_copy)
    assert head.small_fruit_pass == 0.0 and head.summary["enlarged_views"] == f
    assert head.summary["candidates"] == _fit_candidates(bundle_copy, synthetic_sets["train"], (1.0, f))
    assert Recognizer(bundle_copy).cfg.recognition.judge.small_fruit_pass == 0.0
    capsys.readouterr()
    assert main(["eval", "--model", str(bundle_copy), "--data", f"synthetic:{synthetic_sets['test']}", "--quiet"]) == 0
    out = capsys.readouterr().out
    assert "fitted on 6 images and on them enlarged for fruit 0.6 of the size)" in out and "small-fruit pass" not in out


def test_fit_needs_per_fruit_truth(trained, synthetic_sets, capsys) -> None:
    _, bundle = trained
    sample = load_dataset(str(synthetic_sets["train"]))[0]
    clusters_only = Sample(image_path=sample.image_path, cluster_boxes=np.array([[0.0, 0.0, 10.0, 10.0]]))
    with pytest.raises(DataError, match="per-fruit truth"):
        fit_bundle_scorer(Recognizer(bundle), [dataclasses.replace(clusters_only, condition=None)])
    assert (
        main(
            [
                "fit-scorer",
                "--model",
                str(bundle),
                "--data",
                f"synthetic:{synthetic_sets['train']}",
                "--threshold",
                "1.5",
            ]
        )
        == 2
    )
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "--threshold" in err
    assert (
        main(
            [
                "fit-scorer",
                "--model",
                str(bundle),
                "--data",
                f"synthetic:{synthetic_sets['train']}",
                "--fusion",
                "scored",
            ]
        )
        == 2
    )
    assert "--fusion scored" in capsys.readouterr().err
    assert read_scorer(bundle) is None  # nothing written


def test_fit_scorer_cnn_without_torch_is_a_one_line_error(trained, synthetic_sets, capsys, monkeypatch) -> None:
    """The runtime install has no torch: fitting a CNN head says so and names the way out."""
    import importlib.util

    _, bundle = trained
    find_spec = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == "torch" else find_spec(name, *a))
    assert main(["fit-scorer", "--model", str(bundle), "--data", f"synthetic:{synthetic_sets['train']}"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "torch" in err and "--kind logistic" in err
    assert read_scorer(bundle) is None


def test_scored_fusion_lets_the_scorer_alone_judge(bundle_copy, synthetic_sets, trained, capsys) -> None:
    """`--fusion scored`: one label set, every candidate the scorer keeps, suppressed by the centre
    rule and not merged (unless `recognition.judge.merge`), with no mask gating; it needs a bundle with a
    scorer and the image circles."""
    from litchi_torch.errors import BundleError, InputError
    from litchi_torch.recognition.circles import Circle, merge_circles, select_in_mask

    image = read_image(next(iter(sorted((synthetic_sets["test"] / "scenes").iterdir()))) / "left.png")
    write_scorer(bundle_copy, _constant(10.0))
    rec = Recognizer(bundle_copy, fusion="scored")
    found = rec.recognise(image)
    assert found.per_classifier == {} and found.fruit and all(c.sources == frozenset({"scored"}) for c in found.fruit)
    work, (sx, _) = rec.working_image(image)
    assert sx == 1.0  # a 640x480 scene at 40 px fruit: working px are input px
    ordered = rec._ordered_candidates(work, rec._maps(work))
    nms = rec.work_cfg.recognition.candidates.nms
    kept = select_in_mask(ordered, np.zeros(work.shape[:2], np.uint8), 0.0, nms)  # no mask holds anything
    # Every suppression survivor is a fruit, as it is: a judge's circles are not merged.
    np.testing.assert_allclose([(c.x, c.y, c.r, c.score) for c in found.fruit], kept[:, :4])
    merging = Recognizer(bundle_copy, fusion="scored", overrides={"recognition": {"judge": {"merge": True}}})
    merged = merge_circles(
        [Circle(*row) for row in kept[:, :4].tolist()], rec.work_cfg.px(rec.work_cfg.recognition.merge_distance_px)
    )
    assert len(merged) < len(kept)  # the merge joins some
    np.testing.assert_allclose(
        [(c.x, c.y, c.r) for c in merging.recognise(image).fruit], [(c.x, c.y, c.r) for c in merged]
    )
    _, plain = trained
    with pytest.raises(BundleError, match="no candidate scorer"):
        Recognizer(plain, fusion="scored")
    with pytest.raises(InputError, match="circle-method image"):
        Recognizer(bundle_copy, fusion="scored", circle_method="distance")
    argv = [
        "detect",
        str(next(iter(sorted((synthetic_sets["test"] / "scenes").iterdir()))) / "left.png"),
        "--model",
        str(plain),
        "--out",
        "x.json",
        "--fusion",
        "scored",
    ]
    assert main(argv) == 2 and "fit-scorer" in capsys.readouterr().err


def test_ablation_has_the_scorer_variant_only_with_a_scorer(bundle_copy, synthetic_sets, trained) -> None:
    from litchi_torch.evaluation.ablation import run_ablation

    samples = load_dataset(str(synthetic_sets["test"]))[:1]
    write_scorer(bundle_copy, _constant(10.0))
    with_scorer = [r["variant"] for r in run_ablation(Recognizer(bundle_copy), samples)]
    assert with_scorer[-1] == "candidate scorer alone"
    assert "candidate scorer alone" not in [r["variant"] for r in run_ablation(Recognizer(trained[1]), samples)]


def test_pipeline_bench_times_the_scored_fusion_too(bundle_copy) -> None:
    """`litchi bench pipeline` times every stage per fusion; a bundle with a scorer adds `scored`."""
    import torch

    from litchi_torch.evaluation.pipeline_bench import bench_pipeline

    stages = ("rectify", "graph", "postprocess", "match", "total")
    threads = torch.get_num_threads()
    plain = bench_pipeline((640, 480), [threads + 1], 1, bundle_copy)
    assert torch.get_num_threads() == threads  # restored: the count is process-wide
    assert [r["fusion"] for r in plain["rows"]] == ["or", "learned"]
    write_scorer(bundle_copy, _constant(0.0))
    rows = bench_pipeline((640, 480), [threads + 1], 1, bundle_copy)["rows"]
    assert [r["fusion"] for r in rows] == ["or", "learned", "scored"]
    for r in rows:
        assert all(r[k] > 0 for k in stages) and r["total"] >= r["graph"] + r["postprocess"]
