"""``litchi calibrate``: calibrate a stereo rig from chessboard pairs and write calib.yaml (section 2.1).

Example::

    litchi calibrate --left 'boards/left*.png' --right 'boards/right*.png' \\
        --pattern 11x8 --square-mm 25 --out calib.yaml
"""

from __future__ import annotations

import argparse
import glob
from pathlib import Path

from litchi_torch.commands._arguments import number, whole
from litchi_torch.config import load_config
from litchi_torch.errors import InputError


def _pattern(text: str) -> tuple[int, int]:
    try:
        cols, rows = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"pattern must be COLSxROWS inner corners, e.g. 11x8, got {text!r}") from None
    if not (2 <= cols <= 100 and 2 <= rows <= 100):
        raise argparse.ArgumentTypeError(f"a board has 2 to 100 inner corners along each side, got {text!r}")
    return cols, rows


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--left", required=True, metavar="GLOB", help="left views (quote the glob); paired by sorted name"
    )
    parser.add_argument("--right", required=True, metavar="GLOB", help="right views, as many as the left ones")
    parser.add_argument(
        "--pattern", type=_pattern, default=None, help="inner corners COLSxROWS (default: config, 11x8)"
    )
    parser.add_argument(
        "--square-mm",
        type=number(0, 1000, low_open=True),
        default=None,
        help="side of a board square in mm (default: config)",
    )
    parser.add_argument(
        "--alpha", type=number(0, 1), default=None, help="rectification scaling 0..1 (default: config, 0)"
    )
    parser.add_argument(
        "--min-views", type=whole(3, 10_000), default=None, help="fewest usable pairs (default: config, 3)"
    )
    parser.add_argument("--config", default=None, help="configuration YAML (default: configs/paper.yaml)")
    parser.add_argument("--out", required=True, help="calibration YAML to write")


def _expand(pattern: str, side: str) -> list[str]:
    files = sorted(glob.glob(pattern))
    if not files:
        raise InputError(f"--{side} '{pattern}' matches no files")
    return files


def run(args: argparse.Namespace) -> int:
    from litchi_torch.outputs import check_output
    from litchi_torch.stereo.calibration import CALIBRATION_KIND
    from litchi_torch.stereo.calibration_fit import calibrate_stereo

    cfg = load_config(args.config).stereo.calibration
    left, right = _expand(args.left, "left"), _expand(args.right, "right")
    if len(left) != len(right):
        raise InputError(
            f"--left matches {len(left)} files but --right matches {len(right)}; give one right per left view"
        )
    # Before the boards are searched, not after; never over a board image or the configuration.
    check_output(args.out, CALIBRATION_KIND, [*left, *right, *([args.config] if args.config else [])])
    calib = calibrate_stereo(
        left,
        right,
        pattern=args.pattern or tuple(cfg.board_pattern),
        square_mm=args.square_mm if args.square_mm is not None else cfg.square_mm,
        alpha=args.alpha if args.alpha is not None else cfg.rectify_alpha,
        min_views=args.min_views if args.min_views is not None else cfg.min_views,
    )
    calib.save(args.out)
    w, h = calib.image_size
    print(
        f"calibrated {len(calib.views_used)} of {len(left)} pairs ({w}x{h}): RMS left {calib.rms_left:.3f}, "
        f"right {calib.rms_right:.3f}, stereo {calib.rms_stereo:.3f} px; f {calib.focal_px:.1f} px, "
        f"baseline {calib.baseline_mm:.2f} mm -> {Path(args.out)}"
    )
    for skip in calib.views_skipped:
        print(f"  skipped {skip['view']}: {skip['reason']}")
    return 0
