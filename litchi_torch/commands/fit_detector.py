"""``litchi fit-detector``: fit a bundle's fruit detector (pretrained EfficientNet-Lite0 features,
feature pyramids and centre-and-size heads whose outputs are averaged) on images with per-fruit truth.

The backbone stays frozen, so its maps of each training image are computed once; the images are
the photographs, mosaics of them at half scale and composites cut from them. ``--held-out`` images
choose the threshold; a bundle with a detector recognises with it by default (``--fusion auto``).
"""

from __future__ import annotations

import argparse
import importlib.util
import os
from pathlib import Path

from litchi_torch.commands._arguments import number, seed, thread_count, whole
from litchi_torch.commands.train import load_samples
from litchi_torch.errors import InputError
from litchi_torch.feature_maps import FEATURE_NAMES
from litchi_torch.recognition.detector import DEFAULT_THRESHOLD, MULTIPLE
from litchi_torch.runtime.bundle import read_manifest


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--model", type=Path, required=True, help="the model bundle folder; the detector replaces its previous one"
    )
    parser.add_argument(
        "--data",
        nargs="+",
        required=True,
        metavar="DATASET",
        help="datasets with per-fruit truth to fit on, as for `litchi train` (NAME[:SPLIT][@~K/N] or a folder)",
    )
    parser.add_argument(
        "--held-out",
        nargs="*",
        default=[],
        metavar="DATASET",
        help="datasets with per-fruit truth, not fitted on, that choose the threshold "
        f"(for example NAME:train@K/N; none: {DEFAULT_THRESHOLD:g})",
    )
    parser.add_argument(
        "--epochs", type=whole(1, 10_000), default=40, help="passes over the training images (default 40)"
    )
    parser.add_argument(
        "--heads",
        type=whole(1, 8),
        default=2,
        help="heads fitted in turn on the same backbone maps, each from its own initial weights and "
        "batch order, their outputs averaged (default 2)",
    )
    parser.add_argument(
        "--mosaics",
        type=number(0, 10),
        default=1.0,
        help="mosaics of four photographs at half scale, per photograph (default 1; 0 = none)",
    )
    parser.add_argument(
        "--composites", type=number(0, 20), default=4.0, help="composited images per photograph (default 4; 0 = none)"
    )
    parser.add_argument(
        "--relit",
        action="store_true",
        help="re-light and re-shoot every training image once (exposure, tone, colour, blur, noise, JPEG)",
    )
    parser.add_argument("--size", type=int, default=512, help="side of the square training images (px, default 512)")
    parser.add_argument("--seed", type=seed, default=0, help="seed of the images, weights and batches (default 0)")
    parser.add_argument(
        "--threads",
        type=thread_count,
        default=min(2, os.cpu_count() or 1),
        help="torch and onnxruntime threads (default 2, or 1 on one core)",
    )
    parser.add_argument("--lenient", action="store_true", help="skip malformed annotations")
    parser.add_argument("--quiet", action="store_true", help="no progress bars")


def _with_fruit(samples: list, names: list[str], role: str) -> list:
    """The samples whose fruit are localised (boxes or outlines; an image of none counts).

    Raises:
        InputError: some are not (cluster boxes only): a detector of single fruit cannot learn
            from them, nor be judged on them.
    """
    bare = [s for s in samples if s.boxes_of_fruit is None]
    if bare:
        raise InputError(
            f"{' '.join(names)}: {len(bare)} of {len(samples)} images have no per-fruit truth "
            f"(e.g. {bare[0].image_path}); {role} needs fruit boxes or outlines"
        )
    return samples


def run(args: argparse.Namespace) -> int:
    if args.size % MULTIPLE or not 2 * MULTIPLE <= args.size <= 2048:
        raise InputError(f"--size must be a multiple of {MULTIPLE} in [{2 * MULTIPLE}, 2048], got {args.size}")
    manifest = read_manifest(args.model, FEATURE_NAMES)  # refuses a folder that is not a bundle first
    samples = _with_fruit(load_samples(args.data, args.lenient), args.data, "fitting the detector")
    held_out = (
        _with_fruit(load_samples(args.held_out, args.lenient), args.held_out, "--held-out") if args.held_out else []
    )
    shared = {Path(s.image_path).resolve() for s in samples} & {Path(s.image_path).resolve() for s in held_out}
    if shared:
        raise InputError(
            f"--held-out shares {len(shared)} images with --data (e.g. {min(shared)}); held-out images must not be "
            "fitted on: split a set with @K/N and @~K/N"
        )
    if not any(len(s.boxes_of_fruit) for s in samples):
        raise InputError(f"{' '.join(args.data)}: no fruit to fit the detector on")
    if importlib.util.find_spec("torch") is None:
        raise InputError("fitting the detector needs torch, which is not installed: install the [train] extra")

    import torch

    from litchi_torch.training.detector.bundle import DetectorRecipe, fit_bundle_detector
    from litchi_torch.training.detector.data import TrainingImages

    torch.set_num_threads(args.threads)
    recipe = DetectorRecipe(
        TrainingImages(args.size, args.mosaics, args.composites, args.relit),
        args.epochs,
        heads=args.heads,
        seed=args.seed,
    )
    path, s = fit_bundle_detector(
        args.model, samples, held_out, manifest.config, recipe, [*args.data], progress=not args.quiet
    )
    chosen = f"; threshold {s['threshold']:g} chosen on {s['held_out_images']} held-out images" if held_out else ""
    print(
        f"detector fitted on {s['training_images']} images ({s['images']} photographs, {s['fruit']} fruit) "
        f"in {s['seconds']:.0f} s{chosen}; wrote {path}"
    )
    return 0
