"""``evaluate_recognition`` on synthetic scenes with recognisers whose answers are known: the truth
itself, nothing, a false fruit, and fruit too hidden to count. The counts are worked out by hand
from each scene's ``truth.json``."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

from litchi_torch.config import load_config
from litchi_torch.data.datasets import load_dataset
from litchi_torch.data.synthetic import write_dataset
from litchi_torch.evaluation.recognition_eval import MIN_VISIBLE_FRACTION, evaluate_recognition
from litchi_torch.io import read_json, write_json
from litchi_torch.recognition.circles import Circle
from litchi_torch.recognition.clusters import Cluster, category_of
from litchi_torch.runtime.recognizer import Recognition


@pytest.fixture(scope="module")
def scenes(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("eval_scenes")
    write_dataset(root, 6, seed=5)  # one scene per condition
    return root


class _Known:
    """A recogniser that answers, scene by scene in the dataset's order, from the scene's truth.

    ``mode``: ``truth`` (every countable fruit, its label its true box, the true clusters),
    ``none`` (nothing), ``truth+false`` (the truth and one fruit where none is), ``hidden`` (only
    the fruit too hidden to count)."""

    def __init__(self, truths: list[dict], mode: str) -> None:
        self.cfg = self.work_cfg = load_config()
        self.fusion = "or"
        self._truths, self._mode = iter(truths), mode

    def recognise(self, image: np.ndarray) -> Recognition:
        truth = next(self._truths)
        h, w = image.shape[:2]
        countable = [f for f in truth["fruit"] if f["visible_fraction_left"] >= MIN_VISIBLE_FRACTION]
        hidden = [f for f in truth["fruit"] if f["visible_fraction_left"] < MIN_VISIBLE_FRACTION]
        fruit, clusters = [], []
        if self._mode in ("truth", "truth+false"):
            index = {f["id"]: k for k, f in enumerate(countable)}
            fruit = [Circle(*f["circle_left"], extent=tuple(f["box_left"])) for f in countable]
            for cl in truth["clusters"]:
                members = tuple(sorted(index[i] for i in cl["fruit_ids"] if i in index))
                if members:
                    b = np.array([fruit[m].box for m in members])
                    clusters.append(
                        Cluster(
                            category_of(len(members)),
                            members,
                            (b[:, 0].min(), b[:, 1].min(), b[:, 2].max(), b[:, 3].max()),
                        )
                    )
        if self._mode == "truth+false":
            fruit.append(_far_circle(truth, w, h))
            clusters.append(Cluster("A", (len(fruit) - 1,), fruit[-1].box))
        if self._mode == "hidden":
            fruit = [Circle(*f["circle_left"], extent=tuple(f["box_left"])) for f in hidden]
            clusters = [Cluster("A", (k,), c.box) for k, c in enumerate(fruit)]
        return Recognition(fruit, clusters, {}, 1.0, (w, h), "or")


def _far_circle(truth: dict, w: int, h: int, r: float = 15.0) -> Circle:
    """A circle of radius ``r`` whose box overlaps no fruit of the scene (a scan of the image)."""
    boxes = np.array([f["box_left"] for f in truth["fruit"]]).reshape(-1, 4)
    for y in np.arange(r, h - r, 5.0):
        for x in np.arange(r, w - r, 5.0):
            clear = (
                (x + r < boxes[:, 0] - 1)
                | (x - r > boxes[:, 2] + 1)
                | (y + r < boxes[:, 1] - 1)
                | (y - r > boxes[:, 3] + 1)
            )
            if clear.all():
                return Circle(float(x), float(y), r)
    raise AssertionError("no free place for a false fruit")


def _truths(root: Path) -> tuple[list, list[dict]]:
    samples = load_dataset(str(root))
    return samples, [read_json(s.image_path.parent / "truth.json") for s in samples]


def _expected_clusters(truths: list[dict]) -> tuple[int, int]:
    """(true clusters with a countable member, countable fruit) over the scenes."""
    n_clusters = n_fruit = 0
    for t in truths:
        visible = {f["id"] for f in t["fruit"] if f["visible_fraction_left"] >= MIN_VISIBLE_FRACTION}
        n_fruit += len(visible)
        n_clusters += sum(any(i in visible for i in cl["fruit_ids"]) for cl in t["clusters"])
    return n_clusters, n_fruit


def test_the_truth_scores_perfectly(scenes) -> None:
    samples, truths = _truths(scenes)
    n_clusters, n_fruit = _expected_clusters(truths)
    out = evaluate_recognition(_Known(truths, "truth"), samples)
    total = out["table1"]["Total"]
    assert (total["actual"], total["tp"], total["fp"], total["fn"]) == (n_clusters, n_clusters, 0, 0)
    assert total["precision"] == total["recall"] == total["f1"] == 1.0
    assert sorted(k for k in out["table1"] if k != "Total") == ["CN", "CP", "SBN", "SBP", "SFN", "SFP"]
    fruit = out["fruit"]
    assert (fruit["tp"], fruit["fp"], fruit["fn"]) == (n_fruit, 0, 0) and fruit["ap"] == pytest.approx(1.0)
    clusters = out["clusters"]
    assert clusters["precision"] == clusters["recall"] == 1.0
    assert "| Total | " + str(n_clusters) + " | " + str(n_clusters) + " | 100.00 |" in out["table1_markdown"]


def test_nothing_found_misses_every_cluster(scenes) -> None:
    samples, truths = _truths(scenes)
    n_clusters, n_fruit = _expected_clusters(truths)
    out = evaluate_recognition(_Known(truths, "none"), samples)
    total = out["table1"]["Total"]
    assert (total["tp"], total["fp"], total["fn"]) == (0, 0, n_clusters) and total["recall"] == 0.0
    assert (out["fruit"]["tp"], out["fruit"]["fn"]) == (0, n_fruit)


def test_a_false_fruit_is_one_false_positive_per_scene(scenes) -> None:
    samples, truths = _truths(scenes)
    n_clusters, n_fruit = _expected_clusters(truths)
    out = evaluate_recognition(_Known(truths, "truth+false"), samples)
    total = out["table1"]["Total"]
    assert (total["tp"], total["fp"], total["fn"]) == (n_clusters, len(samples), 0)
    assert total["precision"] == pytest.approx(n_clusters / (n_clusters + len(samples)))
    assert (out["fruit"]["tp"], out["fruit"]["fp"]) == (n_fruit, len(samples))
    assert out["clusters"]["precision"] == pytest.approx(n_clusters / (n_clusters + len(samples)))


def _iou(a: np.ndarray, b: np.ndarray) -> float:
    """IoU of two ``(x1, y1, x2, y2)`` boxes."""
    iw, ih = min(a[2], b[2]) - max(a[0], b[0]), min(a[3], b[3]) - max(a[1], b[1])
    inter = max(iw, 0.0) * max(ih, 0.0)
    return inter / ((a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter)


def test_fruit_too_hidden_to_count_are_not_judged(scenes, tmp_path) -> None:
    """A detection on a fruit too hidden to count is left out, unless it also overlaps a countable
    fruit (IoU >= 0.1): then it is judged like any other. Each scene gets one more hidden fruit,
    clear of every other, whose detection must be left out."""
    root = tmp_path / "scenes"
    shutil.copytree(scenes, root)
    samples, truths = _truths(root)
    judged = 0
    for sample, t in zip(samples, truths, strict=True):
        visible = [np.array(f["box_left"]) for f in t["fruit"] if f["visible_fraction_left"] >= MIN_VISIBLE_FRACTION]
        judged += sum(
            any(_iou(np.array(f["box_left"]), v) >= 0.1 for v in visible)
            for f in t["fruit"]
            if f["visible_fraction_left"] < MIN_VISIBLE_FRACTION
        )
        c = _far_circle(t, *t["image_size"])
        t["fruit"].append(
            {"id": 10_000, "visible_fraction_left": 0.1, "circle_left": [c.x, c.y, c.r], "box_left": list(c.box)}
        )
        write_json(sample.image_path.parent / "truth.json", t)
    out = evaluate_recognition(_Known(truths, "hidden"), samples)
    assert out["fruit"]["tp"] + out["fruit"]["fp"] == judged
    assert out["table1"]["Total"]["fp"] <= judged
