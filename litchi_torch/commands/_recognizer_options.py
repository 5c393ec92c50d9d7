"""The options that choose how a bundle recognises fruit, shared by detect, locate and eval."""

from __future__ import annotations

import argparse
from pathlib import Path

from ..errors import InputError


def add_recognizer_options(parser: argparse.ArgumentParser, circle_method: bool = True) -> None:
    """``--model --fusion --fruit-diameter [--circle-method] --threads``."""
    parser.add_argument("--model", type=Path, required=True, help="the model bundle folder")
    parser.add_argument("--fusion", choices=["or", "vote", "learned"], help="label fusion (default: the bundle's)")
    parser.add_argument("--fruit-diameter", type=float, help="expected fruit diameter at the working size (px)")
    if circle_method:
        parser.add_argument("--circle-method", choices=["distance", "hough", "image"], help="circle detector (default: the bundle's)")
    parser.add_argument("--threads", type=int, default=1, help="onnxruntime threads (default 1)")


def check_threads(args: argparse.Namespace) -> None:
    """``--threads`` must be a positive count."""
    if args.threads < 1:
        raise InputError("--threads must be at least 1")
