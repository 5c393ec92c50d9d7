"""Fitting the detector's pyramids and heads on a frozen pretrained backbone.

The backbone's maps of every training image are computed once and kept in half precision (about
0.7 MB per 512x512 image), so the fit's epochs cost only the small pyramids and heads; that is what
keeps a fit on a few thousand images within minutes on two cores. Images are fitted into a square
of ``size`` px (scaled, padded at the bottom and right), the boxes with them.
"""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np
import torch
from tqdm import tqdm

from litchi_torch.training.detector.net import STRIDE, FruitDetector, Head
from litchi_torch.training.detector.targets import centre_targets, detector_loss


def fit_square(image: np.ndarray, boxes: np.ndarray, size: int) -> tuple[np.ndarray, np.ndarray, float]:
    """``image`` (``(H, W, 3)`` uint8) scaled so that its longer side is ``size`` and padded to
    ``size`` x ``size`` (black, bottom and right), its ``(N, 4)`` px boxes with it, and the scale."""
    h, w = image.shape[:2]
    scale = size / max(h, w)
    nw, nh = min(size, round(w * scale)), min(size, round(h * scale))
    interp = cv2.INTER_AREA if scale < 1 else cv2.INTER_LINEAR
    out = np.zeros((size, size, 3), np.uint8)
    out[:nh, :nw] = cv2.resize(image, (nw, nh), interpolation=interp)
    return out, np.asarray(boxes, np.float64).reshape(-1, 4) * scale, scale


def _tensor(images: Sequence[np.ndarray]) -> torch.Tensor:
    return torch.from_numpy(np.stack(images)).permute(0, 3, 1, 2).float() / 255.0


@torch.no_grad()
def cache_taps(net: FruitDetector, images: Sequence[np.ndarray], batch: int = 8, progress: bool = True) -> list:
    """The backbone's maps of each image (``(S, S, 3)`` uint8, one size), as float16 tensors:
    one list per pyramid level, each ``(N, C, S / stride, S / stride)``."""
    net.backbone.eval()
    levels: list[list[torch.Tensor]] = []
    bar = tqdm(total=len(images), desc="backbone maps", unit="img", disable=not progress)
    for start in range(0, len(images), batch):
        taps = net.taps(_tensor(images[start : start + batch]))
        if not levels:
            levels = [[] for _ in taps]
        for store, tap in zip(levels, taps, strict=True):
            store.append(tap.half())
        bar.update(len(images[start : start + batch]))
    bar.close()
    return [torch.cat(store) for store in levels]


def _targets(boxes: Sequence[np.ndarray], cells: tuple[int, int]) -> dict[str, torch.Tensor]:
    per = [centre_targets(b, cells) for b in boxes]
    return {k: torch.from_numpy(np.stack([p[k] for p in per])) for k in per[0]}


def fit_heads(
    net: FruitDetector,
    taps: list[torch.Tensor],
    boxes: Sequence[np.ndarray],
    epochs: int = 30,
    batch: int = 16,
    lr: float = 3e-3,
    seed: int = 0,
    progress: bool = True,
) -> list[list[dict[str, float]]]:
    """Fit each of ``net``'s heads in turn on cached backbone maps (:func:`cache_taps`), head ``i``
    from its own initial weights (drawn when ``net`` was built) with the batch order of
    ``seed + i``; the backbone is untouched.

    Args:
        net: the detector (its heads are fitted in place, each on its own loss).
        taps: the cached maps, one ``(N, C, h, w)`` tensor per level.
        boxes: per image ``(M, 4)`` fruit boxes in the cached images' px.
        epochs, batch, lr: AdamW with a one-cycle learning rate, per head.
        seed: the order of the batches.
        progress: one progress bar over every head, with the time left.

    Returns:
        Per head, the mean losses of each epoch.
    """
    cells = (taps[0].shape[-2], taps[0].shape[-1])
    targets = _targets(boxes, cells)
    steps = epochs * max(1, -(-len(boxes) // batch))
    bar = tqdm(total=steps * len(net.heads), desc="detector heads", unit="step", disable=not progress)
    net.eval()
    histories = []
    for i, head in enumerate(net.heads):
        gen = torch.Generator().manual_seed(seed + i)
        histories.append(_fit_head(head, taps, targets, epochs, batch, lr, gen, bar, f"{i + 1}/{len(net.heads)}"))
    bar.close()
    return histories


def _fit_head(
    head: Head,
    taps: list[torch.Tensor],
    targets: dict[str, torch.Tensor],
    epochs: int,
    batch: int,
    lr: float,
    gen: torch.Generator,
    bar: tqdm,
    label: str,
) -> list[dict[str, float]]:
    """One head's fit (:func:`fit_heads`), its batches drawn from ``gen``; the mean losses per epoch."""
    n = len(targets["mask"])
    opt = torch.optim.AdamW(head.parameters(), lr=lr, weight_decay=1e-4)
    sched = torch.optim.lr_scheduler.OneCycleLR(
        opt, max_lr=lr, total_steps=epochs * max(1, -(-n // batch)), pct_start=0.15
    )
    head.train()
    history = []
    for _ in range(epochs):
        order = torch.randperm(n, generator=gen)
        sums: dict[str, float] = {}
        for start in range(0, n, batch):
            idx = order[start : start + batch]
            losses = detector_loss(head([t[idx].float() for t in taps]), {k: v[idx] for k, v in targets.items()})
            opt.zero_grad()
            losses["total"].backward()
            opt.step()
            sched.step()
            for k, v in losses.items():
                sums[k] = sums.get(k, 0.0) + float(v.detach()) * len(idx) / n
            bar.update(1)
            bar.set_postfix(head=label, loss=f"{float(losses['total'].detach()):.3f}")
        history.append(sums)
    head.eval()
    return history


def predict(net: FruitDetector, images: Sequence[np.ndarray], batch: int = 4) -> np.ndarray:
    """``(N, 5, S / 8, S / 8)`` decoded outputs of same-size images (torch; the runtime uses ONNX)."""
    net.eval()
    outs = []
    with torch.no_grad():
        for start in range(0, len(images), batch):
            outs.append(net(_tensor(images[start : start + batch])).numpy())
    return np.concatenate(outs)


__all__ = ["STRIDE", "cache_taps", "fit_heads", "fit_square", "predict"]
