"""``litchi composite``: new annotated photographs from cut-out fruit pasted onto on-tree photographs."""

from __future__ import annotations

import argparse

from litchi_torch.commands._arguments import seed, whole
from litchi_torch.errors import InputError


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--data", nargs="+", required=True, help="photographs with fruit outlines, NAME[:SPLIT][@FOLD] or a path"
    )
    parser.add_argument("--out", required=True, help="output folder (created; YOLO-seg images/ + labels/)")
    parser.add_argument("--images", type=whole(1, 100_000), default=100, help="number of images (default 100)")
    parser.add_argument("--seed", type=seed, default=0, help="seed of the set (default 0)")
    parser.add_argument(
        "--size", type=whole(64, 4096), default=512, help="side of the square output images, px (default 512)"
    )
    parser.add_argument(
        "--preview",
        type=whole(0),
        default=None,
        help="images that also get a copy with the truth drawn (default: 8 at most)",
    )
    parser.add_argument("--lenient", action="store_true", help="skip malformed annotations with a warning")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")


def run(args: argparse.Namespace) -> int:
    from litchi_torch.commands.train import load_samples
    from litchi_torch.data.annotations import sample_folders
    from litchi_torch.data.composite import COMPOSITE_KIND, CompositeParams, write_composites
    from litchi_torch.outputs import check_output

    preview = min(8, args.images) if args.preview is None else args.preview
    if not 0 <= preview <= args.images:
        raise InputError(f"--preview must be between 0 and --images ({args.images}), got {preview}")
    samples = load_samples(args.data, args.lenient)
    check_output(args.out, COMPOSITE_KIND, sample_folders(samples))
    params = CompositeParams(size=(args.size, args.size))
    summary = write_composites(
        samples, args.out, args.images, seed=args.seed, params=params, preview=preview, progress=not args.quiet
    )
    p = summary["pieces"]
    print(
        f"wrote {summary['images']} images ({summary['fruit']} fruit) to {summary['out_dir']}, from "
        f"{p['backgrounds']} backgrounds, {p['fruit']} fruit, {p['clusters']} clusters and {p['leaves']} leaves"
    )
    return 0
