"""``litchi detect``: fruit circles and clusters in images, with an exported bundle (torch-free)."""

from __future__ import annotations

import argparse
from pathlib import Path

from litchi_torch.commands._recognizer_options import add_recognizer_options, check_outputs, recognizer_from_args


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("images", nargs="+", type=Path, metavar="IMAGE", help="image files (PNG / JPEG)")
    add_recognizer_options(parser)
    parser.add_argument("--out", type=Path, required=True, help="results JSON to write")
    parser.add_argument("--viz", type=Path, help="folder for overlay pictures")


def overlay_names(paths: list[Path]) -> list[str]:
    """One overlay file name per image: ``STEM_detect.png``, prefixed with the parent folder's name
    (and then numbered) where stems repeat, so that no overlay overwrites another."""
    stems = [p.stem for p in paths]
    names = [s if stems.count(s) == 1 else f"{p.parent.name}_{s}" for p, s in zip(paths, stems)]
    names = [n if names.count(n) == 1 else f"{n}_{k}" for k, n in enumerate(names)]
    return [f"{n}_detect.png" for n in names]


def run(args: argparse.Namespace) -> int:
    import os

    from litchi_torch.errors import InputError
    from litchi_torch.io import read_image, write_image, write_json
    from litchi_torch.outputs import temporary_folder
    from litchi_torch.runtime.results import document, recognition_to_dict
    from litchi_torch.runtime.viz import draw_recognition

    overlays = overlay_names(args.images)
    check_outputs(args, args.images, [args.model], overlays)
    rec = recognizer_from_args(args)
    records = []
    # Overlays wait beside the others until every image is done: a bad image among several
    # leaves no results of the ones before it.
    with temporary_folder(args.viz or args.out.parent, "detect") as staging:
        done = []
        for path, overlay in zip(args.images, overlays):
            image = read_image(path)
            try:
                result = rec.recognise(image)
            except InputError as err:  # of several images, say which one
                raise InputError(f"{path}: {err}") from None
            records.append(recognition_to_dict(path, result))
            if args.viz:
                write_image(Path(staging) / overlay, draw_recognition(image, result))
                done.append(overlay)
            counts = {k: sum(c.category == k for c in result.clusters) for k in "ABC"}
            print(f"{path}: {len(result.fruit)} fruit, clusters A={counts['A']} B={counts['B']} C={counts['C']}")
        write_json(args.out, document("detect", images=records))
        for overlay in done:
            os.replace(Path(staging) / overlay, args.viz / overlay)
    return 0
