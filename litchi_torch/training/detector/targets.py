"""What the detector learns from each image's fruit boxes, and the loss that compares them.

Each fruit puts a Gaussian peak of height 1 on the cell of its centre, with a spread of a sixth of
its size in cells (at least half a cell), so that near misses cost less than far ones; the cell of
its centre also learns its size (log width and height, in cells) and where in the cell the centre
lies. The centre map is scored with the penalty-reduced focal loss of CenterNet (Zhou et al. 2019;
alpha 2, beta 4), normalised by the number of fruit; sizes and offsets with an L1 loss on the
centre cells only.
"""

from __future__ import annotations

import numpy as np
import torch

from litchi_torch.training.detector.net import STRIDE

#: Focal-loss exponents (CenterNet's).
ALPHA, BETA = 2.0, 4.0


def centre_targets(boxes: np.ndarray, cells: tuple[int, int]) -> dict[str, np.ndarray]:
    """Training targets of one image.

    Args:
        boxes: ``(N, 4)`` fruit boxes ``(x1, y1, x2, y2)`` in input px.
        cells: ``(h, w)`` of the output grid (the input size / :data:`STRIDE`).

    Returns:
        ``heat`` ``(h, w)`` float32 in [0, 1]; ``size`` ``(2, h, w)`` float32 log width and height
        in cells; ``offset`` ``(2, h, w)`` float32 in [0, 1); ``mask`` ``(h, w)`` bool, the centre
        cells (the larger fruit keeps a cell two centres share).
    """
    h, w = cells
    heat = np.zeros((h, w), np.float32)
    size = np.zeros((2, h, w), np.float32)
    offset = np.zeros((2, h, w), np.float32)
    mask = np.zeros((h, w), bool)
    boxes = np.asarray(boxes, np.float64).reshape(-1, 4)
    sides = (boxes[:, 2:] - boxes[:, :2]) / STRIDE
    order = np.argsort(sides.prod(1))  # small first: a larger fruit overwrites a shared cell
    ys, xs = np.mgrid[0:h, 0:w]
    for k in order:
        bw, bh = sides[k]
        if bw <= 0 or bh <= 0:
            continue
        cx, cy = (boxes[k, 0] + boxes[k, 2]) / 2 / STRIDE, (boxes[k, 1] + boxes[k, 3]) / 2 / STRIDE
        j, i = int(np.clip(np.floor(cx), 0, w - 1)), int(np.clip(np.floor(cy), 0, h - 1))
        sigma = max(0.5, (bw + bh) / 12.0)
        heat = np.maximum(heat, np.exp(-((xs - j) ** 2 + (ys - i) ** 2) / (2 * sigma**2)).astype(np.float32))
        size[:, i, j] = np.log([bw, bh])
        offset[:, i, j] = np.clip([cx - j, cy - i], 0.0, 1.0 - 1e-6)
        mask[i, j] = True
    heat[mask] = 1.0
    return {"heat": heat, "size": size, "offset": offset, "mask": mask}


def focal_loss(logits: torch.Tensor, heat: torch.Tensor) -> torch.Tensor:
    """CenterNet's penalty-reduced focal loss, summed over the cells and divided by the number of
    centres (at least 1).

    Args:
        logits: ``(B, 1, h, w)`` centre logits.
        heat: ``(B, 1, h, w)`` targets in [0, 1], exactly 1 at the centres.
    """
    p = torch.sigmoid(logits)
    log_p, log_q = torch.nn.functional.logsigmoid(logits), torch.nn.functional.logsigmoid(-logits)
    centre = heat >= 1.0
    pos = ((1 - p) ** ALPHA * log_p)[centre].sum()
    neg = ((1 - heat) ** BETA * p**ALPHA * log_q)[~centre].sum()
    return -(pos + neg) / centre.sum().clamp(min=1)


def detector_loss(raw: torch.Tensor, targets: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """The losses of a batch: ``centre`` (focal), ``size`` and ``offset`` (L1 on the centre cells)
    and their sum ``total``.

    Args:
        raw: ``(B, 5, h, w)`` the head's raw outputs.
        targets: batched :func:`centre_targets` as tensors (``heat`` ``(B, h, w)``, ``size`` and
            ``offset`` ``(B, 2, h, w)``, ``mask`` ``(B, h, w)``).
    """
    centre = focal_loss(raw[:, :1], targets["heat"][:, None])
    mask = targets["mask"][:, None].expand(-1, 2, -1, -1)
    n = targets["mask"].sum().clamp(min=1)
    size = (raw[:, 1:3] - targets["size"]).abs()[mask].sum() / n
    offset = (torch.sigmoid(raw[:, 3:5]) - targets["offset"]).abs()[mask].sum() / n
    return {"centre": centre, "size": size, "offset": offset, "total": centre + size + offset}
