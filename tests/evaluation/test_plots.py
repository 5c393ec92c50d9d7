"""``litchi eval --plots``: the precision-recall curve against scikit-learn and a loop, the figures
as marked PNGs of their size, the command on one synthetic scene with the packaged model, and its
refusals (an input, another kind of folder, a missing matplotlib) before any evaluation."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
from sklearn.metrics import precision_recall_curve

from litchi_torch.cli import main
from litchi_torch.data.synthetic import write_dataset
from litchi_torch.errors import InputError
from litchi_torch.evaluation import plots
from litchi_torch.evaluation.coco_metrics import coco_ap, coco_pr_curve
from litchi_torch.io import is_own_png, read_image, read_json
from litchi_torch.outputs import check_output

CONDITIONS = ("SFP", "SFN")
MATPLOTLIB = ("matplotlib", "matplotlib.figure", "matplotlib.backends.backend_agg")


def _detections(seed: int, images: int = 3, per_image: int = 13):
    """Images of true boxes far apart, and detections that are each a true box (a TP, each box at
    most once) or a box far from all (an FP), with distinct scores: the TP flags are known. (39
    true boxes: no recall k / 39 but 0 is a recall point j / 100, where a float's last bit decides.)

    Returns:
        ``(pred_boxes, pred_scores, gt_boxes, scores, is_tp)``: per image ``(N_k, 4)``, ``(N_k,)``,
        ``(M_k, 4)``, and all detections' scores and flags.
    """
    rng = np.random.default_rng(seed)
    scores = rng.permutation(images * per_image) / (images * per_image) + 0.01
    pred, pred_scores, gt, flags = [], [], [], []
    for k in range(images):
        truth = np.array([[100.0 * j, 0.0, 100.0 * j + 40, 40.0] for j in range(per_image)])
        tp = rng.random(per_image) < 0.6
        # A TP is its true box (IoU 1); an FP is 200 px below every true box (IoU 0).
        pred.append(np.where(tp[:, None], truth, truth + [0, 200, 0, 200]))
        pred_scores.append(scores[k * per_image : (k + 1) * per_image])
        gt.append(truth)
        flags.append(tp)
    return pred, pred_scores, gt, np.concatenate(pred_scores), np.concatenate(flags)


def test_pr_curve_is_scikit_learns_interpolated_at_cocos_recall_points() -> None:
    pred, pred_scores, gt, scores, is_tp = _detections(0)
    n_truth = sum(len(g) for g in gt)
    recall, precision = coco_pr_curve(pred, pred_scores, gt, 0.5)
    np.testing.assert_allclose(recall, np.linspace(0, 1, 101))
    # scikit-learn's points (it ends with (1, 0) and counts recall against the true detections only)...
    sk_precision, sk_recall, _ = precision_recall_curve(is_tp, scores)
    points_p, points_r = sk_precision[:-1], sk_recall[:-1] * is_tp.sum() / n_truth
    # ...and at each recall point the best precision at that recall or above (0 past the last).
    want = [max(points_p[points_r >= r - 1e-9], default=0.0) for r in recall]
    np.testing.assert_allclose(precision, want)
    assert precision.mean() == pytest.approx(coco_ap(pred, pred_scores, gt, 0.5))


def test_pr_curve_without_true_boxes_is_zero() -> None:
    _, precision = coco_pr_curve([np.array([[0.0, 0, 10, 10]])], [np.array([0.5])], [np.zeros((0, 4))], 0.5)
    assert precision.shape == (101,) and not precision.any()


def _rows() -> list[dict]:
    """An ablation table of three variants on synthetic scenes of two conditions."""
    return [
        {
            "variant": label,
            "ms_per_image": 10.0,
            "clusters_f1": 0.5 + k / 10,
            "fruit_f1": 0.4 + k / 10,
            "clusters_f1_per_condition": {c: 0.3 + k / 10 + j / 100 for j, c in enumerate(CONDITIONS)},
        }
        for k, label in enumerate(["bayes alone", "OR of four (paper)", "detector alone"])
    ]


def test_ablation_groups_are_the_conditions_then_all_images() -> None:
    groups, f1 = plots.ablation_groups(_rows())
    assert groups == [*CONDITIONS, "all: clusters", "all: fruit"]
    np.testing.assert_allclose(f1[1], [0.4, 0.41, 0.6, 0.5])
    real = [{"variant": "svm alone", "ms_per_image": 5.0, "fruit_f1": 0.7}]
    assert plots.ablation_groups(real)[0] == ["all: fruit"] and plots.ablation_groups(real)[1].tolist() == [[0.7]]


def _variants() -> dict[str, dict]:
    """Evaluations of the variants of :func:`_rows`, with their curves, as the ablation returns them."""
    curve = coco_pr_curve(*_detections(0)[:3], 0.5)
    out = {}
    for k, row in enumerate(_rows()):
        curves = {level: (curve[0], curve[1] * (1 - k / 10)) for level in ("fruit", "clusters")}
        out[row["variant"]] = {
            "mean_ms": {"graph": row["ms_per_image"]},
            "table1": {**{c: {} for c in CONDITIONS}, "Total": {"precision": 1.0, "recall": 0.5, "f1": 2 / 3}},
            "clusters": {"f1": row["clusters_f1"], "ap": curves["clusters"][1].mean()},
            "fruit": {"f1": row["fruit_f1"], "ap": curves["fruit"][1].mean()},
            "clusters_per_condition": {c: {"f1": v} for c, v in row["clusters_f1_per_condition"].items()},
            "pr_curves": curves,
        }
    return out


def test_write_plots_writes_marked_pngs_of_their_size(tmp_path) -> None:
    names = plots.write_plots(tmp_path, _variants(), "a test", 0.5)
    assert names == ["pr_fruit.png", "pr_clusters.png", "ablation_f1.png"]
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted([*names, plots.MARKER])
    for name, (w, h) in zip(names, [plots.PR_SIZE_IN, plots.PR_SIZE_IN, plots.BARS_SIZE_IN]):
        assert is_own_png(tmp_path / name), name
        assert read_image(tmp_path / name).shape == (h * plots.DPI, w * plots.DPI, 3)
        assert (tmp_path / name).stat().st_size < 150_000
    assert plots.is_plots_folder(tmp_path) and check_output(tmp_path, plots.PLOTS_KIND) == tmp_path
    assert not plots.is_plots_folder(tmp_path / "none")


def test_depth_error_curves_against_a_loop(tmp_path) -> None:
    """The median and quartiles per distance bin, per condition, as a plain loop over the points
    gives them; a bin with one cluster is left empty; and the figure is a marked PNG of its size."""
    rng = np.random.default_rng(3)
    points = [
        {"condition": c, "z_mm": float(z), "error_mm": float(e)}
        for c in ("CN", "SFP")
        for z, e in zip(rng.uniform(300, 1500, 40), rng.gamma(2.0, 2.0, 40))
    ]
    points.append({"condition": "SBP", "z_mm": 450.0, "error_mm": 9.0})
    curves = plots.depth_error_curves(points)
    assert sorted(curves) == ["CN", "SBP", "SFP"] and np.isnan(curves["SBP"][1]).all()
    for cond in ("CN", "SFP"):
        for b in range(len(plots.DEPTH_BINS_M) - 1):
            lo, hi = plots.DEPTH_BINS_M[b] * 1000, plots.DEPTH_BINS_M[b + 1] * 1000
            errs = sorted(p["error_mm"] for p in points if p["condition"] == cond and lo <= p["z_mm"] < hi)
            if len(errs) < 2:
                assert np.isnan(curves[cond][1, b])
                continue
            mid = len(errs) // 2
            median = errs[mid] if len(errs) % 2 else (errs[mid - 1] + errs[mid]) / 2
            assert curves[cond][1, b] == pytest.approx(median)
            assert curves[cond][2, b] <= median <= curves[cond][3, b]
    plots.plot_depth_error(points, tmp_path / "depth.png", "a test")
    image = read_image(tmp_path / "depth.png")
    assert is_own_png(tmp_path / "depth.png")
    assert image.shape[:2] == (plots.DEPTH_SIZE_IN[1] * plots.DPI, plots.DEPTH_SIZE_IN[0] * plots.DPI)


def test_missing_matplotlib_is_one_line_with_the_extra(monkeypatch) -> None:
    for name in MATPLOTLIB:
        monkeypatch.setitem(sys.modules, name, None)  # importing it raises ImportError
    with pytest.raises(InputError) as err:
        plots.check_matplotlib()
    assert str(err.value) == "--plots needs matplotlib: pip install 'litchi_torch[plots]'"


@pytest.fixture(scope="module")
def scene(tmp_path_factory) -> Path:
    """One synthetic scene (condition SFP)."""
    root = tmp_path_factory.mktemp("plots_scene")
    write_dataset(root, 1, seed=5)
    return root


def test_eval_plots_draws_every_variant(scene, tmp_path, capsys) -> None:
    out, folder = tmp_path / "eval.json", tmp_path / "plots"
    assert main(["eval", "--data", f"synthetic:{scene}", "--plots", str(folder), "--out", str(out), "--quiet"]) == 0
    assert "plots in" in capsys.readouterr().out
    rows = read_json(out)["ablation"]  # --plots turned the ablation on; the packaged model has a detector
    assert [r["variant"] for r in rows][-1] == "detector alone" and len(rows) == 8
    assert list(rows[0]["clusters_f1_per_condition"]) == ["SFP"]
    marker = read_json(folder / plots.MARKER)
    assert list(marker["figures"]) == ["pr_fruit.png", "pr_clusters.png", "ablation_f1.png"]
    assert all(is_own_png(folder / name) for name in marker["figures"])


def test_eval_plots_refuses_inputs_and_other_folders_before_the_run(scene, tmp_path, capsys, monkeypatch) -> None:
    from litchi_torch.runtime.bundle import DEFAULT_BUNDLE

    base = ["eval", "--data", f"synthetic:{scene}", "--quiet", "--plots"]
    user = tmp_path / "mine"
    user.mkdir()
    (user / "notes.txt").write_text("keep")
    cases = [
        (scene, "the input"),
        (scene / "scenes" / "0000", "the input"),
        (DEFAULT_BUNDLE / "plots", "lies inside the input"),
        (user, "is not a folder of litchi plots"),
    ]
    for folder, why in cases:
        assert main([*base, str(folder)]) == 2, folder
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and why in err, err
    assert (user / "notes.txt").read_text() == "keep" and not (DEFAULT_BUNDLE / "plots").exists()
    assert main([*base, str(tmp_path / "p"), "--out", str(tmp_path / "p" / "eval.json")]) == 2
    assert "lies in the --plots folder" in capsys.readouterr().err
    for name in MATPLOTLIB:
        monkeypatch.setitem(sys.modules, name, None)
    assert main([*base, str(tmp_path / "p")]) == 2
    assert "pip install 'litchi_torch[plots]'" in capsys.readouterr().err
