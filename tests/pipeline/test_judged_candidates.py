"""How the recogniser uses a bundle's judge of candidates: the candidates it orders and keeps,
the judge fusion, and the ablation and benchmark variants that a judge adds."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from litchi_torch.cli import main
from litchi_torch.data.datasets import load_dataset
from litchi_torch.errors import InputError
from litchi_torch.io import read_image, write_json
from litchi_torch.recognition.candidates import candidate_set
from litchi_torch.recognition.judge.files import write_judge
from litchi_torch.recognition.judge.logistic import FEATURES, LogisticJudge
from litchi_torch.runtime.recognizer import Recognizer


def _constant(p_logit: float) -> LogisticJudge:
    """A logistic judge that gives every candidate the same probability, sigmoid(p_logit)."""
    n = len(FEATURES)
    return LogisticJudge((0.0,) * n, (1.0,) * n, (0.0,) * n, p_logit, 0.2)


def test_logistic_judge_orders_and_judges_every_candidate(bundle_copy, synthetic_sets) -> None:
    """A logistic judge that keeps everything passes every candidate, unfiltered blobs included, in the
    searches' order, searched where the maps' union exceeds the logistic judge's region threshold; one
    that keeps nothing leaves no fruit."""
    image = read_image(next(iter(sorted((synthetic_sets["test"] / "scenes").iterdir()))) / "left.png")
    write_judge(bundle_copy, dataclasses.replace(_constant(10.0), region_threshold=0.3))
    rec = Recognizer(bundle_copy)
    work, _ = rec.working_image(image)
    maps = rec.maps(work)
    union = np.maximum.reduce(list(maps.values()))
    every = candidate_set(work, rec.work_cfg, union > 0.3, rim_test=False).xyr
    ordered = rec.finder.ordered(work, maps)
    np.testing.assert_array_equal(ordered[:, :3], every)
    np.testing.assert_allclose(ordered[:, 3], 1 / (1 + np.exp(-10.0)))  # the probability, the fruit's score
    in_masks = candidate_set(work, rec.work_cfg, union > 0.5, rim_test=False).xyr
    assert len(in_masks) < len(every)  # the fainter region shows the judge more
    write_judge(bundle_copy, _constant(10.0))  # a logistic judge written without a region: inside the masks
    np.testing.assert_array_equal(Recognizer(bundle_copy).finder.ordered(work, maps)[:, :3], in_masks)
    with pytest.raises(InputError, match="region threshold"):
        dataclasses.replace(rec.search, region_threshold=1.0)
    with pytest.raises(InputError, match="smallest radius"):
        rec.with_search(dataclasses.replace(rec.search, radius_min_px=0.5))
    # A judge's smallest radius replaces the configuration's, unless --set gives one.
    write_judge(bundle_copy, dataclasses.replace(_constant(10.0), radius_min_px=6.0))
    assert Recognizer(bundle_copy).work_cfg.recognition.candidates.radius_min_px == 6.0
    assert (
        Recognizer(
            bundle_copy, overrides={"recognition": {"candidates": {"radius_min_px": 12.0}}}
        ).work_cfg.recognition.candidates.radius_min_px
        == 12.0
    )
    write_judge(bundle_copy, _constant(-10.0))
    assert Recognizer(bundle_copy).recognise(image).fruit == []


def test_a_bundle_with_a_judge_under_its_old_name_uses_it(bundle_copy, synthetic_sets) -> None:
    """A bundle written before the judge's files were renamed (``scorer.json``) is judged by it."""
    image = read_image(next(iter(sorted((synthetic_sets["test"] / "scenes").iterdir()))) / "left.png")
    old = dataclasses.replace(_constant(10.0), region_threshold=0.3)
    write_json(bundle_copy / "scorer.json", old.to_dict())
    rec = Recognizer(bundle_copy)
    assert rec.judge == old and rec.search.region_threshold == 0.3
    found = rec.recognise(image)
    assert found.fruit and found.judged


def test_judge_fusion_lets_the_judge_alone_judge(bundle_copy, synthetic_sets, trained, capsys) -> None:
    """`--fusion judge`: one label set, every candidate the judge keeps, suppressed by the centre
    rule and not merged (unless the configuration asks), with no mask gating; it needs a bundle
    with a judge and the image circles. The old name `scored` is read as `judge` by the API and
    refused in one line naming `judge` on the command line."""
    from litchi_torch.errors import BundleError, InputError
    from litchi_torch.recognition.circles import Circle, merge_circles, select_in_mask

    image = read_image(next(iter(sorted((synthetic_sets["test"] / "scenes").iterdir()))) / "left.png")
    write_judge(bundle_copy, _constant(10.0))
    rec = Recognizer(bundle_copy, fusion="judge")
    found = rec.recognise(image)
    assert found.per_classifier == {} and found.fruit and all(c.sources == frozenset({"judge"}) for c in found.fruit)
    assert rec.fusion == "judge" and Recognizer(bundle_copy, fusion="scored").fusion == "judge"
    work, (sx, _) = rec.working_image(image)
    assert sx == 1.0  # a 640x480 scene at 40 px fruit: working px are input px
    ordered = rec.finder.ordered(work, rec.maps(work))
    nms = rec.work_cfg.recognition.candidates.nms
    kept = select_in_mask(ordered, np.zeros(work.shape[:2], np.uint8), 0.0, nms)  # no mask holds anything
    # Every suppression survivor is a fruit, as it is: a judge's circles are not merged.
    np.testing.assert_allclose([(c.x, c.y, c.r, c.score) for c in found.fruit], kept[:, :4])
    merging = Recognizer(bundle_copy, fusion="judge", overrides={"recognition": {"judge": {"merge": True}}})
    merged = merge_circles(
        [Circle(*row) for row in kept[:, :4].tolist()], rec.work_cfg.px(rec.work_cfg.recognition.merge_distance_px)
    )
    assert len(merged) < len(kept)  # the merge joins some
    np.testing.assert_allclose(
        [(c.x, c.y, c.r) for c in merging.recognise(image).fruit], [(c.x, c.y, c.r) for c in merged]
    )
    _, plain = trained
    with pytest.raises(BundleError, match="no judge of candidates"):
        Recognizer(plain, fusion="judge")
    with pytest.raises(InputError, match="circle-method image"):
        Recognizer(bundle_copy, fusion="judge", circle_method="distance")
    argv = [
        "detect",
        str(next(iter(sorted((synthetic_sets["test"] / "scenes").iterdir()))) / "left.png"),
        "--model",
        str(plain),
        "--out",
        "x.json",
        "--fusion",
        "judge",
    ]
    assert main(argv) == 2 and "fit-judge" in capsys.readouterr().err
    assert main([*argv[:-1], "scored"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "'scored' is now called 'judge'" in err, err


def test_ablation_has_the_judge_variant_only_with_a_judge(bundle_copy, synthetic_sets, trained) -> None:
    from litchi_torch.evaluation.ablation import run_ablation

    samples = load_dataset(str(synthetic_sets["test"]))[:1]
    write_judge(bundle_copy, _constant(10.0))
    with_judge = [r["variant"] for r in run_ablation(Recognizer(bundle_copy), samples)]
    assert with_judge[-1] == "judge alone"
    assert "judge alone" not in [r["variant"] for r in run_ablation(Recognizer(trained[1]), samples)]


def test_pipeline_bench_times_the_judge_fusion_too(bundle_copy) -> None:
    """`litchi bench pipeline` times every stage per fusion; a bundle with a judge adds `judge`."""
    import torch

    from litchi_torch.evaluation.pipeline_bench import bench_pipeline

    stages = ("rectify", "graph", "postprocess", "match", "total")
    threads = torch.get_num_threads()
    plain = bench_pipeline((640, 480), [threads + 1], 1, bundle_copy)
    assert torch.get_num_threads() == threads  # restored: the count is process-wide
    assert [r["fusion"] for r in plain["rows"]] == ["or", "learned"]
    write_judge(bundle_copy, _constant(0.0))
    rows = bench_pipeline((640, 480), [threads + 1], 1, bundle_copy)["rows"]
    assert [r["fusion"] for r in rows] == ["or", "learned", "judge"]
    for r in rows:
        assert all(r[k] > 0 for k in stages) and r["total"] >= r["graph"] + r["postprocess"]
