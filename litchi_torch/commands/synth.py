"""``litchi synth``: render synthetic stereo orchard scenes (and calibration boards) with exact truth."""

from __future__ import annotations

import argparse

from litchi_torch.commands._arguments import seed, whole
from litchi_torch.config import load_config
from litchi_torch.errors import InputError

SIZES = {"640x480": (640, 480), "1280x960": (1280, 960)}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", required=True, help="output folder (created)")
    parser.add_argument("--scenes", type=whole(1, 100_000), default=6, help="number of stereo scenes (default 6)")
    parser.add_argument("--seed", type=seed, default=0, help="dataset seed (default 0)")
    parser.add_argument(
        "--condition", default=None, help="one of SFP SFN SBP SBN CP CN for every scene (default: cycle through them)"
    )
    parser.add_argument("--size", default="640x480", help="image size: 640x480 (default) or 1280x960")
    parser.add_argument("--boards", action="store_true", help="also render 15 calibration board pairs")
    parser.add_argument("--config", default=None, help="YAML configuration (default configs/paper.yaml)")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")


def run(args: argparse.Namespace) -> int:
    from litchi_torch.data.synthetic import write_dataset
    from litchi_torch.data.synthetic.dataset import DATASET_KIND
    from litchi_torch.data.synthetic.scene import check_condition
    from litchi_torch.outputs import check_output

    if args.condition is not None:
        check_condition(args.condition)
    if args.size not in SIZES:
        raise InputError(f"unsupported --size {args.size!r}: use one of {', '.join(SIZES)}")
    check_output(args.out, DATASET_KIND, [args.config] if args.config else [])
    summary = write_dataset(
        args.out,
        args.scenes,
        seed=args.seed,
        condition=args.condition,
        size=SIZES[args.size],
        boards=args.boards,
        cfg=load_config(args.config),
        progress=not args.quiet,
    )
    cats = summary["clusters"]
    print(
        f"wrote {len(summary['scenes'])} scenes ({summary['fruit']} fruit; clusters A {cats['A']}, "
        f"B {cats['B']}, C {cats['C']}) to {summary['out_dir']}"
    )
    if summary["boards"]:
        print(f"calibration boards: {summary['boards']}")
    print("the folder format: docs/data.md (or help(litchi_torch.data.synthetic.dataset))")
    return 0
