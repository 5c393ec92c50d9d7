"""``litchi fit-scorer``: fit a bundle's candidate scorer on images with per-fruit truth."""

from __future__ import annotations

import argparse
import sys

from ._recognizer_options import add_recognizer_options, recognizer_from_args

HELP = "fit the bundle's learned judge of candidate circles on images with per-fruit truth"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_recognizer_options(parser, circle_method=False)
    parser.add_argument("--data", nargs="+", required=True, metavar="DATASET", help="datasets with per-fruit truth, as for `litchi train`")
    parser.add_argument("--threshold", type=float, default=0.2, help="candidates less likely than this are no fruit (default 0.2)")
    parser.add_argument("--l2", type=float, default=1.0, help="L2 penalty of the logistic regression (default 1)")
    parser.add_argument("--lenient", action="store_true", help="skip malformed annotations")
    parser.add_argument("--quiet", action="store_true", help="no progress lines")


def run(args: argparse.Namespace) -> int:
    from ..errors import InputError
    from ..recognition.scoring import write_scorer
    from ..runtime.scorer_fit import fit_bundle_scorer
    from .train import load_samples

    if not 0 <= args.threshold < 1 or not args.l2 > 0:
        raise InputError(f"--threshold must be in [0, 1) and --l2 positive, got {args.threshold}, {args.l2}")
    if args.fusion == "scored":
        raise InputError("--fusion scored uses the scorer this command fits; fit it with --fusion or, vote or learned")
    # Fit on the candidates as the searches give them, not as an earlier scorer would order them.
    args.set = [*args.set, "recognition.candidate_scorer=false"]
    recognizer = recognizer_from_args(args)
    samples = load_samples(args.data, args.lenient)
    progress = None if args.quiet else (lambda m: print(m, file=sys.stderr, flush=True))
    scorer = fit_bundle_scorer(recognizer, samples, args.threshold, args.l2, progress)
    path = write_scorer(args.model, scorer)
    s = scorer.summary
    print(
        f"scorer fitted on {s['candidates']} candidates of {s['images']} images ({s['fruit']} fruit): "
        f"AUC {s['auc']:.3f}, {100 * s['kept_share']:.0f}% kept at {scorer.threshold:g}; wrote {path}"
    )
    return 0
