"""``litchi demo``: the whole project on data it makes itself (no download, no real data needed).

1. renders synthetic stereo orchard scenes with exact truth (training split, seed 1);
2. trains a model bundle on them (patches, the four classifiers, the learned fusion);
3. renders a held-out stereo pair (seed 1000), rectifies it, recognises and clusters the fruit,
   matches each cluster in the right view and triangulates it;
4. prints each cluster's position beside the truth and writes overlay pictures and the ten feature
   maps of the left view.

All of it is built in a folder beside ``--out`` and moved into place when done, so that only the
folder of an earlier demo is replaced, never a folder of one's own files.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from litchi_torch.commands._arguments import seed, whole


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", type=Path, default=Path("runs/demo"), help="work folder (default runs/demo)")
    parser.add_argument(
        "--train-scenes", type=whole(2, 1000), default=12, help="synthetic training scenes (default 12)"
    )
    parser.add_argument("--condition", default="SFP", help="condition of the held-out pair (SFP SFN SBP SBN CP CN)")
    parser.add_argument("--seed", type=seed, default=1000, help="seed of the held-out pair (default 1000)")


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
    """Whether ``path`` is a folder that ``litchi demo`` wrote (its sets, bundle and results)."""
    from litchi_torch.data.synthetic.dataset import is_dataset
    from litchi_torch.runtime.bundle import is_bundle
    from litchi_torch.runtime.results import RESULTS_KIND

    return (
        is_dataset(path / "train")
        and is_dataset(path / "test")
        and is_bundle(path / "bundle")
        and RESULTS_KIND.recognise(path / "result.json")
    )


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from litchi_torch.config import load_config
    from litchi_torch.data.datasets import load_dataset
    from litchi_torch.data.synthetic import write_dataset
    from litchi_torch.data.synthetic.scene import check_condition
    from litchi_torch.io import read_image, read_json, write_image, write_json
    from litchi_torch.outputs import OutputKind, replacing_folder
    from litchi_torch.runtime.pipeline import StereoLocator, load_calibration, location_to_dict
    from litchi_torch.runtime.results import document
    from litchi_torch.runtime.viz import draw_location
    from litchi_torch.training.classifiers import train_model
    from litchi_torch.training.model import save_bundle

    check_condition(args.condition)  # before a minute of rendering and training, not after
    cfg = load_config()
    out, scene = args.out, Path("test", "scenes", "0000")
    # Built in a folder beside and moved into place whole: only an earlier demo's folder is replaced.
    with replacing_folder(out, OutputKind("a demo folder", is_demo_folder, folder=True)) as tmp:
        print(f"[demo] rendering {args.train_scenes} synthetic training scenes into {out / 'train'} ...")
        write_dataset(tmp / "train", args.train_scenes, seed=1, cfg=cfg)
        print(f"[demo] rendering the held-out stereo pair (seed {args.seed}, {args.condition}) into {out / 'test'} ...")
        write_dataset(tmp / "test", 1, seed=args.seed, condition=args.condition, cfg=cfg)
        print("[demo] training ...")
        result = train_model(load_dataset(str(tmp / "train")), cfg, progress=True, data_names=[str(out / "train")])
        bundle = save_bundle(result.net, tmp / "bundle", result.report)
        left, right = read_image(tmp / scene / "left.png"), read_image(tmp / scene / "right.png")
        locator = StereoLocator.from_bundle(bundle, load_calibration(tmp / "test" / "calibration_true.yaml"))
        locator.locate(left, right)  # warm-up: the first run pays for onnxruntime's set-up
        loc = locator.locate(left, right, keep_images=True)
        pair = location_to_dict(out / scene / "left.png", out / scene / "right.png", loc)
        write_json(tmp / "result.json", document("locate", pairs=[pair]))
        write_image(tmp / "locate.png", draw_location(loc))
        write_image(tmp / "features.png", feature_picture(left, cfg))
        truth = read_json(tmp / scene / "truth.json")
    centres = np.array([cl["centre_mm"] for cl in truth["clusters"]]).reshape(-1, 3)
    print(f"\n[demo] {len(truth['clusters'])} true clusters, {len(loc.recognition.clusters)} found:")
    for k, (cl, m) in enumerate(zip(loc.recognition.clusters, loc.matches)):
        if m.xyz_mm is None:
            print(f"  cluster {k} ({cl.category}): {m.status} ({m.reason})")
            continue
        nearest = centres[np.argmin(np.linalg.norm(centres - np.array(m.xyz_mm), axis=1))]
        err = np.array(m.xyz_mm) - nearest
        print(
            f"  cluster {k} ({cl.category}, {len(cl.members)} fruit): "
            f"X {m.xyz_mm[0]:7.1f}  Y {m.xyz_mm[1]:7.1f}  Z {m.xyz_mm[2]:7.1f} mm"
            f"   truth Z {nearest[2]:7.1f} mm, |error| {np.linalg.norm(err):5.1f} mm"
        )
    t = loc.timing_ms
    print(
        f"\n[demo] stereo pair in {t['total']:.1f} ms (rectify {t['rectify']:.1f}, graph {t['graph']:.1f}, "
        f"post-processing {t['postprocess']:.1f}, matching {t['match']:.1f})"
    )
    print(
        f"[demo] wrote {out / 'result.json'}, {out / 'locate.png'}, {out / 'features.png'} "
        f"and the bundle {out / 'bundle'}"
    )
    return 0
