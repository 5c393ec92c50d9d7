"""``litchi eval``: the paper's Table 1 (and, with ``--stereo``, Table 2) on datasets."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from litchi_torch.commands._recognizer_options import add_recognizer_options, recognizer_from_args


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_recognizer_options(parser)
    parser.add_argument("--data", nargs="+", required=True, metavar="DATASET", help="datasets, as for `litchi train`")
    parser.add_argument(
        "--stereo", action="store_true", help="also Table 2: matching and depth on synthetic stereo scenes"
    )
    parser.add_argument(
        "--patches", action="store_true", help="also patch-level accuracy per classifier on patches of the data"
    )
    parser.add_argument(
        "--ablation", action="store_true", help="also each classifier alone against OR, vote and learned fusion"
    )
    parser.add_argument("--out", type=Path, help="write the tables as JSON here")
    parser.add_argument(
        "--plots",
        type=Path,
        metavar="DIR",
        help="also draw precision-recall curves per fusion and the ablation's F1 (turns --ablation on) as "
        "PNG files in this folder; needs the extra [plots]",
    )
    parser.add_argument("--lenient", action="store_true", help="skip malformed annotations")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")


def _fmt(m: dict) -> str:
    coco_ap = m["coco"]["ap50_95"]  # None without true boxes
    return (
        f"P {m['precision']:.3f}  R {m['recall']:.3f}  F1 {m['f1']:.3f}  AP50 {m['ap']:.3f}  "
        f"AP@[.5:.95] {'n/a' if coco_ap is None else f'{coco_ap:.3f}'}  "
        f"(TP {m['tp']}, FP {m['fp']}, FN {m['fn']})"
    )


def _judge(recognizer: Any) -> dict[str, Any] | None:
    """The bundle's judge of candidates in use, for the record: kind, threshold, where its
    candidates are searched (with a CNN judge's centre map, if any, and its small-fruit pass), what
    it was fitted on."""
    from litchi_torch.recognition.judge.cnn import CnnJudge

    judge = recognizer.judge
    if judge is None:
        return None
    return {
        "kind": "cnn" if isinstance(judge, CnnJudge) else "logistic",
        "threshold": judge.threshold,
        "region_threshold": judge.region_threshold,
        "radius_min_px": judge.radius_min_px,
        "grid_stride_px": recognizer.search.grid_stride_px,
        "summary": judge.summary,
        **({"centre_map": judge.centre_map.to_dict()} if getattr(judge, "centre_map", None) else {}),
        "small_fruit_pass": recognizer.cfg.recognition.judge.small_fruit_pass,  # the judge's, or as --set
    }


def _check_plots(args: argparse.Namespace, inputs: list[Path]) -> None:
    """Refuse, before the evaluation, a ``--plots`` folder that cannot be written or would replace
    what is not an earlier one, or that would hold the ``--out`` file; and a missing matplotlib."""
    from litchi_torch.errors import InputError
    from litchi_torch.evaluation.plots import PLOTS_KIND, check_matplotlib
    from litchi_torch.outputs import check_output

    plots = args.plots.resolve()
    if args.out and (args.out.resolve() == plots or plots in args.out.resolve().parents):
        raise InputError(f"--out {args.out} lies in the --plots folder {args.plots}; write it elsewhere")
    check_output(args.plots, PLOTS_KIND, inputs)
    check_matplotlib()


def run(args: argparse.Namespace) -> int:
    from litchi_torch.commands.train import load_samples
    from litchi_torch.data.annotations import sample_folders
    from litchi_torch.evaluation.recognition_eval import evaluate_recognition
    from litchi_torch.io import write_json
    from litchi_torch.outputs import check_output
    from litchi_torch.runtime.results import RESULTS_KIND, document

    recognizer = recognizer_from_args(args)
    samples = load_samples(args.data, args.lenient)
    inputs = [*sample_folders(samples), args.model]
    if args.out:
        check_output(args.out, RESULTS_KIND, inputs)
    if args.plots:
        _check_plots(args, inputs)
    # What the extra tables need is checked before Table 1's run, not after it.
    if args.stereo:
        from litchi_torch.evaluation.stereo_eval import stereo_scenes

        stereo_scenes(samples)
    if args.patches:
        from litchi_torch.training.model import load_model

        net, _ = load_model(args.model)
    progress = not args.quiet
    judge = _judge(recognizer)
    result = document(
        "eval", data=args.data, judge=judge, recognition=evaluate_recognition(recognizer, samples, progress)
    )
    rec = result["recognition"]
    if judge is None:
        print("judge of candidates: none\n")
    else:
        networks = judge["summary"].get("networks", 1)
        print(
            f"judge of candidates: {judge['kind']}{f' of {networks} networks' if networks > 1 else ''} "
            f"(threshold {judge['threshold']:g}, candidates from {judge['radius_min_px']:g} px "
            f"where the maps exceed {judge['region_threshold']:g}"
            + (f", a grid every {judge['grid_stride_px']:g} px" if judge.get("grid_stride_px") else "")
            + (f", a centre map's peaks from {judge['centre_map']['threshold']:g}" if judge.get("centre_map") else "")
            + (
                f" (and at {judge['centre_map']['fine_scale']:g}x)"
                if judge.get("centre_map", {}).get("fine_scale")
                else ""
            )
            + (
                f", a small-fruit pass at {judge['small_fruit_pass']:g} of the fruit size"
                if judge.get("small_fruit_pass")
                else ""
            )
            + f", fitted on {judge['summary'].get('images', '?')} images"
            + (
                f" and on them enlarged for fruit {judge['summary']['enlarged_views']:g} of the size"
                if judge["summary"].get("enlarged_views")
                else ""
            )
            + ")\n"
        )
    if "table1_markdown" in rec:
        print("Table 1 (recognition, in clusters):\n")
        print(rec["table1_markdown"])
    if "clusters" in rec:
        print(f"\nclusters at IoU 0.5: {_fmt(rec['clusters'])}")
        for cond, m in rec.get("clusters_per_condition", {}).items():
            print(f"  {cond}: {_fmt(m)}")
    if "fruit" in rec:
        print(f"fruit at IoU 0.5:    {_fmt(rec['fruit'])}")
    print("mean time per image: " + ", ".join(f"{k} {v:.1f} ms" for k, v in rec["mean_ms"].items()))
    if args.stereo:
        from litchi_torch.evaluation.stereo_eval import evaluate_stereo, table2_markdown

        result["stereo"] = evaluate_stereo(recognizer, samples, progress)
        print("\nTable 2 (matching):\n")
        print(table2_markdown(result["stereo"]))
    if args.ablation or args.plots:  # the plots show every variant: their curves come with the ablation
        from litchi_torch.evaluation.ablation import ablation_markdown, ablation_results, ablation_row

        variants = dict(ablation_results(recognizer, samples, pr_curves=bool(args.plots)))
        result["ablation"] = [ablation_row(label, res) for label, res in variants.items()]
        print("\nablation:\n" + ablation_markdown(result["ablation"]))
    if args.patches:
        from litchi_torch.data.patches import build_patches
        from litchi_torch.training.classifiers import evaluate_patch_set

        patches = build_patches(samples, net.cfg, net.cfg.training.seed, lenient=args.lenient)
        result["patches"] = {"counts": patches.counts, "scores": evaluate_patch_set(net, patches)}
        print(f"\npatches ({patches.counts}):\n| model | accuracy | precision | recall | F1 |\n|---|---|---|---|---|")
        for name, m in result["patches"]["scores"].items():
            print(f"| {name} | {m['accuracy']:.3f} | {m['precision']:.3f} | {m['recall']:.3f} | {m['f1']:.3f} |")
    if args.out:
        write_json(args.out, result)
    if args.plots:
        _write_plots(args, inputs, variants, recognizer.cfg.metrics.iou_threshold, result.get("stereo"))
    return 0


def _write_plots(
    args: argparse.Namespace, inputs: list[Path], variants: dict[str, dict], iou: float, stereo: dict | None
) -> None:
    """The figures of ``--plots``, built beside the folder and moved into its place whole."""
    from litchi_torch.evaluation.plots import PLOTS_KIND, write_plots
    from litchi_torch.outputs import replacing_folder

    title = f"{' '.join(args.data)}, model {Path(args.model).name}"
    with replacing_folder(args.plots, PLOTS_KIND, inputs) as tmp:
        names = write_plots(tmp, variants, title, iou, stereo)
    print(f"\nplots in {args.plots}: {', '.join(names)}")
