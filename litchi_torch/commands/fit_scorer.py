"""``litchi fit-scorer``: fit a bundle's judge of candidate circles on images with per-fruit truth."""

from __future__ import annotations

import argparse
import importlib.util
import sys

from litchi_torch.commands._recognizer_options import add_recognizer_options, recognizer_from_args
from litchi_torch.recognition.judge.centres import FINE_SCALE, MAX_FINE_SCALE, fine_scale_ok

#: Default probability thresholds per kind (chosen on the yisama validation quarter, README).
THRESHOLDS = {"cnn": 0.5, "logistic": 0.2}
#: Where the judge's candidates are searched by default: below the masks' threshold (0.5), so that
#: it also sees fruit the classifiers see only faintly (chosen on real photos; README).
REGION_THRESHOLD = 0.3
#: Its candidates' smallest radius by default (px at a 40 px fruit): below the 9 px that suits the
#: searches without a judge, because the judge drops the false small circles (README).
RADIUS_MIN = 6.0
#: A CNN head also learns from every image enlarged so that a fruit this share of the expected
#: diameter is the window across (a scale augmentation; it raised F1 on the yisama validation
#: quarter and test split at the same inference cost, for about three times the fit's time; README).
ENLARGED_VIEWS = 0.6
#: A CNN head's crops get random colours and sharpness while fitting by default (it held the yisama
#: test split and raised F1 on the orchard no model was fitted on; README).
AUGMENT = True
#: A CNN head learns 0 / 1 labels by default; IoU-aware ones (``--soft-labels``) gained within a
#: refit's spread on a cheaper recipe and lost a little with the default one (README).
SOFT_LABELS = False


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_recognizer_options(parser, circle_method=False)
    parser.add_argument(
        "--data",
        nargs="+",
        required=True,
        metavar="DATASET",
        help="datasets with per-fruit truth, as for `litchi train`",
    )
    parser.add_argument(
        "--kind",
        choices=("cnn", "logistic"),
        default="cnn",
        help="cnn: a small CNN that judges a crop around each candidate and moves it onto its fruit (needs torch; "
        "default); logistic: a logistic regression over 14 numbers per candidate",
    )
    parser.add_argument(
        "--threshold", type=float, help="candidates less likely than this are no fruit (default 0.5 cnn, 0.2 logistic)"
    )
    parser.add_argument(
        "--region-threshold",
        type=float,
        default=REGION_THRESHOLD,
        help="the judge's candidates are searched where the union of the classifiers' maps exceeds this, "
        f"now and at inference (default {REGION_THRESHOLD:g}; the masks' own threshold is 0.5)",
    )
    parser.add_argument(
        "--radius-min",
        type=float,
        default=RADIUS_MIN,
        help=f"the judge's candidate circles start at this radius (px at a 40 px fruit), now and at inference (default {RADIUS_MIN:g})",
    )
    parser.add_argument(
        "--grid-stride",
        type=float,
        default=0.0,
        metavar="PX",
        help="cnn: also judge circles of the expected size on a grid of this stride (px at a 40 px fruit): now "
        "wherever the maps exceed 0.1, at inference where the candidates are searched; 0 = none (default). 20 "
        "raised validation F1 on yisama and on synthetic scenes, but not F1 on gr1nc_canopy (README)",
    )
    parser.add_argument(
        "--proposals",
        action=argparse.BooleanOptionalAction,
        help="cnn: first fit a map of fruit centres on the same images, whose peaks the head also judges, now and "
        "at inference (default; it raised validation F1 on yisama, README); --no-proposals: the searches' circles only",
    )
    parser.add_argument(
        "--fine-scale",
        type=float,
        default=FINE_SCALE,
        metavar="S",
        help="cnn with its centre map: the map also looks at the working image enlarged S times, for fruit smaller than "
        f"expected, now and at inference (default {FINE_SCALE:g}; 0: not; it raised recall and AP50 on yisama, README)",
    )
    parser.add_argument(
        "--small-fruit-pass",
        type=float,
        default=0.0,
        metavar="SHARE",
        help="cnn: also fit the head on each image enlarged so that a fruit SHARE of the expected diameter is the "
        "window across, and judge that pass at inference too (recognition.small_fruit_pass; 0 = none, the default; "
        "the head's enlarged views are then at SHARE; README)",
    )
    parser.add_argument(
        "--enlarged-views",
        type=float,
        metavar="SHARE",
        help="cnn: also fit the head on each image enlarged so that a fruit SHARE of the expected diameter is the "
        "window across, without that pass at inference: a scale augmentation at about three times the fit's time and "
        f"memory (default {ENLARGED_VIEWS:g}, or --small-fruit-pass's share; 0 = none, a faster fit; it raised F1 on yisama, README)",
    )
    parser.add_argument(
        "--soft-labels",
        action=argparse.BooleanOptionalAction,
        help="cnn: teach each crop a fruit target that rises from 0 at IoU 0.35 with its best fruit to 1 at 0.65, in "
        f"place of 0 / 1 at IoU 0.5 (default {'on' if SOFT_LABELS else 'off'}; README)",
    )
    parser.add_argument("--l2", type=float, default=1.0, help="logistic: L2 penalty (default 1)")
    parser.add_argument("--epochs", type=int, default=40, help="cnn: passes over the crops (default 40)")
    parser.add_argument(
        "--seed", type=int, default=0, help="cnn: seed of the weights, batches and second looks (default 0)"
    )
    parser.add_argument(
        "--heads",
        type=int,
        default=1,
        metavar="N",
        help="cnn: fit N networks on the same crops, from seeds SEED, SEED+1, ..., that judge by the mean of their outputs "
        "(default 1; 2 costs twice the head's time at inference and in the fit, README)",
    )
    parser.add_argument(
        "--augment",
        action=argparse.BooleanOptionalAction,
        help="cnn: vary the crops' colours and sharpness while fitting, beside the flips (default; it raised F1 on "
        "another orchard, README); --no-augment: the flips only",
    )
    parser.add_argument("--lenient", action="store_true", help="skip malformed annotations")
    parser.add_argument("--quiet", action="store_true", help="no progress lines")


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
        or args.heads < 1
    ):
        raise InputError(
            "--threshold and --region-threshold must be in [0, 1), --l2 positive, --epochs and --heads at least 1, "
            f"got {threshold}, {args.region_threshold}, {args.l2}, {args.epochs}, {args.heads}"
        )
    if args.heads > 1 and args.kind != "cnn":
        raise InputError("--heads fits several CNN networks; the logistic scorer is one regression, use --kind cnn")
    if args.proposals and args.kind != "cnn":
        raise InputError(
            "--proposals gives a CNN head more candidates; the logistic scorer has no features for them, use --kind cnn"
        )
    proposals = args.kind == "cnn" and args.proposals is not False  # a CNN head has its map unless told not to
    if args.augment and args.kind != "cnn":
        raise InputError(
            "--augment varies a CNN head's crops; the logistic scorer is fitted on numbers, not crops, use --kind cnn"
        )
    augment = args.kind == "cnn" and (AUGMENT if args.augment is None else args.augment)
    if not fine_scale_ok(args.fine_scale):
        raise InputError(
            f"--fine-scale must be 0 (no fine pass) or in (1, {MAX_FINE_SCALE:g}], got {args.fine_scale:g}"
        )
    fine_scale = args.fine_scale if proposals else 0.0
    if not 0 <= args.small_fruit_pass <= MAX_SMALL_FRUIT_PASS:
        raise InputError(
            f"--small-fruit-pass must be 0 (none) or a share of the fruit size up to {MAX_SMALL_FRUIT_PASS:g}, got {args.small_fruit_pass:g}"
        )
    if args.small_fruit_pass and args.kind != "cnn":
        raise InputError(
            "--small-fruit-pass fits a CNN head on enlarged images too; the logistic scorer has no such pass, use --kind cnn"
        )
    # By default the pass's share (the head must have seen what it judges); a logistic scorer has no views.
    default_views = args.small_fruit_pass or (ENLARGED_VIEWS if args.kind == "cnn" else 0.0)
    enlarged = default_views if args.enlarged_views is None else args.enlarged_views
    if args.small_fruit_pass and enlarged != args.small_fruit_pass:
        raise InputError(
            f"--small-fruit-pass {args.small_fruit_pass:g} fits the head on the views it judges; leave out --enlarged-views or give the same share"
        )
    if not 0 <= enlarged <= MAX_SMALL_FRUIT_PASS or (enlarged and args.kind != "cnn"):
        raise InputError(
            f"--enlarged-views must be 0 (none) or a share of the fruit size up to {MAX_SMALL_FRUIT_PASS:g}, for --kind cnn; got {enlarged:g}"
        )
    if args.grid_stride and args.kind != "cnn":
        raise InputError(
            "--grid-stride gives a CNN head more candidates; the logistic scorer has no features for them, use --kind cnn"
        )
    if args.fusion == "judge":
        raise InputError("--fusion judge uses the judge this command fits; fit it with --fusion or, vote or learned")
    if args.soft_labels and args.kind != "cnn":
        raise InputError(
            "--soft-labels teaches a CNN head; the logistic scorer is fitted on 0 / 1 labels, use --kind cnn"
        )
    soft = args.kind == "cnn" and (SOFT_LABELS if args.soft_labels is None else args.soft_labels)
    if args.kind == "cnn" and importlib.util.find_spec("torch") is None:
        raise InputError(
            "--kind cnn fits a network with torch, which is not installed: install the [train] extra, or use --kind logistic"
        )
    # Fit on the candidates as the searches give them, not as an earlier judge would order them.
    args.set = [*args.set, "recognition.candidate_scorer=false"]
    recognizer = recognizer_from_args(args).with_search(
        CandidateSearch(args.region_threshold, args.radius_min, args.grid_stride, GRID_FIT_THRESHOLD)
    )
    samples = load_samples(args.data, args.lenient)
    progress = None if args.quiet else (lambda m: print(m, file=sys.stderr, flush=True))
    if args.kind == "cnn":
        fitted = fit_bundle_cnn_judge(
            recognizer,
            samples,
            args.epochs,
            args.seed,
            progress,
            augment=augment,
            centre_map=proposals,
            fine_scale=fine_scale,
            networks=args.heads,
            enlarged_views=enlarged,
            soft=soft,
        )
        summary = fitted.summary
        path = write_judge(
            args.model,
            fitted.model,
            threshold,
            summary,
            **recognizer.search.judge_record(),
            grid_stride_px=recognizer.search.grid_stride_px,
            centre_map=fitted.centre_map,
            fine_scale=fine_scale,
            small_fruit_pass=args.small_fruit_pass,
        )
        print(
            f"CNN head{f' of {args.heads} networks' if args.heads > 1 else ''} fitted on {summary['crops']} crops ({summary['candidates']} candidates of {summary['images']} images, "
            f"{summary['fruit']} fruit): AUC {summary['auc']:.3f} on its candidates, threshold {threshold:g}; wrote {path}"
            + (" and its centre map" if fitted.centre_map is not None else "")
        )
        return 0
    scorer = fit_bundle_logistic_judge(recognizer, samples, threshold, args.l2, progress)
    path = write_judge(args.model, scorer)
    s = scorer.summary
    print(
        f"scorer fitted on {s['candidates']} candidates of {s['images']} images ({s['fruit']} fruit): "
        f"AUC {s['auc']:.3f}, {100 * s['kept_share']:.0f}% kept at {scorer.threshold:g}; wrote {path}"
    )
    return 0
