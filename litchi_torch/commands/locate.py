"""``litchi locate``: the whole pipeline on a raw stereo pair: clusters with 3-D positions in mm."""

from __future__ import annotations

import argparse
from pathlib import Path

from litchi_torch.commands._recognizer_options import add_recognizer_options, check_outputs, recognizer_from_args


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("left", type=Path, help="left image (raw, as the camera gave it)")
    parser.add_argument("right", type=Path, help="right image")
    parser.add_argument("--calib", type=Path, required=True, help="calibration YAML from `litchi calibrate`")
    add_recognizer_options(parser, circle_method=False)
    parser.add_argument("--out", type=Path, required=True, help="results JSON to write")
    parser.add_argument("--viz", type=Path, help="folder for the overlay picture of both views")


def run(args: argparse.Namespace) -> int:
    from litchi_torch.io import read_image, write_image, write_json
    from litchi_torch.runtime.pipeline import StereoLocator, load_calibration, location_to_dict
    from litchi_torch.runtime.results import document

    overlay = f"{args.left.stem}_locate.png"
    check_outputs(args, [args.left, args.right], [args.calib, args.model], [overlay])
    locator = StereoLocator(recognizer_from_args(args), load_calibration(args.calib))
    left, right = read_image(args.left), read_image(args.right)
    loc = locator.locate(left, right, keep_images=args.viz is not None)
    write_json(args.out, document("locate", pairs=[location_to_dict(args.left, args.right, loc)]))
    if args.viz:
        from litchi_torch.runtime.viz import draw_location

        write_image(args.viz / overlay, draw_location(loc))
    for k, (cl, m) in enumerate(zip(loc.recognition.clusters, loc.matches)):
        where = f"X {m.xyz_mm[0]:.0f} Y {m.xyz_mm[1]:.0f} Z {m.xyz_mm[2]:.0f} mm" if m.xyz_mm else m.reason
        print(f"cluster {k} ({cl.category}, {len(cl.members)} fruit): {m.status}: {where}")
    print(f"{len(loc.matches)} clusters in {loc.timing_ms['total']:.0f} ms")
    return 0
