"""Ablation: each classifier alone against the paper's OR of the four, majority vote, the learned
fusion and (for a bundle that has them) the judge of candidates alone and the fruit detector alone, on
one dataset and one bundle (section 2.4.3's question: does combining classifiers help?).

The illumination-normalisation ablation (``features.illumination_norm``) is a setting of training, not
of recognition: it needs one bundle trained with each setting, and this run once per bundle.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from typing import Any

from litchi_torch.data.annotations import Sample
from litchi_torch.evaluation.recognition_eval import evaluate_recognition
from litchi_torch.runtime.recognizer import Recognizer

__all__ = ["VARIANTS", "ablation_results", "ablation_row", "run_ablation", "ablation_markdown"]

#: (label, fusion, classifiers) of each variant.
VARIANTS: tuple[tuple[str, str, tuple[str, ...] | None], ...] = (
    ("bayes alone", "or", ("bayes",)),
    ("knn alone", "or", ("knn",)),
    ("bp alone", "or", ("bp",)),
    ("svm alone", "or", ("svm",)),
    ("OR of four (paper)", "or", None),
    ("vote (2 of 4)", "vote", None),
    ("learned fusion", "learned", None),
    ("judge alone", "judge", None),
    ("detector alone", "detector", None),
)


def ablation_results(
    base: Recognizer, samples: Sequence[Sample], pr_curves: bool = False
) -> Iterator[tuple[str, dict[str, Any]]]:
    """Each variant of ``base`` (its bundle, threads, configuration and overrides; fusion and
    classifiers as the variant says) that the bundle can run: its label and
    :func:`~.recognition_eval.evaluate_recognition`'s result on ``samples`` (with ``pr_curves``, the
    precision-recall curves too)."""
    ic = base.cfg.image
    diameter = "auto" if ic.estimate_fruit_diameter else ic.fruit_diameter_px
    aspect = "auto" if ic.estimate_fruit_aspect else ic.fruit_aspect
    for label, fusion, classifiers in VARIANTS:
        if (fusion == "judge" and base.judge is None) or (fusion == "detector" and base.detector is None):
            continue  # a bundle without a judge or a detector has no such variant
        rec = Recognizer(
            base.bundle,
            base.threads,
            fusion,
            diameter,
            base.cfg.recognition.circle_method,
            classifiers=list(classifiers) if classifiers else None,
            overrides=base.overrides,
            fruit_aspect=aspect,
        )
        yield label, evaluate_recognition(rec, samples, pr_curves=pr_curves)


def ablation_row(label: str, res: dict[str, Any]) -> dict[str, Any]:
    """One variant's row of the ablation table: Table 1 totals, cluster and fruit box F1, time per
    image (ms), and on synthetic scenes the cluster F1 of each condition."""
    row: dict[str, Any] = {"variant": label, "ms_per_image": sum(res["mean_ms"].values())}
    if "table1" in res:
        total = res["table1"]["Total"]
        row["table1_precision"], row["table1_recall"], row["table1_f1"] = (
            total["precision"],
            total["recall"],
            total["f1"],
        )
    for level in ("clusters", "fruit"):
        if level in res:
            row[f"{level}_f1"] = res[level]["f1"]
    if "clusters_per_condition" in res:  # in Table 1's order of the conditions
        per = res["clusters_per_condition"]
        row["clusters_f1_per_condition"] = {c: per[c]["f1"] for c in res["table1"] if c in per}
    return row


def run_ablation(base: Recognizer, samples: Sequence[Sample]) -> list[dict[str, Any]]:
    """The ablation table: one :func:`ablation_row` per variant (:func:`ablation_results`)."""
    return [ablation_row(label, res) for label, res in ablation_results(base, samples)]


def ablation_markdown(rows: list[dict[str, Any]]) -> str:
    keys = [k for k, v in rows[0].items() if isinstance(v, float | int)]  # per condition: the bar chart's
    lines = ["| variant | " + " | ".join(keys) + " |", "|---|" + "---:|" * len(keys)]
    for r in rows:
        lines.append(
            f"| {r['variant']} | "
            + " | ".join(f"{r[k]:.3f}" if k != "ms_per_image" else f"{r[k]:.1f}" for k in keys)
            + " |"
        )
    return "\n".join(lines)
