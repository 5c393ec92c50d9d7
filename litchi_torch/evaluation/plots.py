"""Pictures of ``litchi eval --plots``: precision-recall curves per fusion and a bar chart of the ablation.

Small functions of what the evaluation has already computed: each variant's precision-recall curves
(:func:`~.coco_metrics.coco_pr_curve`, from the same evaluation as its AP) and the rows of the
ablation table (:func:`~.ablation.ablation_row`). They draw with matplotlib's Agg renderer on a figure of their own
(no display and no global backend) and write each picture with :func:`~litchi_torch.io.write_image`,
so every PNG carries the package's mark. matplotlib is the optional extra ``[plots]``, imported only
inside these functions: the package imports without it.

A plots folder holds the figures and :data:`MARKER`, tagged :data:`PLOTS_FORMAT`, by which a later
run recognises it (:data:`PLOTS_KIND`) and may replace it whole.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from litchi_torch.errors import InputError
from litchi_torch.evaluation.ablation import VARIANTS, ablation_row
from litchi_torch.io import is_tagged, write_image, write_json
from litchi_torch.outputs import OutputKind

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = [
    "MARKER",
    "PLOTS_FORMAT",
    "PLOTS_KIND",
    "ablation_groups",
    "check_matplotlib",
    "is_plots_folder",
    "plot_ablation",
    "plot_pr_curves",
    "write_plots",
]

PLOTS_FORMAT = "litchi_torch.plots"
#: The file of a plots folder that names its figures (and so tells it apart from a user's folder).
MARKER = "plots.json"
#: Resolution of every figure (px per inch), and their sizes (inches).
DPI = 100
PR_SIZE_IN = (7.0, 5.0)
BARS_SIZE_IN = (10.0, 5.0)
DEPTH_SIZE_IN = (8.0, 5.0)
#: Distance bins of the depth-error figure (m): 0.3-1.5 m by 0.2 m.
DEPTH_BINS_M = np.arange(0.3, 1.51, 0.2)
#: The levels of the box metrics, and what their curves are of.
LEVELS = {"fruit": "fruit labels", "clusters": "cluster boxes, ranked by size"}
_MISSING = "--plots needs matplotlib: pip install 'litchi_torch[plots]'"


def is_plots_folder(path: Path) -> bool:
    """Whether ``path`` is a folder that :func:`write_plots` wrote."""
    return is_tagged(path / MARKER, "format", PLOTS_FORMAT)


PLOTS_KIND = OutputKind("a folder of litchi plots", is_plots_folder, folder=True)


def check_matplotlib() -> None:
    """Raise :class:`~litchi_torch.errors.InputError` (one line, how to install it) when matplotlib
    is missing; a command calls it before its work."""
    _figure(PR_SIZE_IN)


def _figure(size_in: tuple[float, float]) -> Figure:
    """An empty figure of ``size_in`` inches at :data:`DPI`, on an Agg canvas of its own."""
    try:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
    except ImportError:
        raise InputError(_MISSING) from None
    fig = Figure(figsize=size_in, dpi=DPI, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _write(fig: Figure, path: Path) -> None:
    """Render ``fig`` and write it as a marked PNG (RGB, the figure's size in px)."""
    fig.canvas.draw()
    write_image(path, np.ascontiguousarray(np.asarray(fig.canvas.buffer_rgba())[..., :3]))


def _colour(label: str, k: int) -> str:
    """A variant's colour, the same in every picture: by its place in the ablation's variants."""
    labels = [v[0] for v in VARIANTS]
    return f"C{labels.index(label) if label in labels else k}"


def plot_pr_curves(curves: Mapping[str, tuple[np.ndarray, np.ndarray, float]], path: Path, title: str) -> None:
    """One precision-recall curve per variant, its AP in the legend, written to ``path`` (PNG,
    :data:`PR_SIZE_IN` at :data:`DPI`).

    Args:
        curves: per variant ``(recall, precision, ap)``: the curve's points ``(R,)`` each
            (:func:`~.coco_metrics.coco_pr_curve`) and its AP.
    """
    fig = _figure(PR_SIZE_IN)
    ax = fig.add_subplot()
    for k, (label, (recall, precision, ap)) in enumerate(curves.items()):
        # Up to the last recall reached (0 beyond it); each precision holds back to the previous point.
        reached = precision > 0
        ax.plot(
            recall[reached],
            precision[reached],
            drawstyle="steps-pre",
            color=_colour(label, k),
            label=f"{label} (AP {ap:.3f})",
        )
    ax.set(xlim=(0, 1.01), ylim=(0, 1.02), xlabel="recall", ylabel="precision (interpolated)", title=title)
    ax.grid(alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    _write(fig, path)


def ablation_groups(rows: Sequence[Mapping[str, Any]]) -> tuple[list[str], np.ndarray]:
    """What the ablation's bar chart shows, from its table (the same keys in every row).

    Returns:
        ``(groups, f1)``: the group names (each condition of synthetic scenes, cluster F1; then all
        images, cluster F1 and fruit F1, where the data has them) and ``float64 (variants, groups)``.
    """
    first = rows[0]
    conditions = list(first.get("clusters_f1_per_condition", {}))
    totals = [(f"all: {level}", f"{level}_f1") for level in ("clusters", "fruit") if f"{level}_f1" in first]
    f1 = [[r["clusters_f1_per_condition"][c] for c in conditions] + [r[key] for _, key in totals] for r in rows]
    return [*conditions, *(name for name, _ in totals)], np.array(f1, np.float64).reshape(len(rows), -1)


def plot_ablation(rows: Sequence[Mapping[str, Any]], path: Path, title: str) -> None:
    """Grouped bars of the ablation's F1 (:func:`ablation_groups`): one bar per variant in each
    group, its value above it, written to ``path`` (PNG, :data:`BARS_SIZE_IN` at :data:`DPI`)."""
    groups, f1 = ablation_groups(rows)
    fig = _figure(BARS_SIZE_IN)
    ax = fig.add_subplot()
    width = 0.8 / len(rows)
    for k, (row, values) in enumerate(zip(rows, f1)):
        x = np.arange(len(groups)) + (k - (len(rows) - 1) / 2) * width
        bars = ax.bar(x, values, width, color=_colour(row["variant"], k), label=row["variant"])
        ax.bar_label(bars, fmt="%.2f", fontsize=7, rotation=90 if len(groups) > 2 else 0, padding=2)
    ax.set_xticks(np.arange(len(groups)), groups)
    ax.set(ylim=(0, 1.15), ylabel="F1", title=title)
    ax.grid(axis="y", alpha=0.3)
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.08), ncols=min(len(rows), 5), fontsize=8)
    _write(fig, path)


def depth_error_curves(points: Sequence[Mapping[str, Any]]) -> dict[str, np.ndarray]:
    """Per condition, the median and the 25th and 75th percentiles of the absolute depth error in
    each distance bin (:data:`DEPTH_BINS_M`) that holds at least two clusters.

    Args:
        points: ``{"condition", "z_mm", "error_mm"}`` per matched cluster
            (:func:`~.stereo_eval.evaluate_stereo`'s ``depth_points``).

    Returns:
        ``{condition: float64 (4, B)}``: rows bin centre (m), median, p25, p75 (mm); NaN where a
        bin holds fewer than two clusters.
    """
    centres = (DEPTH_BINS_M[:-1] + DEPTH_BINS_M[1:]) / 2
    out = {}
    for cond in sorted({p["condition"] for p in points}):
        z = np.array([p["z_mm"] / 1000 for p in points if p["condition"] == cond])
        err = np.array([p["error_mm"] for p in points if p["condition"] == cond])
        rows = np.full((4, len(centres)), np.nan)
        rows[0] = centres
        for b, (lo, hi) in enumerate(zip(DEPTH_BINS_M[:-1], DEPTH_BINS_M[1:])):
            inside = err[(z >= lo) & (z < hi)]
            if inside.size >= 2:
                rows[1:, b] = np.median(inside), *np.percentile(inside, [25, 75])
        out[cond] = rows
    return out


def plot_depth_error(points: Sequence[Mapping[str, Any]], path: Path, title: str) -> None:
    """Absolute depth error against distance, per condition: each matched cluster as a dot, the
    median per distance bin as a line and the 25-75th percentiles as a band
    (:func:`depth_error_curves`), written to ``path`` (PNG, :data:`DEPTH_SIZE_IN` at :data:`DPI`)."""
    fig = _figure(DEPTH_SIZE_IN)
    ax = fig.add_subplot()
    for k, (cond, rows) in enumerate(depth_error_curves(points).items()):
        colour = f"C{k}"
        mine = [p for p in points if p["condition"] == cond]
        ax.scatter([p["z_mm"] / 1000 for p in mine], [p["error_mm"] for p in mine], s=8, alpha=0.35, color=colour)
        ax.plot(rows[0], rows[1], marker="o", color=colour, label=f"{cond} (median, {len(mine)} clusters)")
        ax.fill_between(rows[0], rows[2], rows[3], color=colour, alpha=0.12)
    ax.set(xlim=(DEPTH_BINS_M[0], DEPTH_BINS_M[-1]), xlabel="distance Z (m)", ylabel="|Z - Z_true| (mm)")
    ax.set(title=title, yscale="symlog", ylim=(0, None))
    ax.grid(alpha=0.3)
    ax.legend(loc="upper left", fontsize=8)
    _write(fig, path)


def write_plots(
    folder: Path,
    variants: Mapping[str, Mapping[str, Any]],
    title: str,
    iou_threshold: float,
    stereo: Mapping[str, Any] | None = None,
) -> list[str]:
    """Write into ``folder`` a precision-recall figure per level the data has (``pr_fruit.png``,
    ``pr_clusters.png``), the ablation's bar chart (``ablation_f1.png``) and :data:`MARKER`.

    Args:
        folder: an existing folder (a command's :func:`~litchi_torch.outputs.replacing_folder`).
        variants: per variant, its evaluation with the precision-recall curves
            (:func:`~.ablation.ablation_results` with ``pr_curves``).
        title: what was evaluated (data and bundle), the start of every figure's title.
        iou_threshold: the IoU the matching needed (``metrics.iou_threshold``), for the titles.
        stereo: Table 2's evaluation (:func:`~.stereo_eval.evaluate_stereo`), for the depth-error
            figure (``depth_error.png``), or None.

    Returns:
        the names of the figures written.
    """
    figures: dict[str, str] = {}
    for level, what in LEVELS.items():
        curves = {
            label: (*res["pr_curves"][level], res[level]["ap"]) for label, res in variants.items() if level in res
        }
        if curves:
            plot_pr_curves(curves, folder / f"pr_{level}.png", f"{title}\n{what}, IoU {iou_threshold:g}")
            figures[f"pr_{level}.png"] = f"interpolated precision-recall per variant of the {what} (mean: AP)"
    if stereo and stereo.get("depth_points"):
        plot_depth_error(
            stereo["depth_points"], folder / "depth_error.png", f"{title}\ndepth error of matched clusters"
        )
        figures["depth_error.png"] = "absolute depth error against distance per condition (median, 25-75%)"
    if variants:
        rows = [ablation_row(label, res) for label, res in variants.items()]
        plot_ablation(rows, folder / "ablation_f1.png", f"{title}\nablation: F1 at IoU {iou_threshold:g}")
        figures["ablation_f1.png"] = "F1 of each variant, per condition (clusters) and over all images"
    write_json(folder / MARKER, {"format": PLOTS_FORMAT, "version": 1, "figures": figures})
    return list(figures)
