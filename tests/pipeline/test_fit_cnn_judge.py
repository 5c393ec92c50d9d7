"""Fitting a CNN judge with `litchi fit-judge`'s further options (soft labels, several networks,
the small-fruit pass and enlarged views), and the fit's one-line errors."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from litchi_torch.cli import main
from litchi_torch.commands.fit_judge import ENLARGED_VIEWS, RADIUS_MIN, REGION_THRESHOLD
from litchi_torch.data.annotations import Sample
from litchi_torch.data.datasets import load_dataset
from litchi_torch.errors import DataError, InputError
from litchi_torch.io import read_image, read_json, write_json
from litchi_torch.recognition.judge.cnn import GRID_FIT_THRESHOLD, CnnJudge
from litchi_torch.recognition.judge.files import JUDGE_FILE, read_judge
from litchi_torch.runtime.candidates import CandidateSearch
from litchi_torch.runtime.recognizer import Recognizer
from litchi_torch.training.judge.fit import fit_bundle_logistic_judge


def test_fit_judge_soft_labels_teach_the_cnn_judge_its_overlaps(
    bundle_copy, synthetic_sets, capsys, monkeypatch
) -> None:
    """--soft-labels: the network learns each crop's ramped IoU with its best fruit, while the
    judge's fruit count and AUC still read the 0 / 1 labels; a logistic judge refuses it."""
    import litchi_torch.training.judge.cnn_net as cnn_net
    from litchi_torch.training.judge import fit as judge_fit
    from litchi_torch.training.judge.fit import soft_labels

    taught: list[np.ndarray] = []
    real_fit, real_samples = cnn_net.fit_cnn_judge_net, judge_fit.view_cnn_samples
    samples: list = []

    def spy(crops, labels, *args, **kwargs):
        taught.append(np.asarray(labels))
        return real_fit(crops, labels, *args, **kwargs)

    def kept(*args, **kwargs):
        samples.append(real_samples(*args, **kwargs))
        return samples[-1]

    monkeypatch.setattr(cnn_net, "fit_cnn_judge_net", spy)
    monkeypatch.setattr(judge_fit, "view_cnn_samples", kept)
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
                "--no-centre-map",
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
    judge = read_judge(bundle_copy)
    first = np.concatenate([np.arange(len(g.labels)) < g.candidates for g in samples])
    assert judge.summary["soft_labels"] is True and judge.summary["fruit"] == int(labels[first].sum())
    capsys.readouterr()
    assert (
        main(
            [
                "fit-judge",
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


def test_fit_judge_networks_judge_together(bundle_copy, synthetic_sets, capsys, monkeypatch) -> None:
    """--networks 2: two networks fitted on the same crops from seeds 0 and 1 (the first the single
    network's fit), written as one graph whose output is their mean; eval names them; 0 is refused."""
    import torch

    import litchi_torch.training.judge.cnn_net as cnn_net

    fitted: list[tuple[int, np.ndarray, torch.nn.Module]] = []
    real_fit = cnn_net.fit_cnn_judge_net

    def spy(crops, *args, seed, **kwargs):
        net = real_fit(crops, *args, seed=seed, **kwargs)
        fitted.append((seed, crops, net))
        return net

    monkeypatch.setattr(cnn_net, "fit_cnn_judge_net", spy)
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
                "--no-centre-map",
                "--networks",
                "2",
                "--enlarged-views",
                "0",
                "--quiet",
            ]
        )
        == 0
    )
    assert "CNN judge of 2 networks" in capsys.readouterr().out
    assert [seed for seed, _, _ in fitted] == [0, 1] and fitted[0][1] is fitted[1][1]
    judge = read_judge(bundle_copy)
    assert isinstance(judge, CnnJudge) and judge.summary["networks"] == 2 and judge.summary["seed"] == 0
    crops = fitted[0][1][:16]
    with torch.no_grad():
        want = np.mean([net(torch.from_numpy(crops)).numpy() for _, _, net in fitted], 0)
    np.testing.assert_allclose(judge.run(crops), want, atol=1e-5)
    assert main(["eval", "--model", str(bundle_copy), "--data", f"synthetic:{synthetic_sets['test']}", "--quiet"]) == 0
    assert "judge of candidates: cnn of 2 networks (threshold" in capsys.readouterr().out
    assert main(["fit-judge", "--model", str(bundle_copy), "--data", data, "--networks", "0", "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "--networks" in err
    assert (
        main(
            [
                "fit-judge",
                "--model",
                str(bundle_copy),
                "--data",
                data,
                "--networks",
                "2",
                "--kind",
                "logistic",
                "--quiet",
            ]
        )
        == 2
    )
    assert "--kind cnn" in capsys.readouterr().err


def _fit_candidates(bundle, scenes, shares) -> int:
    """How many candidates a judge's fit sees on the scenes at each of ``shares`` of the fruit size,
    counted with a recogniser as the fit makes it (its defaults, without a judge)."""
    search = CandidateSearch(REGION_THRESHOLD, RADIUS_MIN, 0.0, GRID_FIT_THRESHOLD)
    fitting = Recognizer(bundle, overrides={"recognition": {"judge": {"enabled": False}}}).with_search(search)
    images = [read_image(sm.image_path) for sm in load_dataset(str(scenes))]
    return sum(len(fitting.image_candidates(im, share).cnn_xyr) for im in images for share in shares)


def test_small_fruit_pass_fits_and_judges_the_enlarged_image_too(bundle_copy, synthetic_sets, trained, capsys) -> None:
    """``fit-judge --small-fruit-pass 0.6``: the judge is also fitted on every image enlarged so that
    a fruit 0.6 of the expected size is the window across, and records the pass, which inference
    then runs (``recognition.judge.small_fruit_pass``): of the enlarged image's fruit, those under
    ``small_fruit_keep`` of the expected diameter join the first pass's candidates in its px, most
    likely first, and the masks take them from there. Bad values and a bundle without a CNN judge
    are one-line errors."""
    from litchi_torch.errors import BundleError, ConfigError
    from litchi_torch.recognition.circles import select_in_mask

    data = f"synthetic:{synthetic_sets['train']}"
    f, keep = 0.6, 0.75
    argv = ["fit-judge", "--model", str(bundle_copy), "--data", data, "--epochs", "3", "--no-centre-map", "--quiet"]
    assert main([*argv, "--threshold", "0.05", "--small-fruit-pass", str(f)]) == 0
    judge = read_judge(bundle_copy)
    assert judge.small_fruit_pass == f and judge.summary["enlarged_views"] == f and judge.summary["images"] == 6
    # It learned from both passes' candidates, as a fit's recogniser sees them.
    assert judge.summary["candidates"] == _fit_candidates(bundle_copy, synthetic_sets["train"], (1.0, f))
    image = read_image(next(iter(sorted((synthetic_sets["test"] / "scenes").iterdir()))) / "left.png")
    assert (
        Recognizer(bundle_copy).cfg.recognition.judge.small_fruit_min_score == 0.9
    )  # the pass's fruit join from 0.9 by default
    rec = Recognizer(
        bundle_copy, overrides={"recognition": {"judge": {"small_fruit_min_score": 0.0}}}
    )  # all of them, to see the merge
    assert (
        rec.cfg.recognition.judge.small_fruit_pass == f and rec.cfg.recognition.judge.small_fruit_keep == keep
    )  # the judge's pass
    off = {"recognition": {"judge": {"small_fruit_pass": 0.0}}}
    assert Recognizer(bundle_copy, overrides=off).cfg.recognition.judge.small_fruit_pass == 0.0  # --set turns it off
    work, (sx, _) = rec.working_image(image)
    maps = rec.maps(work)
    union = np.maximum.reduce(list(maps.values()))
    merged = rec.finder.find(image, rec.cfg, work, maps, union, sx)
    # The two passes recognised on their own, the second as a recogniser expecting the smaller fruit.
    first = Recognizer(bundle_copy, overrides=off).finder.ordered(work, maps)
    enlarged = Recognizer(bundle_copy, fruit_diameter_px=rec.cfg.image.fruit_diameter_px * f, overrides=off)
    big, (s2, _) = enlarged.working_image(image)
    assert big.shape[1] == round(image.shape[1] * sx / f)
    second = enlarged.finder.ordered(big, enlarged.maps(big))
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
        strict.finder.find(image, strict.cfg, work, maps, union, sx),
        likely[np.argsort(-likely[:, 3], kind="stable")],
    )
    # Judged alone (the default fusion with a judge), the centre rule keeps what it keeps of them.
    kept = select_in_mask(expected, np.zeros(work.shape[:2], np.uint8), 0.0, rec.work_cfg.recognition.candidates.nms)
    found = rec.recognise(image).fruit
    np.testing.assert_allclose([(c.x, c.y, c.r, c.score, c.aspect) for c in found], kept)
    assert any(
        np.isclose(expected[len(first) :, :3], row[:3]).all(1).any() for row in kept
    )  # the pass's own among them
    assert main(["eval", "--model", str(bundle_copy), "--data", f"synthetic:{synthetic_sets['test']}", "--quiet"]) == 0
    assert (
        ", a small-fruit pass at 0.6 of the fruit size, fitted on 6 images"
        " and on them enlarged for fruit 0.6 of the size)" in capsys.readouterr().out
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
    with pytest.raises(InputError, match="small_fruit_pass needs a bundle with a CNN judge"):
        Recognizer(plain, overrides={"recognition": {"judge": {"small_fruit_pass": f}}})
    with pytest.raises(ConfigError, match="small_fruit_pass"):
        Recognizer(bundle_copy, overrides={"recognition": {"judge": {"small_fruit_pass": 1.0}}})
    record = read_json(bundle_copy / JUDGE_FILE)
    write_json(bundle_copy / JUDGE_FILE, {**record, "small_fruit_pass": 2.0})
    with pytest.raises(BundleError, match="small_fruit_pass must be in"):
        read_judge(bundle_copy)


def test_enlarged_views_fit_the_judge_on_the_enlarged_image_but_inference_on_the_first_pass(
    bundle_copy, synthetic_sets, capsys
) -> None:
    """``fit-judge``'s default enlarged views (``--enlarged-views 0.6``): the judge learns from both
    views' candidates, as with the small-fruit pass, but records no pass: inference judges the
    first pass alone."""
    f = ENLARGED_VIEWS
    argv = [
        "fit-judge",
        "--model",
        str(bundle_copy),
        "--data",
        f"synthetic:{synthetic_sets['train']}",
        "--epochs",
        "3",
        "--no-centre-map",
    ]
    assert f == 0.6 and main([*argv, "--quiet", "--threshold", "0.05"]) == 0
    judge = read_judge(bundle_copy)
    assert judge.small_fruit_pass == 0.0 and judge.summary["enlarged_views"] == f
    assert judge.summary["candidates"] == _fit_candidates(bundle_copy, synthetic_sets["train"], (1.0, f))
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
        fit_bundle_logistic_judge(Recognizer(bundle), [dataclasses.replace(clusters_only, condition=None)])
    assert (
        main(
            [
                "fit-judge",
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
                "fit-judge",
                "--model",
                str(bundle),
                "--data",
                f"synthetic:{synthetic_sets['train']}",
                "--fusion",
                "judge",
            ]
        )
        == 2
    )
    assert "--fusion judge" in capsys.readouterr().err
    assert read_judge(bundle) is None  # nothing written


def test_fit_judge_cnn_without_torch_is_a_one_line_error(trained, synthetic_sets, capsys, monkeypatch) -> None:
    """The runtime install has no torch: fitting a CNN judge says so and names the way out."""
    import importlib.util

    _, bundle = trained
    find_spec = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == "torch" else find_spec(name, *a))
    assert main(["fit-judge", "--model", str(bundle), "--data", f"synthetic:{synthetic_sets['train']}"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "torch" in err and "--kind logistic" in err
    assert read_judge(bundle) is None
