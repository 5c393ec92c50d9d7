"""Training (section 2.4.2): patches, standardisation, the four classifiers, the learned fusion.

:func:`train_model` is the whole recipe, seeded and deterministic:

1. 40x40 fruit and non-fruit patches from the annotated images (:func:`~.data.patches.build_patches`),
   split into a training and a held-out part;
2. each patch's raw features from the one feature operator (the 3x3 cell neighbourhood around
   its centre, for the BP net), and the standardisation fitted on the training part;
3. the four classifiers fitted on the standardised training patches; with
   ``training.hard_negatives`` (ours), the non-fruit windows of the training images that the OR
   of the four calls fruit most confidently (:func:`~.data.patches.hard_negative_patches`) join
   the training part, and steps 2-3 run again;
4. the learned fusion fitted on whole-image tiles with pixel masks (fruit outlines, or ellipses
   inscribed in per-fruit boxes), each image rescaled so that its median fruit is ``window`` px
   across, as the patches are; held-out tiles measure it;
5. optionally, end-to-end fine-tuning of the BP net, the SVM and the fusion on those tiles through
   the whole differentiable graph (``training.finetune_epochs``);
6. a report: accuracy, precision and recall per classifier and per fusion on the held-out patches,
   and pixel-level figures on the held-out tiles.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import cv2
import numpy as np
import torch
import torch.nn.functional as F

from litchi_torch.classifiers import ClassifierBank
from litchi_torch.classifiers.fusion import LearnedFusion, vote_fusion
from litchi_torch.config import Config
from litchi_torch.data.annotations import Sample, polygons_to_mask, samples_digest
from litchi_torch.data.datasets import dataset_summary
from litchi_torch.data.patches import PatchSet, build_patches, context_crops, hard_negative_patches
from litchi_torch.errors import DataError
from litchi_torch.features.extractor import FeatureExtractor
from litchi_torch.features.pooling import block_mean
from litchi_torch.io import read_image
from litchi_torch.progress import each
from litchi_torch.recognition.masks import upsample_to
from litchi_torch.training.model import LitchiNet

__all__ = ["TrainResult", "train_model", "evaluate_patch_set", "binary_scores", "fruit_mask", "fruit_scale"]

#: Side of the whole-image tiles the fusion is fitted on (px, after rescaling).
TILE_PX = 160
#: Tiles taken from one image, at most.
TILES_PER_IMAGE = 4
#: Images used for the fusion, at most (keeps training in seconds).
MAX_FUSION_IMAGES = 48
#: Images searched for hard negatives, at most.
MAX_MINING_IMAGES = 96


@dataclass
class TrainResult:
    net: LitchiNet
    patches: PatchSet
    report: dict


def _log(progress: bool, message: str) -> None:
    if progress:
        print(message, file=sys.stderr, flush=True)


def binary_scores(pred: np.ndarray, truth: np.ndarray) -> dict[str, float]:
    """Accuracy, precision, recall and F1 of boolean predictions against boolean truth."""
    pred, truth = np.asarray(pred, bool).ravel(), np.asarray(truth, bool).ravel()
    tp = float(np.sum(pred & truth))
    fp = float(np.sum(pred & ~truth))
    fn = float(np.sum(~pred & truth))
    precision = tp / (tp + fp) if tp + fp else 0.0
    recall = tp / (tp + fn) if tp + fn else 0.0
    f1 = 2 * precision * recall / (precision + recall) if precision + recall else 0.0
    return {
        "accuracy": float(np.mean(pred == truth)),
        "precision": precision,
        "recall": recall,
        "f1": f1,
        "n": int(truth.size),
    }


def _patch_features(extractor: FeatureExtractor, patches: PatchSet, raw: bool) -> torch.Tensor:
    """``(N, 10, 3, 3)`` features of the patches, computed with their surroundings so that they are the
    values a whole-image map takes there (see :func:`~litchi_torch.data.patches.context_crops`)."""
    crops = context_crops(patches, extractor.context_px)
    rgb = torch.from_numpy(crops).permute(0, 3, 1, 2).float() / 255.0
    return extractor.patch_features(rgb, neighbourhood=True, raw=raw, context=extractor.context_px)


def fruit_scale(sample: Sample, window: int) -> float | None:
    """The resize factor that makes the sample's median fruit ``window`` px across (None: no fruit)."""
    boxes = sample.boxes_of_fruit
    if boxes is None:
        return None
    sides = np.maximum(boxes[:, 2] - boxes[:, 0], boxes[:, 3] - boxes[:, 1])
    sides = sides[sides >= 4]
    return float(window / np.median(sides)) if sides.size else None


def fruit_mask(sample: Sample, height: int, width: int) -> np.ndarray | None:
    """Pixel mask of the sample's fruit: outlines when given, else ellipses inscribed in the fruit boxes."""
    if sample.fruit_polygons is not None and len(sample.fruit_polygons):
        return polygons_to_mask(sample.fruit_polygons, height, width)
    if sample.fruit_boxes is None or not len(sample.fruit_boxes):
        return None
    mask = np.zeros((height, width), np.uint8)
    for x1, y1, x2, y2 in sample.fruit_boxes:
        centre = (int(round((x1 + x2) / 2)), int(round((y1 + y2) / 2)))
        axes = (max(1, int(round((x2 - x1) / 2))), max(1, int(round((y2 - y1) / 2))))
        cv2.ellipse(mask, centre, axes, 0, 0, 360, 1, -1)
    return mask.astype(bool)


def _tiles(samples: Sequence[Sample], window: int, rng: np.random.Generator) -> list[tuple[torch.Tensor, torch.Tensor]]:
    """Rescaled (rgb (1,3,T,T), mask (1,1,T,T)) tiles of the samples that have per-fruit masks."""
    out = []
    candidates = [s for s in samples if fruit_scale(s, window) is not None]
    for k in rng.permutation(len(candidates))[:MAX_FUSION_IMAGES]:
        sample = candidates[k]
        image = read_image(sample.image_path)
        mask = fruit_mask(sample, *image.shape[:2])
        scale = fruit_scale(sample, window)
        size = (max(1, round(image.shape[1] * scale)), max(1, round(image.shape[0] * scale)))
        image = cv2.resize(image, size, interpolation=cv2.INTER_AREA if scale < 1 else cv2.INTER_LINEAR)
        mask = cv2.resize(mask.astype(np.uint8), size, interpolation=cv2.INTER_NEAREST)
        h, w = mask.shape
        if h < TILE_PX or w < TILE_PX:
            continue
        for _ in range(TILES_PER_IMAGE):
            y, x = int(rng.integers(0, h - TILE_PX + 1)), int(rng.integers(0, w - TILE_PX + 1))
            rgb = (
                torch.from_numpy(np.ascontiguousarray(image[y : y + TILE_PX, x : x + TILE_PX]))
                .permute(2, 0, 1)[None]
                .float()
                / 255
            )
            m = torch.from_numpy(np.ascontiguousarray(mask[y : y + TILE_PX, x : x + TILE_PX])).float()[None, None]
            out.append((rgb, m))
    return out


def _evaluate_patches(net: LitchiNet, X: torch.Tensor, y: np.ndarray, threshold: float, vote_min: int) -> dict:
    """Held-out patch figures per classifier and per fusion. ``X``: (N, 10, 3, 3) standardised."""
    with torch.no_grad():
        probs = net.bank(X)  # (N, 4, 3, 3): the neighbourhood as a tiny map; its centre is the patch
        centre = probs[:, :, 1, 1]
        scores = {name: binary_scores(centre[:, i].numpy() > threshold, y) for i, name in enumerate(net.bank.names)}
        scores["fusion_or"] = binary_scores(centre.amax(dim=1).numpy() > threshold, y)
        scores["fusion_vote"] = binary_scores(
            vote_fusion(centre[:, :, None, None], vote_min).flatten().numpy() > threshold, y
        )
        if net.fusion is not None:
            scores["fusion_learned"] = binary_scores(net.fusion(probs)[:, 0, 1, 1].numpy() > threshold, y)
    return scores


def _evaluate_tiles(net: LitchiNet, tiles: list[tuple[torch.Tensor, torch.Tensor]], threshold: float) -> dict:
    """Pixel-level (feature-grid) figures of the fused map and the OR map on held-out tiles."""
    if not tiles:
        return {}
    with torch.no_grad():
        rgb = torch.cat([t[0] for t in tiles])
        truth = block_mean(torch.cat([t[1] for t in tiles]), net.cfg.features.stride) > 0.5
        probs, fused = net(rgb)
        out = {"or": binary_scores((probs.amax(1, keepdim=True) > threshold).numpy(), truth.numpy())}
        if net.fusion is not None:
            out["learned"] = binary_scores((fused > threshold).numpy(), truth.numpy())
    return out


def _finetune(
    net: LitchiNet, tiles: list[tuple[torch.Tensor, torch.Tensor]], epochs: int, lr: float, progress: bool
) -> list[float]:
    """End-to-end fine-tuning of the BP net, the SVM and the fusion on whole tiles (BCE on the
    fused map), with a progress bar if ``progress``."""
    rgb = torch.cat([t[0] for t in tiles])
    target = block_mean(torch.cat([t[1] for t in tiles]), net.cfg.features.stride)
    with torch.no_grad():
        features = net.extractor(rgb)  # the extractor has no trainable parameters: compute once
    params = net.finetune_parameters()
    optimiser = torch.optim.Adam(params, lr=lr)
    losses = []
    net.train()
    for _ in each(range(epochs), desc="fine-tuning", unit="epoch", enabled=progress):
        optimiser.zero_grad()
        probs = net.bank(features)
        fused = net.fusion(probs) if net.fusion is not None else probs.amax(dim=1, keepdim=True)
        loss = F.binary_cross_entropy(fused.clamp(1e-6, 1 - 1e-6), target)
        loss.backward()
        optimiser.step()
        losses.append(float(loss.detach()))
    net.eval()
    return losses


def _fit_classifiers(
    extractor: FeatureExtractor, raw_train: torch.Tensor, labels: np.ndarray, cfg: Config, seed: int
) -> tuple[ClassifierBank, float]:
    """Fit the standardisation on raw training features ``(N, 10, 3, 3)`` and the four classifiers
    on the standardised ones: the bank and the classifiers' fitting time (s)."""
    with torch.no_grad():
        extractor.fit_standardisation(raw_train[:, :, 1, 1])
        X_train = extractor.standardise(raw_train)
    t1 = time.perf_counter()
    bank = ClassifierBank(cfg=cfg).fit(X_train, torch.from_numpy(labels), seed=seed)
    return bank, time.perf_counter() - t1


def _or_probability(net: LitchiNet) -> Callable[[np.ndarray], np.ndarray]:
    """``uint8 (h, w, 3)`` RGB -> ``float (h, w)``: the OR (maximum) of the four classifiers' maps."""
    fc = net.cfg.features

    def probability(rgb: np.ndarray) -> np.ndarray:
        x = torch.from_numpy(np.ascontiguousarray(rgb)).permute(2, 0, 1)[None].float() / 255
        with torch.no_grad():
            probs, _ = net(x)
        return upsample_to(probs[0].amax(0).numpy(), rgb.shape[:2], window=fc.window, stride=fc.stride)

    return probability


def train_model(
    samples: Sequence[Sample],
    cfg: Config,
    progress: bool = False,
    lenient: bool = False,
    data_names: Sequence[str] = (),
    patches: PatchSet | None = None,
) -> TrainResult:
    """Fit the whole recognition graph on annotated samples (see the module docstring).

    Args:
        samples: annotated images (any reader of :mod:`litchi_torch.data`).
        cfg: the configuration (training counts, seed, classifier settings, features).
        progress: print one line per stage to stderr.
        lenient: skip images that do not decode instead of failing.
        data_names: the dataset names, for the report.
        patches: ready-made patches (else built from ``samples``).

    Raises:
        DataError: no samples, or only one class of patches.
    """
    if not samples:
        raise DataError("the training dataset is empty: pass --data with at least one annotated image")
    tc = cfg.training
    seed = tc.seed
    torch.manual_seed(seed)
    t0 = time.perf_counter()
    if patches is None:
        _log(
            progress,
            f"[1/5] building {tc.fruit_patches}+{tc.background_patches} patches from {len(samples)} images ...",
        )
        patches = build_patches(list(samples), cfg, seed, lenient=lenient)
    train, held = patches.split(tc.heldout_fraction, seed)
    _log(
        progress,
        f"      {patches.counts} patches; {len(train)} train, {len(held)} held out ({time.perf_counter() - t0:.1f} s)",
    )

    _log(progress, "[2/5] features and standardisation ...")
    extractor = FeatureExtractor(cfg.features)
    with torch.no_grad():
        raw_train = _patch_features(extractor, train, raw=True)
        raw_held = _patch_features(extractor, held, raw=True) if len(held) else None
    _log(progress, "[3/5] fitting naive Bayes, kNN, BP net and linear SVM ...")
    bank, fit_s = _fit_classifiers(extractor, raw_train, train.labels, cfg, seed)
    if tc.hard_negatives:
        # Scaled like the patch builder's shortfall rule, so that the configured ratio holds.
        want = max(1, round(tc.hard_negatives * min(1.0, patches.counts["background"] / tc.background_patches)))
        net = LitchiNet(cfg, extractor, bank, None)
        mined = hard_negative_patches(samples, cfg, _or_probability(net), want, MAX_MINING_IMAGES, seed)
        if mined is not None:
            _log(progress, f"      {len(mined)} hard negatives; fitting again ...")
            with torch.no_grad():
                raw_train = torch.cat([raw_train, _patch_features(extractor, mined, raw=True)])
            train, patches = train.extended(mined), patches.extended(mined)
            bank, fit_s = _fit_classifiers(extractor, raw_train, train.labels, cfg, seed)
    X_held = None if raw_held is None else extractor.standardise(raw_held)

    rng = np.random.default_rng(seed)
    tiles = _tiles(samples, cfg.features.window, rng)
    n_held_tiles = len(tiles) // 4
    held_tiles, fit_tiles = tiles[:n_held_tiles], tiles[n_held_tiles:]
    fusion = None
    net = LitchiNet(cfg, extractor, bank, None)
    if fit_tiles:
        _log(progress, f"[4/5] fitting the learned fusion on {len(fit_tiles)} image tiles ...")
        with torch.no_grad():
            probs, _ = net(torch.cat([t[0] for t in fit_tiles]))
        masks = block_mean(torch.cat([t[1] for t in fit_tiles]), cfg.features.stride)
        fusion = LearnedFusion.from_config(cfg).fit(probs, masks, seed=seed)
        net.fusion = fusion
    else:
        _log(progress, "[4/5] no per-fruit masks in the data: the learned fusion is not fitted (OR map instead)")

    threshold, vote_min = cfg.classifiers.probability_threshold, cfg.classifiers.vote_min
    report: dict = {
        "data": list(data_names),
        "data_digest": samples_digest(samples),
        "data_summary": dataset_summary(list(samples)),
        "patches": {"all": patches.counts, "train": train.counts, "heldout": held.counts, "kinds": patches.kinds},
        "seed": seed,
        "fit_seconds": round(fit_s, 3),
        "fusion_tiles": {"fit": len(fit_tiles), "heldout": len(held_tiles)},
    }
    if X_held is not None:
        report["heldout_patches"] = _evaluate_patches(net, X_held, held.labels.astype(bool), threshold, vote_min)
    if held_tiles:
        report["heldout_tiles_patch_training"] = _evaluate_tiles(net, held_tiles, threshold)
    if tc.finetune_epochs and fit_tiles:
        _log(progress, f"[5/5] end-to-end fine-tuning for {tc.finetune_epochs} epochs ...")
        losses = _finetune(net, fit_tiles, tc.finetune_epochs, tc.finetune_lr, progress)
        report["finetune"] = {"epochs": tc.finetune_epochs, "loss_first": losses[0], "loss_last": losses[-1]}
        if held_tiles:
            report["heldout_tiles_finetuned"] = _evaluate_tiles(net, held_tiles, threshold)
        if X_held is not None:
            report["heldout_patches_finetuned"] = _evaluate_patches(
                net, X_held, held.labels.astype(bool), threshold, vote_min
            )
    else:
        _log(progress, "[5/5] end-to-end fine-tuning off (training.finetune_epochs = 0)")
    report["total_seconds"] = round(time.perf_counter() - t0, 2)
    return TrainResult(net.eval(), patches, report)


def evaluate_patch_set(net: LitchiNet, patches: PatchSet) -> dict:
    """Patch-level accuracy, precision and recall of every classifier and fusion on a patch set
    (for example one built from a dataset's test split)."""
    with torch.no_grad():
        X = _patch_features(net.extractor, patches, raw=False)
    c = net.cfg.classifiers
    return _evaluate_patches(net, X, patches.labels.astype(bool), c.probability_threshold, c.vote_min)
