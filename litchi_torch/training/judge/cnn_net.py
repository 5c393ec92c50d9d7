"""The CNN judge's network and its fit (torch; the runtime runs it as ONNX, see
:mod:`~litchi_torch.recognition.judge.cnn`).

A small CNN: three 3x3 convolutions (24, 48, 96 channels), each followed by ReLU and 2x2 max
pooling, then a 64-unit hidden layer and five outputs per crop: a fruit logit, the circle
correction ``(dx, dy, ds)`` and the box's log aspect ``da``. About 0.15 M weights and 6 M
multiply-adds per 32x32 crop.

The fit minimises the logistic loss of the labels plus twice the smooth-L1 loss (beta 0.1) of the
corrections and :data:`ASPECT_WEIGHT` times that of the aspect, the latter two only on crops that
have a fruit to move to (``has_target``). Crops are flipped left-right and up-down at random (the
corrections' signs with them; a flip keeps the aspect), and with ``augment`` their colours and
sharpness are varied too (:func:`_photometric`). AdamW with a one-cycle learning rate, seeded: the
same samples give the same network.

Several networks fitted on the same crops from different seeds judge together as one
(:class:`CnnJudgeEnsemble`, ``litchi fit-judge --networks``): one ONNX graph whose output is the
mean of theirs, which evens out a single fit's draw of weights at the cost of one network's time
each.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np
import torch
import torch.nn.functional as F
from kornia.filters import gaussian_blur2d
from torch import nn

from litchi_torch.errors import InputError
from litchi_torch.recognition.judge.cnn import CHANNELS, CROP, INPUT, KNOWN_CHANNELS, OUTPUT
from litchi_torch.training.export import export_onnx

__all__ = [
    "ASPECT_WEIGHT",
    "BLUR_SIGMA",
    "COLOUR_JITTER",
    "CnnJudgeEnsemble",
    "CnnJudgeNet",
    "export_cnn_judge_net",
    "fit_cnn_judge_net",
]

#: Weight of the aspect's loss, beside the corrections' 2. The aspect is added on top, so that the
#: circle's own terms keep their weight: averaged in with them, it made the circles worse.
ASPECT_WEIGHT = 0.5
#: Photometric augmentation (``augment``): standard deviation of the log brightness, contrast and
#: per-channel (white balance) gains, the last at a third of it: photographs taken elsewhere, with
#: another camera or at another hour differ in all three from the ones a judge is fitted on.
COLOUR_JITTER = 0.15
#: ... and the largest Gaussian blur (crop px), given to half the crops: a fruit far smaller than the
#: working size is upsampled to it, and so softer than the fruit a judge is fitted on.
BLUR_SIGMA = 1.2


class CnnJudgeNet(nn.Module):
    """``(B, channels, CROP, CROP)`` crops -> ``(B, 5)``: fruit logit, dx, dy, ds, da.

    Args:
        width: channels of the first convolution (the others double it, then double again).
        size: the crop side (px), divisible by 8.
        channels: the crops' (:data:`~litchi_torch.recognition.judge.cnn.CHANNELS`; 4 as before the image's extent).
    """

    def __init__(self, width: int = 24, size: int = CROP, channels: int = CHANNELS) -> None:
        super().__init__()
        if size % 8 or width < 1:
            raise InputError(f"the crop side must be a multiple of 8 and the width positive, got {size}, {width}")
        w = width
        self.features = nn.Sequential(
            nn.Conv2d(channels, w, 3, padding=1),
            nn.ReLU(),
            nn.MaxPool2d(2),
            nn.Conv2d(w, 2 * w, 3, padding=1),
            nn.ReLU(),
            nn.MaxPool2d(2),
            nn.Conv2d(2 * w, 4 * w, 3, padding=1),
            nn.ReLU(),
            nn.MaxPool2d(2),
        )
        self.dense = nn.Sequential(nn.Flatten(), nn.Linear(4 * w * (size // 8) ** 2, 64), nn.ReLU(), nn.Linear(64, 5))

    @property
    def channels(self) -> int:
        """The channels of the crops it takes."""
        return self.features[0].in_channels

    def forward(self, crops: torch.Tensor) -> torch.Tensor:
        return self.dense(self.features(crops))


class CnnJudgeEnsemble(nn.Module):
    """Networks that take the same crops, judging as one: ``(B, C, CROP, CROP)`` -> ``(B, 5)``, the
    mean of their outputs. The logit's mean is that of the log-odds (a geometric mean of the odds),
    so one network sure of a crop outweighs another's doubt less than a mean of probabilities would
    let it; the corrections and log aspects are averaged as they are.

    Raises:
        InputError: no member, or members that take crops of different channels.
    """

    def __init__(self, members: Sequence[CnnJudgeNet]) -> None:
        super().__init__()
        if not members or len({m.channels for m in members}) != 1:
            raise InputError(
                "an ensemble needs at least one network, all taking the same crops, "
                f"got channels {[m.channels for m in members]}"
            )
        self.members = nn.ModuleList(members)

    @property
    def channels(self) -> int:
        """The channels of the crops it takes."""
        return self.members[0].channels

    def forward(self, crops: torch.Tensor) -> torch.Tensor:
        return torch.stack([m(crops) for m in self.members]).mean(0)


def _flip(crops: torch.Tensor, targets: torch.Tensor, generator: torch.Generator) -> tuple[torch.Tensor, torch.Tensor]:
    """Random left-right and up-down flips of a batch; a flip negates dx (or dy)."""
    crops, targets = crops.clone(), targets.clone()
    for dim, col in ((-1, 0), (-2, 1)):
        pick = torch.rand(len(crops), generator=generator) < 0.5
        crops[pick] = crops[pick].flip(dim)
        targets[pick, col] = -targets[pick, col]
    return crops, targets


def _photometric(crops: torch.Tensor, generator: torch.Generator) -> torch.Tensor:
    """Random brightness, contrast, white balance and blur of a batch's R, G, B (``(B, C, S, S)``;
    the map and the image's extent are kept). Clipped to [0, 1]; nothing moves, so the targets hold."""
    b = len(crops)
    rgb = crops[:, :3]

    def log_gain(*shape: int, std: float) -> torch.Tensor:
        return torch.randn(b, *shape, generator=generator) * std

    mean = rgb.mean((1, 2, 3), keepdim=True)
    rgb = (rgb - mean) * log_gain(1, 1, 1, std=COLOUR_JITTER).exp() + mean
    rgb = rgb * (log_gain(1, 1, 1, std=COLOUR_JITTER) + log_gain(3, 1, 1, std=COLOUR_JITTER / 3)).exp()
    sigma = (torch.rand(b, generator=generator) * BLUR_SIGMA).clamp_min(1e-3)  # a 0 px kernel divides by 0
    blurred = torch.rand(b, generator=generator) < 0.5
    if blurred.any():
        rgb[blurred] = gaussian_blur2d(rgb[blurred], (7, 7), sigma[blurred, None].expand(-1, 2).contiguous())
    return torch.cat([rgb.clamp(0, 1), crops[:, 3:]], 1)


def fit_cnn_judge_net(
    crops: np.ndarray,
    labels: np.ndarray,
    targets: np.ndarray,
    has_target: np.ndarray,
    epochs: int = 40,
    seed: int = 0,
    batch: int = 256,
    lr: float = 3e-3,
    augment: bool = False,
    progress: Callable[[str], None] | None = None,
) -> CnnJudgeNet:
    """Fit a :class:`CnnJudgeNet` on crops (:func:`~litchi_torch.recognition.judge.cnn.candidate_crops`).

    Args:
        crops: ``(N, C, CROP, CROP)`` float32, C = 5 (or 4, for a network as before the image's extent).
        labels: ``(N,)`` 1 for a fruit, 0 for none, or a target between (IoU-aware labels,
            :func:`~litchi_torch.training.judge.fit.soft_labels`); crops above 0 and below 1 must both occur.
        targets: ``(N, 4)`` corrections and aspects (:func:`~litchi_torch.recognition.judge.cnn.circle_targets`).
        has_target: ``(N,)`` bool, the crops whose correction is learned.
        epochs, seed, batch, lr: passes over the data, seed of the weights and the batches, batch
            size, peak learning rate.
        augment: vary each batch's colours and sharpness (:func:`_photometric`) beside the flips.
    """
    n = len(crops)
    if (
        crops.ndim != 4
        or crops.shape[1] not in KNOWN_CHANNELS
        or crops.shape[2:] != (CROP, CROP)
        or not len(labels) == len(targets) == len(has_target) == n
    ):
        raise InputError(
            f"need crops (N, {CHANNELS} or 4, {CROP}, {CROP}) with N labels, targets and flags, got {crops.shape}"
        )
    if np.shape(targets)[1:] != (4,):
        raise InputError(f"need (N, 4) targets (dx, dy, ds, da), got {np.shape(targets)}")
    y = np.asarray(labels, np.float32)
    if not np.all((y >= 0) & (y <= 1)):
        raise InputError("the judge's labels must be in [0, 1] (1 fruit, 0 none)")
    if not 0 < y.sum() < n:
        raise InputError("the judge needs crops that are fruit and crops that are not")
    if epochs < 1:
        raise InputError(f"need at least one epoch, got {epochs}")
    torch.manual_seed(seed)
    generator = torch.Generator().manual_seed(seed)
    net = CnnJudgeNet(channels=crops.shape[1])
    X, Y = torch.from_numpy(np.ascontiguousarray(crops, np.float32)), torch.from_numpy(y)
    T, M = torch.from_numpy(np.asarray(targets, np.float32)), torch.from_numpy(np.asarray(has_target, bool))
    steps = (n + batch - 1) // batch
    opt = torch.optim.AdamW(net.parameters(), lr / 1.5, weight_decay=1e-3)
    schedule = torch.optim.lr_scheduler.OneCycleLR(opt, lr, total_steps=epochs * steps)
    net.train()
    for epoch in range(epochs):
        order = torch.randperm(n, generator=generator)
        total = 0.0
        for start in range(0, n, batch):
            i = order[start : start + batch]
            x, t = _flip(X[i], T[i], generator)
            if augment:
                x = _photometric(x, generator)
            out = net(x)
            loss = F.binary_cross_entropy_with_logits(out[:, 0], Y[i])
            m = M[i]
            if m.any():
                loss = loss + 2.0 * F.smooth_l1_loss(out[m, 1:4], t[m, :3], beta=0.1)
                loss = loss + ASPECT_WEIGHT * F.smooth_l1_loss(out[m, 4], t[m, 3], beta=0.1)
            opt.zero_grad()
            loss.backward()
            opt.step()
            schedule.step()
            total += float(loss.detach()) * len(i)
        if progress:
            progress(f"CNN judge epoch {epoch + 1}/{epochs}: loss {total / n:.4f}")
    return net.eval()


def export_cnn_judge_net(net: CnnJudgeNet | CnnJudgeEnsemble) -> bytes:
    """The network (or ensemble) as ONNX bytes, batch dynamic (input ``crops``, output ``out``)."""
    return export_onnx(
        net,
        torch.zeros(2, net.channels, CROP, CROP),
        input_name=INPUT,
        output_names=[OUTPUT],
        dynamic_hw=False,
        dynamic_batch=True,
    )
