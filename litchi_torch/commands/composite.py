"""``litchi composite``: new annotated photographs from cut-out fruit pasted onto on-tree photographs."""

from __future__ import annotations

import argparse

from litchi_torch.errors import InputError


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--data", nargs="+", required=True, help="photographs with fruit outlines, NAME[:SPLIT][@FOLD] or a path"
    )
    parser.add_argument("--out", required=True, help="output folder (created; YOLO-seg images/ + labels/)")
    parser.add_argument("--images", type=int, default=100, help="number of images (default 100)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the set (default 0)")
    parser.add_argument("--size", type=int, default=512, help="side of the square output images, px (default 512)")
    parser.add_argument(
        "--preview",
        type=int,
        default=None,
        help="images that also get a copy with the truth drawn (default: 8 at most)",
    )
    parser.add_argument("--lenient", action="store_true", help="skip malformed annotations with a warning")


def run(args: argparse.Namespace) -> int:
    from litchi_torch.commands.train import load_samples
    from litchi_torch.data.composite import CompositeParams, is_composite_dir, write_composites
    from litchi_torch.io import check_replaceable

    if not 1 <= args.images <= 100_000:
        raise InputError(f"--images must be between 1 and 100000, got {args.images}")
    if not 64 <= args.size <= 4096:
        raise InputError(f"--size must be between 64 and 4096 px, got {args.size}")
    preview = min(8, args.images) if args.preview is None else args.preview
    if not 0 <= preview <= args.images:
        raise InputError(f"--preview must be between 0 and --images ({args.images}), got {preview}")
    check_replaceable(args.out, is_composite_dir, "a composited set")
    samples = load_samples(args.data, args.lenient)
    params = CompositeParams(size=(args.size, args.size))
    summary = write_composites(samples, args.out, args.images, seed=args.seed, params=params, preview=preview)
    p = summary["pieces"]
    print(
        f"wrote {summary['images']} images ({summary['fruit']} fruit) to {summary['out_dir']}, from "
        f"{p['backgrounds']} backgrounds, {p['fruit']} fruit, {p['clusters']} clusters and {p['leaves']} leaves"
    )
    return 0
