"""``litchi demo``: the packaged model on stereo scenes it renders itself (no data, no training).

1. renders six held-out synthetic stereo pairs with exact truth, one per condition of the paper
   (SFP SFN SBP SBN CP CN; seed 1000);
2. runs the torch-free runtime on them with the packaged model (or ``--model``): rectify,
   recognise, cluster, match each cluster in the right view and triangulate it;
3. prints Table 1 (recognition), Table 2 (matching) with the depth errors, each pair's clusters
   beside the truth (and why any was not matched) and the time per pair;
4. writes the results, an overlay picture per pair and the ten feature maps of the first left view.

All of it is built in a folder beside ``--out`` and moved into place when done, so that only the
folder of an earlier demo is replaced, never a folder of one's own files.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from litchi_torch.commands._arguments import seed, whole
from litchi_torch.commands._recognizer_options import add_recognizer_options, recognizer_from_args


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", type=Path, default=Path("runs/demo"), help="work folder (default runs/demo)")
    parser.add_argument(
        "--pairs", type=whole(1, 600), default=6, help="held-out pairs, cycling through the six conditions (default 6)"
    )
    parser.add_argument("--seed", type=seed, default=1000, help="seed of the held-out pairs (default 1000)")
    add_recognizer_options(parser, circle_method=False)


def feature_picture(left, cfg) -> "object":
    """The ten feature maps of an image as one labelled picture (uint8 RGB), each map min-max scaled."""
    import cv2
    import numpy as np
    import torch

    from litchi_torch.feature_maps import FEATURE_NAMES
    from litchi_torch.features.extractor import FeatureExtractor

    fx = FeatureExtractor(cfg.features)
    with torch.no_grad():
        maps = fx.raw(torch.from_numpy(left).permute(2, 0, 1)[None].float() / 255)[0].numpy()
    tiles = []
    for name, m in zip(FEATURE_NAMES, maps):
        lo, hi = np.percentile(m, [1, 99])
        grey = (np.clip((m - lo) / max(hi - lo, 1e-9), 0, 1) * 255).astype(np.uint8)
        tile = cv2.applyColorMap(cv2.resize(grey, (320, 240), interpolation=cv2.INTER_NEAREST), cv2.COLORMAP_VIRIDIS)[
            ..., ::-1
        ].copy()
        cv2.putText(tile, name, (6, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (255, 255, 255), 1, cv2.LINE_AA)
        tiles.append(tile)
    rows = [np.concatenate(tiles[i : i + 5], axis=1) for i in (0, 5)]
    return np.concatenate(rows, axis=0)


def is_demo_folder(path: Path) -> bool:
    """Whether ``path`` is a folder that ``litchi demo`` wrote (its held-out pairs and results)."""
    from litchi_torch.data.synthetic.dataset import is_dataset
    from litchi_torch.runtime.results import RESULTS_KIND

    return is_dataset(path / "test") and RESULTS_KIND.recognise(path / "result.json")


def _pair_lines(name: str, condition: str, pair: dict, truth: dict) -> list[str]:
    """A pair's clusters in a line, and for each one not matched, why, in one line."""
    matches = pair["matches"]
    matched = sum(m["status"] == "matched" for m in matches)
    head = (
        f"  {name} {condition}: {len(truth['clusters'])} true clusters, {len(matches)} found, "
        f"{matched} matched, {pair['timing_ms']['total']:.0f} ms"
    )
    return [head, *(f"    cluster {m['cluster']} {m['status']}: {m['reason']}" for m in matches if m["xyz_mm"] is None)]


def run(args: argparse.Namespace) -> int:
    from litchi_torch.config import load_config
    from litchi_torch.data.datasets import load_dataset
    from litchi_torch.data.synthetic import write_dataset
    from litchi_torch.evaluation.recognition_eval import evaluate_recognition
    from litchi_torch.evaluation.stereo_eval import evaluate_stereo, table2_markdown
    from litchi_torch.io import read_image, read_json, write_image, write_json
    from litchi_torch.outputs import OutputKind, replacing_folder
    from litchi_torch.runtime.pipeline import StereoLocator, load_calibration, location_to_dict
    from litchi_torch.runtime.results import document
    from litchi_torch.runtime.viz import draw_location

    recognizer = recognizer_from_args(args)  # a bad option before the rendering, not after
    out = args.out
    # Built in a folder beside and moved into place whole: only an earlier demo's folder is replaced.
    with replacing_folder(out, OutputKind("a demo folder", is_demo_folder, folder=True), [args.model]) as tmp:
        print(f"[demo] rendering {args.pairs} held-out stereo pairs (seed {args.seed}) into {out / 'test'} ...")
        write_dataset(tmp / "test", args.pairs, seed=args.seed, cfg=load_config())
        samples = load_dataset(str(tmp / "test"))
        locator = StereoLocator(recognizer, load_calibration(tmp / "test" / "calibration_true.yaml"))
        first = samples[0].image_path.parent
        locator.locate(read_image(first / "left.png"), read_image(first / "right.png"))  # onnxruntime's set-up
        print(f"[demo] locating with {args.model} ({recognizer.fusion}) ...")
        pairs, lines = [], []
        for sample in samples:
            scene = sample.image_path.parent
            loc = locator.locate(read_image(scene / "left.png"), read_image(scene / "right.png"), keep_images=True)
            shown = out / "test" / "scenes" / scene.name
            pairs.append(location_to_dict(shown / "left.png", shown / "right.png", loc))
            write_image(tmp / f"locate_{scene.name}.png", draw_location(loc))
            lines += _pair_lines(scene.name, sample.condition, pairs[-1], read_json(scene / "truth.json"))
        write_json(tmp / "result.json", document("locate", pairs=pairs))
        write_image(tmp / "features.png", feature_picture(read_image(first / "left.png"), recognizer.cfg))
        table1 = evaluate_recognition(recognizer, samples)
        table2 = evaluate_stereo(recognizer, samples)
    print("\n[demo] the pairs:")
    print("\n".join(lines))
    print("\n[demo] Table 1 (recognition, in clusters):\n")
    print(table1["table1_markdown"])
    print("\n[demo] Table 2 (matching) and the depth errors:\n")
    print(table2_markdown(table2))
    t = {k: sum(p["timing_ms"][k] for p in pairs) / len(pairs) for k in pairs[0]["timing_ms"]}
    print(
        f"\n[demo] a stereo pair in {t['total']:.0f} ms on the mean (rectify {t['rectify']:.1f}, graph "
        f"{t['graph']:.1f}, post-processing {t['postprocess']:.1f}, matching {t['match']:.1f}; "
        f"{args.threads} thread{'s' if args.threads > 1 else ''})"
    )
    print(f"[demo] wrote {out / 'result.json'}, {out}/locate_*.png and {out / 'features.png'}")
    return 0
