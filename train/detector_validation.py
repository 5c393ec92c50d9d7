"""Fit the fruit detector's head on a frozen Lite0 and report fruit F1 on a validation fold.

The detector is not yet part of a bundle; this script is how its validation figures are measured
(docs/results.md). It fits on ``NAME:SPLIT@~K/N`` (plus composites cut from those same images) and
judges on ``@K/N``, never on a report split.

Example:
    python train/detector_validation.py --data yisama_lychee:train --fold 0/4 --epochs 30 --seed 0
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from litchi_torch.commands.train import load_samples
from litchi_torch.data.annotations import polygons_to_boxes
from litchi_torch.data.composite import CompositeParams, composite_image, cut_pieces
from litchi_torch.evaluation.metrics import detection_metrics
from litchi_torch.io import read_image
from litchi_torch.nn.lite0 import load_pretrained
from litchi_torch.recognition.detector import decode_detections
from litchi_torch.training.detector.fit import cache_taps, fit_head, fit_square, predict
from litchi_torch.training.detector.net import FruitDetector


def _composites(samples: list, count: int, size: int, seed: int) -> tuple[list, list]:
    """``count`` composited images and their fruit boxes, cut from ``samples`` alone."""
    backgrounds, fruit, clusters, leaves = cut_pieces(samples, seed)
    params = CompositeParams(size=(size, size))
    images, boxes = [], []
    for i in range(count):
        r = np.random.default_rng([seed, i])
        image, outlines, _ = composite_image(
            backgrounds[int(r.integers(len(backgrounds)))], fruit, clusters, leaves, params, r
        )
        images.append(image)
        boxes.append(polygons_to_boxes(outlines) if outlines else np.zeros((0, 4)))
    return images, boxes


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", default="yisama_lychee:train", help="the set whose folds fit and validate")
    ap.add_argument("--fold", default="0/4", help="the validation fold K/N; the fit takes ~K/N")
    ap.add_argument("--composites", type=int, default=0, help="composited images added to the fit")
    ap.add_argument("--epochs", type=int, default=30)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--size", type=int, default=512, help="side of the square the images are fitted into (px)")
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(args.seed)
    start = time.perf_counter()
    fit_samples = load_samples([f"{args.data}@~{args.fold}"], lenient=False)
    val_samples = load_samples([f"{args.data}@{args.fold}"], lenient=False)
    fit = [fit_square(read_image(s.image_path), s.boxes_of_fruit, args.size)[:2] for s in fit_samples]
    val = [fit_square(read_image(s.image_path), s.boxes_of_fruit, args.size)[:2] for s in val_samples]
    images, boxes = [f[0] for f in fit], [f[1] for f in fit]
    if args.composites:
        more_images, more_boxes = _composites(fit_samples, args.composites, args.size, args.seed)
        images, boxes = images + more_images, boxes + more_boxes
    net = FruitDetector(load_pretrained().requires_grad_(False))
    fit_head(net, cache_taps(net, images), boxes, epochs=args.epochs, seed=args.seed)
    out = predict(net, [v[0] for v in val])
    truth = [v[1] for v in val]
    print(f"fit on {len(images)} images, validated on {len(val)}, in {time.perf_counter() - start:.0f} s")
    for threshold in (0.2, 0.3, 0.4, 0.5):
        found = [decode_detections(o, threshold) for o in out]
        m = detection_metrics([f[0] for f in found], [f[1] for f in found], truth)
        print(f"threshold {threshold}: P {m['precision']:.3f} R {m['recall']:.3f} F1 {m['f1']:.3f} AP50 {m['ap']:.3f}")


if __name__ == "__main__":
    main()
