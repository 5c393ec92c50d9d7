"""``litchi fit-judge``: fit a bundle's judge of candidate circles on images with per-fruit truth.

The judge learns the candidates that the recogniser finds with the options given here, and records
where they were searched, so that at inference it judges candidates of the same kind.
"""

from __future__ import annotations

import argparse
import importlib.util
import sys
from pathlib import Path

from litchi_torch.commands._arguments import number, seed, whole
from litchi_torch.commands._recognizer_options import add_recognizer_options, recognizer_from_args
from litchi_torch.recognition.judge.centres import FINE_SCALE, MAX_FINE_SCALE, fine_scale_ok

#: Default probability thresholds per kind.
THRESHOLDS = {"cnn": 0.5, "logistic": 0.2}
#: Where the judge's candidates are searched by default: below the masks' threshold (0.5), so that
#: it also sees fruit the classifiers see only faintly.
REGION_THRESHOLD = 0.3
#: Its candidates' smallest radius by default (px at a 40 px fruit): below the 9 px that suits the
#: searches without a judge, since the judge drops the false small circles.
RADIUS_MIN = 6.0
#: A CNN judge also learns from every image enlarged so that a fruit this share of the expected
#: diameter is the window across: a scale augmentation that costs nothing at inference.
ENLARGED_VIEWS = 0.6
#: A CNN judge's crops get random colours and sharpness while fitting by default, for photographs
#: taken under other light or with another camera than the ones it is fitted on.
AUGMENT = True
#: A CNN judge learns 0 / 1 labels by default (``--soft-labels``: IoU-aware ones).
SOFT_LABELS = False


def add_arguments(parser: argparse.ArgumentParser) -> None:
    fitted = parser.add_argument_group("what is fitted")
    fitted.add_argument(
        "--model", type=Path, required=True, help="the model bundle folder; the judge replaces its previous one"
    )
    fitted.add_argument(
        "--data",
        nargs="+",
        required=True,
        metavar="DATASET",
        help="datasets with per-fruit truth (fruit boxes, outlines or synthetic scenes), as for `litchi train`",
    )
    fitted.add_argument(
        "--kind",
        choices=("cnn", "logistic"),
        default="cnn",
        help="cnn (default; fitting needs torch): a small CNN that judges a crop around each candidate and moves "
        "it onto its fruit; logistic: a logistic regression over 14 numbers per candidate",
    )
    fitted.add_argument(
        "--threshold",
        type=float,
        metavar="P",
        help="candidates less likely than this are no fruit (default 0.5 for cnn, 0.2 for logistic)",
    )
    fitted.add_argument("--lenient", action="store_true", help="skip malformed annotations")
    fitted.add_argument("--quiet", action="store_true", help="no progress lines")

    seen = parser.add_argument_group(
        "the candidates it sees",
        "found on every image as the recogniser finds them at inference; the search is recorded with the judge",
    )
    add_recognizer_options(seen, circle_method=False, model=False)
    seen.add_argument(
        "--region-threshold",
        type=float,
        default=REGION_THRESHOLD,
        metavar="T",
        help="search them where the union of the classifiers' maps exceeds T, now and at inference "
        f"(default {REGION_THRESHOLD:g}; the masks' own threshold is 0.5)",
    )
    seen.add_argument(
        "--radius-min",
        type=number(0, 1000),
        default=RADIUS_MIN,
        metavar="PX",
        help=f"their smallest radius (px at a 40 px fruit), now and at inference (default {RADIUS_MIN:g})",
    )

    logistic = parser.add_argument_group("the logistic judge")
    logistic.add_argument("--l2", type=float, default=1.0, help="L2 penalty of the regression (default 1)")

    cnn = parser.add_argument_group("the CNN judge")
    cnn.add_argument(
        "--grid-stride",
        type=number(0, 1000),
        default=0.0,
        metavar="PX",
        help="also judge circles of the expected size on a grid of this stride (px at a 40 px fruit): while "
        "fitting wherever the maps exceed 0.1, at inference where the candidates are searched (default 0: none)",
    )
    cnn.add_argument(
        "--centre-map",
        action=argparse.BooleanOptionalAction,
        help="first fit a map of fruit centres on the same images, whose peaks are judged too, now and at "
        "inference (default); --no-centre-map: the searches' circles only",
    )
    cnn.add_argument(
        "--fine-scale",
        type=float,
        default=FINE_SCALE,
        metavar="S",
        help="the centre map also looks at the working image enlarged S times, for fruit smaller than expected, "
        f"now and at inference (default {FINE_SCALE:g}; 0: not)",
    )
    cnn.add_argument(
        "--small-fruit-pass",
        type=float,
        default=0.0,
        metavar="SHARE",
        help="also fit on each image enlarged so that a fruit SHARE of the expected diameter is the window "
        "across, and judge that pass at inference too (recognition.judge.small_fruit_pass; default 0: none); "
        "the enlarged views are then at SHARE",
    )
    cnn.add_argument(
        "--enlarged-views",
        type=float,
        metavar="SHARE",
        help="also fit on each image enlarged so that a fruit SHARE of the expected diameter is the window across, "
        "without that pass at inference: a scale augmentation at about three times the fit's time and memory "
        f"(default {ENLARGED_VIEWS:g}, or --small-fruit-pass's share; 0: none, a faster fit)",
    )
    cnn.add_argument(
        "--soft-labels",
        action=argparse.BooleanOptionalAction,
        help="teach each crop a fruit target that rises from 0 at IoU 0.35 with its best fruit to 1 at 0.65, in "
        f"place of 0 / 1 at IoU 0.5 (default {'on' if SOFT_LABELS else 'off'})",
    )
    cnn.add_argument("--epochs", type=whole(1, 10_000), default=40, help="passes over the crops (default 40)")
    cnn.add_argument("--seed", type=seed, default=0, help="seed of the weights, batches and second looks (default 0)")
    cnn.add_argument(
        "--networks",
        type=whole(1, 16),
        default=1,
        metavar="N",
        help="fit N networks on the same crops, from seeds SEED, SEED+1, ..., that judge by the mean of their "
        "outputs, at N times the judge's time in the fit and at inference (default 1)",
    )
    cnn.add_argument(
        "--augment",
        action=argparse.BooleanOptionalAction,
        help="vary the crops' colours and sharpness while fitting, beside the flips (default); --no-augment: the "
        "flips only",
    )


def _cnn_only(args: argparse.Namespace) -> None:
    """Refuse the CNN judge's options with ``--kind logistic``, each in one line.

    Raises:
        InputError: names the first such option given.
    """
    from litchi_torch.errors import InputError

    given = {
        "--networks": args.networks > 1,
        "--centre-map": args.centre_map,
        "--augment": args.augment,
        "--small-fruit-pass": args.small_fruit_pass,
        "--enlarged-views": args.enlarged_views,
        "--grid-stride": args.grid_stride,
        "--soft-labels": args.soft_labels,
    }
    for option, value in given.items():
        if value:
            raise InputError(f"{option} is an option of the CNN judge, not of the logistic one: use --kind cnn")


def run(args: argparse.Namespace) -> int:
    from litchi_torch.commands.train import load_samples
    from litchi_torch.errors import InputError
    from litchi_torch.recognition.judge.cnn import GRID_FIT_THRESHOLD, MAX_SMALL_FRUIT_PASS
    from litchi_torch.recognition.judge.files import write_judge
    from litchi_torch.runtime.candidates import CandidateSearch
    from litchi_torch.training.judge.fit import fit_bundle_cnn_judge, fit_bundle_logistic_judge

    threshold = THRESHOLDS[args.kind] if args.threshold is None else args.threshold
    if (
        not 0 <= threshold < 1
        or not 0 <= args.region_threshold < 1
        or not args.l2 > 0
        or args.epochs < 1
        or args.networks < 1
    ):
        raise InputError(
            "--threshold and --region-threshold must be in [0, 1), --l2 positive, --epochs and --networks at least "
            f"1, got {threshold}, {args.region_threshold}, {args.l2}, {args.epochs}, {args.networks}"
        )
    cnn = args.kind == "cnn"
    if not cnn:
        _cnn_only(args)
    if not fine_scale_ok(args.fine_scale):
        raise InputError(
            f"--fine-scale must be 0 (no fine pass) or in (1, {MAX_FINE_SCALE:g}], got {args.fine_scale:g}"
        )
    if not 0 <= args.small_fruit_pass <= MAX_SMALL_FRUIT_PASS:
        raise InputError(
            "--small-fruit-pass must be 0 (none) or a share of the fruit size up to "
            f"{MAX_SMALL_FRUIT_PASS:g}, got {args.small_fruit_pass:g}"
        )
    # The judge must have seen what it judges: its enlarged views are the pass's by default.
    enlarged = (args.small_fruit_pass or ENLARGED_VIEWS) if args.enlarged_views is None else args.enlarged_views
    if args.small_fruit_pass and enlarged != args.small_fruit_pass:
        raise InputError(
            f"--small-fruit-pass {args.small_fruit_pass:g} fits the judge on the views it judges; "
            "leave out --enlarged-views or give the same share"
        )
    if not 0 <= enlarged <= MAX_SMALL_FRUIT_PASS:
        raise InputError(
            f"--enlarged-views must be 0 (none) or a share of the fruit size up to {MAX_SMALL_FRUIT_PASS:g}, "
            f"got {enlarged:g}"
        )
    if args.fusion == "judge":
        raise InputError("--fusion judge uses the judge this command fits; fit it with --fusion or, vote or learned")
    if cnn and importlib.util.find_spec("torch") is None:
        raise InputError(
            "--kind cnn fits a network with torch, which is not installed: install the [train] extra, "
            "or use --kind logistic"
        )
    # Fit on the candidates as the searches give them, not as an earlier judge would order them.
    args.set = [*args.set, "recognition.judge.enabled=false"]
    recognizer = recognizer_from_args(args).with_search(
        CandidateSearch(args.region_threshold, args.radius_min, args.grid_stride, GRID_FIT_THRESHOLD)
    )
    samples = load_samples(args.data, args.lenient)
    progress = None if args.quiet else (lambda m: print(m, file=sys.stderr, flush=True))
    if not cnn:
        judge = fit_bundle_logistic_judge(recognizer, samples, threshold, args.l2, progress)
        path = write_judge(args.model, judge)
        s = judge.summary
        print(
            f"logistic judge fitted on {s['candidates']} candidates of {s['images']} images ({s['fruit']} fruit): "
            f"AUC {s['auc']:.3f}, {100 * s['kept_share']:.0f}% kept at {judge.threshold:g}; wrote {path}"
        )
        return 0
    centre_map = args.centre_map is not False  # a CNN judge has its centre map unless told not to
    fine_scale = args.fine_scale if centre_map else 0.0
    fitted = fit_bundle_cnn_judge(
        recognizer,
        samples,
        args.epochs,
        args.seed,
        progress,
        augment=AUGMENT if args.augment is None else args.augment,
        centre_map=centre_map,
        fine_scale=fine_scale,
        networks=args.networks,
        enlarged_views=enlarged,
        soft=SOFT_LABELS if args.soft_labels is None else args.soft_labels,
    )
    s = fitted.summary
    path = write_judge(
        args.model,
        fitted.model,
        threshold,
        s,
        **recognizer.search.judge_record(),
        grid_stride_px=recognizer.search.grid_stride_px,
        centre_map=fitted.centre_map,
        fine_scale=fine_scale,
        small_fruit_pass=args.small_fruit_pass,
    )
    networks = f" of {args.networks} networks" if args.networks > 1 else ""
    print(
        f"CNN judge{networks} fitted on {s['crops']} crops ({s['candidates']} candidates of {s['images']} images, "
        f"{s['fruit']} fruit): AUC {s['auc']:.3f} on its candidates, threshold {threshold:g}; wrote {path}"
        + (" and its centre map" if fitted.centre_map is not None else "")
    )
    return 0
