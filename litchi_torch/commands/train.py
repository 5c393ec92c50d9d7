"""``litchi train``: patches, standardisation, the four classifiers, the fusion -> a model bundle."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from litchi_torch.commands._arguments import seed, whole


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--config", type=Path, help="configuration YAML (default configs/paper.yaml)")
    parser.add_argument(
        "--data",
        nargs="+",
        required=True,
        metavar="DATASET",
        help="datasets: registered names of the shared sets (an unknown name lists them), NAME:SPLIT, "
        "synthetic:DIR, or paths (a synthetic folder, a COCO file, a YOLO or VOC folder); a suffix @K/N keeps "
        "every N-th sample from the K-th, @~K/N the others (cross-validation folds)",
    )
    parser.add_argument("--out", type=Path, required=True, help="the model bundle folder to write")
    parser.add_argument("--seed", type=seed, help="override training.seed")
    parser.add_argument(
        "--finetune-epochs", type=whole(0, 10_000), help="override training.finetune_epochs (end-to-end fine-tuning)"
    )
    parser.add_argument("--save-patches", action="store_true", help="also write the patch set into BUNDLE/patches")
    parser.add_argument("--lenient", action="store_true", help="warn about and skip malformed annotations and images")
    parser.add_argument("--quiet", action="store_true", help="no progress lines")


def load_samples(names: list[str], lenient: bool) -> list:
    """Samples of every ``NAME[:SPLIT][@FOLD]`` / path given on the command line (``@K/N`` or
    ``@~K/N``: :func:`~litchi_torch.data.datasets.select_fold`)."""
    from litchi_torch.data.datasets import DATASETS, load_dataset, select_fold

    samples = []
    for given in names:
        name, at, fold = given.rpartition("@")
        if not at:
            name = given
        base, _, split = name.partition(":")
        if base in DATASETS and split:
            found = load_dataset(base, split, lenient=lenient)
        else:
            found = load_dataset(name, lenient=lenient)
        samples += select_fold(found, fold) if at else found
    return samples


def run(args: argparse.Namespace) -> int:
    from litchi_torch.config import load_config
    from litchi_torch.data.annotations import sample_folders
    from litchi_torch.training.classifiers import train_model
    from litchi_torch.training.model import check_bundle_out, save_bundle

    overrides: dict = {"training": {}}
    if args.seed is not None:
        overrides["training"]["seed"] = args.seed
    if args.finetune_epochs is not None:
        overrides["training"]["finetune_epochs"] = args.finetune_epochs
    cfg = load_config(args.config, overrides)
    samples = load_samples(args.data, args.lenient)
    # Before the training: only a bundle (or nothing) is replaced, and never one of the inputs.
    check_bundle_out(args.out, [*sample_folders(samples), *([args.config] if args.config else [])])
    result = train_model(samples, cfg, progress=not args.quiet, lenient=args.lenient, data_names=args.data)
    save_bundle(result.net, args.out, result.report)
    if args.save_patches:
        result.patches.save(args.out / "patches")
    if not args.quiet:
        print(_summary(result.report))
        print(f"model bundle written to {args.out}")
    return 0


def _summary(report: dict) -> str:
    rows = report.get("heldout_patches", {})
    lines = ["held-out patches:", "| model | accuracy | precision | recall | F1 |", "|---|---|---|---|---|"]
    lines += [
        f"| {k} | {v['accuracy']:.3f} | {v['precision']:.3f} | {v['recall']:.3f} | {v['f1']:.3f} |"
        for k, v in rows.items()
    ]
    for key in ("heldout_tiles_patch_training", "heldout_tiles_finetuned"):
        if key in report:
            lines.append(
                f"{key}: " + json.dumps({k: round(v["f1"], 3) for k, v in report[key].items()}) + " (pixel F1)"
            )
    return "\n".join(lines)
