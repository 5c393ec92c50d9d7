"""Table 2 (matching, section 3.2) and depth errors on synthetic stereo scenes with exact truth.

For every scene, the whole pipeline runs on the raw pair (:class:`~litchi_torch.runtime.pipeline.StereoLocator`
with the scene's true calibration). A **tested cluster** is a true cluster visible in both views
(members at least :data:`~.recognition_eval.MIN_VISIBLE_FRACTION` visible in each) that recognition
found: a detected cluster box with IoU >= 0.3 to it, paired one-to-one. Its **match is a success**
when the matched right box overlaps the true right box with IoU >= 0.5 (the right cluster was
found); a match whose right box misses the true one (IoU < 0.5) counts as **wrong**: its 3-D
position may be off, which is worse for the arm than no position. Of **all** matched clusters
(also false detections, and clusters partly hidden in a view, which are not tested), the share
that are **right positions** says how far the arm can trust a reported position: each detected
cluster box is paired one-to-one with a true cluster, tested or not (IoU >= 0.3), and its match is
right when its right box overlaps that cluster's true right box with IoU >= 0.5. A match of a
false detection is never right.

A left box that recognition drew around part of a cluster (detection IoU 0.3-0.5) cannot overlap
the true right box at 0.5 even when matched perfectly. So a second rate judges the matcher alone:
a match has the **right disparity** when the true left box, moved by the matched disparity,
overlaps the true right box with IoU >= 0.5 (the tolerance the success rule allows on true boxes).

Three matchers are compared on the same tested clusters:

- ``proposed``: NCC of the detected cluster box along the epipolar rows (section 2.5.2);
- ``cht_baseline``: single-fruit matching of circles in both views (:mod:`~litchi_torch.stereo.baseline_cht`);
- ``truth_boxes``: the NCC matcher on the *true* left cluster boxes, which isolates matching from
  recognition.

Depth error: ``|Z - Z_true|`` of successfully matched clusters (proposed matcher), Z_true being the
mean of the cluster's fruit centres, by distance band.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from litchi_torch.data.annotations import Sample
from litchi_torch.errors import DataError, InputError
from litchi_torch.evaluation.metrics import box_iou, greedy_match
from litchi_torch.evaluation.recognition_eval import MIN_VISIBLE_FRACTION
from litchi_torch.io import read_image, read_json
from litchi_torch.progress import each
from litchi_torch.runtime.pipeline import StereoLocator, load_calibration
from litchi_torch.runtime.recognizer import Recognizer

__all__ = ["DEPTH_BANDS_MM", "evaluate_stereo", "stereo_scenes", "table2_markdown"]

DEPTH_BANDS_MM = ((400.0, 700.0), (700.0, 1000.0), (1000.0, 1500.0))
_DETECTION_IOU = 0.3
_MATCH_IOU = 0.5


def _tested_truth(truth: dict[str, Any]) -> list[dict[str, Any]]:
    fruit = {f["id"]: f for f in truth["fruit"]}
    out = []
    for cl in truth["clusters"]:
        members = [fruit[i] for i in cl["fruit_ids"]]
        if all(min(f["visible_fraction_left"], f["visible_fraction_right"]) >= MIN_VISIBLE_FRACTION for f in members):
            out.append(cl)
    return out


def _shift(box: Sequence[float], d: float) -> list[float]:
    return [box[0] - d, box[1], box[2] - d, box[3]]


def _success(right_box: Sequence[float] | None, truth_right: Sequence[float]) -> bool:
    return right_box is not None and float(box_iou(np.array([right_box]), np.array([truth_right]))[0, 0]) >= _MATCH_IOU


def _right_positions(
    matches: Sequence[Any], det_boxes: np.ndarray, clusters: Sequence[dict[str, Any]], scale: float
) -> int:
    """How many matches put their right box on the true right box of the cluster they detect
    (any true cluster, paired one-to-one at IoU >= 0.3; boxes at the working size)."""
    if not len(det_boxes) or not clusters:
        return 0
    t_left = np.array([cl["box_left"] for cl in clusters]) * scale
    return sum(
        bool(matches[i].matched and _success(matches[i].right_box, np.array(clusters[j]["box_right"]) * scale))
        for i, j in greedy_match(box_iou(det_boxes, t_left), _DETECTION_IOU)
    )


def stereo_scenes(samples: Sequence[Sample]) -> list[Sample]:
    """The synthetic stereo scenes among ``samples``: those with a condition, a ``right.png`` beside
    their left view and their set's ``calibration_true.yaml``.

    Raises:
        InputError: there is none (Table 2 needs exact stereo truth).
        DataError: a scene's set has lost its calibration.
    """
    scenes = [s for s in samples if s.condition is not None and (s.image_path.parent / "right.png").is_file()]
    if not scenes:
        raise InputError(
            "--stereo needs synthetic stereo scenes with exact truth (a folder made by `litchi synth`); "
            "none of the data has any"
        )
    for root in {s.image_path.parent.parent.parent for s in scenes}:
        if not (root / "calibration_true.yaml").is_file():
            raise DataError(
                f"{root} has stereo scenes but no calibration_true.yaml; render the set again with `litchi synth`"
            )
    return scenes


def evaluate_stereo(recognizer: Recognizer, samples: Sequence[Sample], progress: bool = False) -> dict[str, Any]:
    """Table 2 per condition and depth errors by band on the synthetic stereo scenes among
    ``samples`` (:func:`stereo_scenes`, whose errors it raises), with a progress bar if ``progress``."""
    from litchi_torch.stereo.baseline_cht import cluster_disparities, match_circles
    from litchi_torch.stereo.disparity_range import disparity_range_from_depth

    locators: dict[Path, StereoLocator] = {}
    rows: dict[str, dict[str, int]] = defaultdict(lambda: defaultdict(int))
    depth: list[tuple[float, float]] = []
    depth_points: list[dict[str, Any]] = []  # the same, with each one's condition
    totals_ms = []
    for sample in each(stereo_scenes(samples), desc="table 2", unit="pair", enabled=progress):
        folder = sample.image_path.parent
        root = folder.parent.parent
        if root not in locators:
            locators[root] = StereoLocator(recognizer, load_calibration(root / "calibration_true.yaml"))
        loc_er = locators[root]
        truth = read_json(folder / "truth.json")
        left, right = read_image(folder / "left.png"), read_image(folder / "right.png")
        loc = loc_er.locate(left, right, keep_images=True)
        totals_ms.append(loc.timing_ms["total"])
        s = loc.scale
        tested = _tested_truth(truth)
        row = rows[sample.condition]
        row["true_clusters"] += len(tested)
        det_boxes = np.array([cl.box for cl in loc.recognition.clusters]).reshape(-1, 4)
        row["matched"] += sum(m.matched for m in loc.matches)
        row["matched_right"] += _right_positions(loc.matches, det_boxes, truth["clusters"], s)
        if not tested:
            continue
        t_left = np.array([cl["box_left"] for cl in tested]) * s
        pairs = greedy_match(box_iou(det_boxes, t_left), _DETECTION_IOU) if len(det_boxes) else []
        row["tested"] += len(pairs)
        # CHT baseline: circles of both views, single-fruit matching.
        rl, rr = loc.rectified
        right_rec = loc_er.recognizer.recognise(rr)
        work = loc.working_calibration
        sc = loc_er.cfg.stereo.matching
        d_range = disparity_range_from_depth(work.focal_px, work.baseline_mm, sc.min_depth_mm, sc.max_depth_mm)
        fruit_d = match_circles(loc.recognition.fruit, right_rec.fruit, d_range, sc.row_tolerance_px)
        cht_d = cluster_disparities(loc.recognition.clusters, fruit_d)
        for i, j in pairs:
            m, truth_cl = loc.matches[i], tested[j]
            t_right = np.array(truth_cl["box_right"]) * s
            if m.matched and _success(m.right_box, t_right):
                row["proposed"] += 1
                depth.append((truth_cl["centre_mm"][2], abs(m.xyz_mm[2] - truth_cl["centre_mm"][2])))
                depth_points.append({"condition": sample.condition, "z_mm": depth[-1][0], "error_mm": depth[-1][1]})
            elif m.matched:
                row["proposed_wrong"] += 1
            if m.matched and _success(_shift(t_left[j], m.disparity), t_right):
                row["proposed_disparity"] += 1
            if cht_d[i] is not None and _success(_shift(loc.recognition.clusters[i].box, cht_d[i]), t_right):
                row["cht_baseline"] += 1
        # The matcher alone, on the true left boxes and the true circles of their fruit.
        circle = {f["id"]: tuple(v * s for v in f["circle_left"]) for f in truth["fruit"]}
        fruit = [[circle[k] for k in cl["fruit_ids"]] for cl in tested]
        for m, truth_cl in zip(loc_er.match(rl, rr, list(t_left), fruit), tested):
            row["truth_boxes_tested"] += 1
            row["truth_boxes"] += int(m.matched and _success(m.right_box, np.array(truth_cl["box_right"]) * s))
    table = {}
    for cond, r in sorted(rows.items()):
        table[cond] = _rates(r)
    total: dict[str, int] = defaultdict(int)
    for r in rows.values():
        for k, v in r.items():
            total[k] += v
    table["Total"] = _rates(total)
    return {
        "table2": table,
        "depth_error_mm": _depth_bands(depth),
        "depth_points": depth_points,
        "mean_pipeline_ms": float(np.mean(totals_ms)) if totals_ms else None,
    }


def _rates(r: dict[str, int]) -> dict[str, float | int]:
    n, nt = r.get("tested", 0), r.get("truth_boxes_tested", 0)
    return {
        "true_clusters": r.get("true_clusters", 0),
        "tested": n,
        "proposed": r.get("proposed", 0),
        "proposed_rate": r.get("proposed", 0) / n if n else 0.0,
        "proposed_wrong": r.get("proposed_wrong", 0),
        "proposed_wrong_rate": r.get("proposed_wrong", 0) / n if n else 0.0,
        "proposed_disparity": r.get("proposed_disparity", 0),
        "proposed_disparity_rate": r.get("proposed_disparity", 0) / n if n else 0.0,
        "matched": r.get("matched", 0),
        "matched_right": r.get("matched_right", 0),
        "matched_right_rate": r.get("matched_right", 0) / r["matched"] if r.get("matched") else 0.0,
        "cht_baseline": r.get("cht_baseline", 0),
        "cht_baseline_rate": r.get("cht_baseline", 0) / n if n else 0.0,
        "truth_boxes_tested": nt,
        "truth_boxes_rate": r.get("truth_boxes", 0) / nt if nt else 0.0,
    }


def _depth_bands(depth: list[tuple[float, float]]) -> dict[str, dict[str, float | int | None]]:
    out = {}
    arr = np.array(depth).reshape(-1, 2)
    for lo, hi in DEPTH_BANDS_MM:
        err = arr[(arr[:, 0] >= lo) & (arr[:, 0] < hi), 1]
        out[f"{lo:.0f}-{hi:.0f}"] = {
            "n": int(err.size),
            "median": float(np.median(err)) if err.size else None,
            "p95": float(np.percentile(err, 95)) if err.size else None,
            "median_percent_of_distance": float(np.median(err / ((lo + hi) / 2)) * 100) if err.size else None,
        }
    return out


def table2_markdown(result: dict[str, Any]) -> str:
    """Table 2 (matching success per condition) and the depth errors, as Markdown."""
    lines = [
        "| Condition | true clusters | tested | proposed (NCC of cluster boxes) % "
        "| proposed, matched but IoU < 0.5 % | proposed, right disparity % "
        "| matched positions that are right % | CHT single-fruit baseline % | NCC on true boxes % |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for cond, r in result["table2"].items():
        lines.append(
            f"| {cond} | {r['true_clusters']} | {r['tested']} | {100 * r['proposed_rate']:.2f} | "
            f"{100 * r['proposed_wrong_rate']:.2f} | {100 * r['proposed_disparity_rate']:.2f} | "
            f"{100 * r['matched_right_rate']:.2f} | "
            f"{100 * r['cht_baseline_rate']:.2f} | {100 * r['truth_boxes_rate']:.2f} |"
        )
    lines += [
        "",
        "| distance (mm) | clusters | median abs(Z - Z_true) (mm) | 95th percentile (mm) |",
        "|---|---:|---:|---:|",
    ]
    for band, d in result["depth_error_mm"].items():
        med = "-" if d["median"] is None else f"{d['median']:.1f}"
        p95 = "-" if d["p95"] is None else f"{d['p95']:.1f}"
        lines.append(f"| {band} | {d['n']} | {med} | {p95} |")
    return "\n".join(lines)
