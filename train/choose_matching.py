"""How the matcher's channel and blur were chosen: on real rectified stereo pairs with known
disparity, fruit-sized boxes placed on them (:mod:`litchi_torch.stereo.real_pairs`), matched with
each setting. The choice is made on the choosing pairs (Middlebury 2001 tsukuba and venus, KITTI
2012 000070); Middlebury 2003 cones and teddy are only reported. The synthetic scenes check it
(``litchi eval --data synthetic:DIR --stereo --set stereo.matching.blur_sigma_px=B``).

Example (about 4 minutes on 2 cores)::

    python train/choose_matching.py --stereo ../shared/data/stereo
    python train/choose_matching.py --stereo ../shared/data/stereo --set channel=grey blur_sigma_px=0
    python train/choose_matching.py --stereo ../shared/data/stereo --edge-oracle
    python train/choose_matching.py --stereo ../shared/data/stereo --support --pairs tsukuba venus kitti

``--visible`` places boxes only on points the right view sees (where a pair has the right
view's truth: cones and teddy; Middlebury's "nonocc"). ``--support`` compares the scales of NCC
under adaptive support weights (:mod:`litchi_torch.stereo.support`) on the grey channel instead
(about 15 minutes on the choosing pairs). ``--edge-oracle`` asks what weighting the NCC by the
object's own silhouette could give at depth edges: each edge box is matched plainly and weighted
by the soft mask of its centre's depth layer, taken from the truth (an oracle; a recognised
fruit's disks stand in for it at run time).
"""

from __future__ import annotations

import argparse
import sys

import cv2
import numpy as np

from litchi_torch.config import load_config
from litchi_torch.config.loading import with_overrides
from litchi_torch.errors import LitchiError
from litchi_torch.stereo.channels import matching_channel
from litchi_torch.stereo.ncc import match_template, refine_peak
from litchi_torch.stereo.real_pairs import check_matcher, load_real_pair, place_boxes, summarise

CHOOSING = ("tsukuba", "venus", "kitti")
REPORT = ("cones", "teddy")
#: The settings compared (``stereo.matching`` values); the first is the packaged default.
SETTINGS = [
    {},
    *({"channel": c, "blur_sigma_px": b} for c in ("r_minus_g", "grey", "r_minus_b") for b in (0.0, 1.0, 2.0, 4.0)),
]
#: Adaptive support weights: colour scale (CIELab) and spatial scale (share of the box's side).
SUPPORT_SETTINGS = [
    {"channel": "grey", "support_colour_lab": c, "support_spatial_share": s}
    for c in (2.5, 5.0, 10.0, 20.0)
    for s in (0.125, 0.25, 0.5, 1.0)
]
SIDES = (25, 41, 61)
PER_KIND = 40


def _value(text: str) -> tuple[str, object]:
    key, _, value = text.partition("=")
    try:
        return key, float(value)
    except ValueError:
        return key, value


def edge_oracle(pairs: dict, truths: dict, setting: dict, outside: float = 0.2) -> None:
    """Edge boxes within 1 px (and NCC >= 0.6): plain NCC against NCC weighted by the centre's layer."""
    sc = with_overrides(load_config(), {"stereo": {"matching": setting}}).stereo.matching
    print(f"edge boxes within 1 px, {sc.channel} at {sc.blur_sigma_px:g} px: plain / weighted by the true layer\n")
    for name, (left, right, limit, boxes) in pairs.items():
        ml, mr = (matching_channel(v, sc.channel, sc.blur_sigma_px) for v in (left, right))
        hits = {"plain": [], "weighted": []}
        for b in (b for b in boxes if b.kind == "edge"):
            x1, y1, x2, y2 = (int(v) for v in b.box)
            gt = truths[name][y1 : y2 + 1, x1 : x2 + 1]
            layer = ((np.abs(gt - b.truth) <= 1.5) & (gt > 0)).astype(np.float32)
            layer = cv2.dilate(layer, np.ones((5, 5), np.uint8))  # KITTI's truth is sparse
            weights = outside + (1 - outside) * cv2.GaussianBlur(layer, (0, 0), 2.0)
            band = mr[y1 : y2 + 1, x1 - limit : x2 + 1]
            for kind, w in (("plain", None), ("weighted", weights)):
                scores = match_template(band, ml[y1 : y2 + 1, x1 : x2 + 1], w)[0]
                k = int(scores.argmax())
                hits[kind].append(scores[k] >= sc.ncc_threshold and abs(limit - refine_peak(scores, k) - b.truth) <= 1)
        print(f"{name}: {np.mean(hits['plain']):.2f} / {np.mean(hits['weighted']):.2f} ({len(hits['plain'])} boxes)")


def run() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--stereo", required=True, help="the stereo data folder (../shared/data/stereo)")
    parser.add_argument(
        "--set", nargs="+", metavar="KEY=VALUE", help="one setting of stereo.matching instead of the grid"
    )
    parser.add_argument("--pairs", nargs="+", default=[*CHOOSING, *REPORT], help="pairs (default: all five)")
    parser.add_argument("--edge-oracle", action="store_true", help="plain against silhouette-weighted NCC at edges")
    parser.add_argument("--support", action="store_true", help="the grid of support-weight scales instead")
    parser.add_argument(
        "--visible", action="store_true", help="place boxes only on points the right view sees (cones, teddy)"
    )
    args = parser.parse_args()
    if args.support and args.edge_oracle:
        sys.exit("error: --edge-oracle compares plain and silhouette-weighted NCC; run it without --support")
    settings = [dict(_value(t) for t in args.set)] if args.set else SUPPORT_SETTINGS if args.support else SETTINGS
    if any("outside_weight" in g for g in settings):
        sys.exit(
            "error: the placed boxes hold no recognised fruit, so outside_weight does nothing here; see --edge-oracle"
        )
    base = load_config()
    try:
        pairs, truths = {}, {}
        for name in args.pairs:
            left, right, truths[name], scored = load_real_pair(args.stereo, name, args.visible)
            limit = int(np.ceil(truths[name].max() * 1.1)) + 2
            pairs[name] = (left, right, limit, place_boxes(left, truths[name], scored, SIDES, PER_KIND, limit))
        if args.edge_oracle:
            return edge_oracle(pairs, truths, settings[0] if args.set else {})
        print("share of boxes within 1 px of the truth (flat / edge / any); wrong = matched over 2 px off (flat)\n")
        print("| setting | " + " | ".join(f"{n}{'' if n in CHOOSING else ' (report)'}" for n in pairs) + " |")
        print("|---|" + "---|" * len(pairs))
        for g in settings:
            cfg = with_overrides(base, {"stereo": {"matching": g}})
            cells = []
            for left, right, limit, boxes in pairs.values():
                rec = check_matcher(left, right, boxes, cfg, limit)
                s = {k: summarise(r for r in rec if r["kind"] == k) for k in ("flat", "edge", "any")}
                cells.append(
                    f"{s['flat']['within_1px']:.2f} / {s['edge']['within_1px']:.2f} / {s['any']['within_1px']:.2f}"
                    f", wrong {s['flat']['wrong']:.2f}"
                )
            name = ", ".join(f"{k} {v:g}" if isinstance(v, float) else f"{k} {v}" for k, v in g.items()) or "default"
            print(f"| {name} | " + " | ".join(cells) + " |", flush=True)
    except LitchiError as exc:
        sys.exit(f"error: {exc}")


if __name__ == "__main__":
    run()
