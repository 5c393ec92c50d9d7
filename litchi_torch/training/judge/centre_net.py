"""The centre map's network and its fit (torch; the runtime runs it as ONNX, see
:mod:`~litchi_torch.recognition.judge.centres`).

A small fully convolutional network: 3x3 convolutions of 16, 32 and 48 channels (:data:`WIDTH`
and twice and three times it) at strides 2, 2 and 2 (to 1/8), two more of 48 at 1/8 (the first
dilated by 2), then upsampled to 1/4 and added to a 1x1 projection of the 1/4 features, and a 1x1
convolution to five outputs per cell. Its receptive field is 63 working px, a fruit (40 px) and
its surroundings; about 0.06 M weights and 0.43 G multiply-adds on a 640x480 working image.

The fit minimises CenterNet's penalty-reduced focal loss of the centre heat map (Zhou et al.,
"Objects as Points", 2019: ``alpha`` 2, ``beta`` 4, normalised by the number of fruit) plus the
L1 loss of the offsets and log sizes on the centre cells. It trains on random crops of the
working images (:data:`CROP_PX`), flipped left-right and up-down at random (the offsets' signs
with them). AdamW with a one-cycle learning rate, seeded: the same images give the same network.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from litchi_torch.errors import InputError
from litchi_torch.recognition.judge.centres import INPUT, OUTPUT, PAD, STRIDE, centre_targets, map_input
from litchi_torch.training.export import export_onnx

__all__ = ["CROP_PX", "CentreNet", "centre_loss", "export_centre_net", "fit_centre_net"]

#: Side of the training crops (working px), a multiple of
#: :data:`~litchi_torch.recognition.judge.centres.PAD`.
CROP_PX = 192
#: Weight of the offsets' and sizes' L1 loss beside the heat map's.
REGRESS_WEIGHT = 1.0
#: Channels of the first convolution, and passes over the images: wider or longer fits found no
#: more fruit, and a wider one fitted on a few images can learn none at all.
WIDTH, EPOCHS = 16, 30


class CentreNet(nn.Module):
    """``(B, 4, H, W)`` (H, W multiples of 8) -> ``(B, 5, H / 4, W / 4)``: centre logit, ox, oy, sw, sh.

    Args:
        width: channels of the first convolution (then twice and three times it).
    """

    def __init__(self, width: int = WIDTH) -> None:
        super().__init__()
        if width < 1:
            raise InputError(f"the width must be positive, got {width}")
        w = width
        self.down4 = nn.Sequential(nn.Conv2d(4, w, 3, 2, 1), nn.ReLU(), nn.Conv2d(w, 2 * w, 3, 2, 1), nn.ReLU())
        self.down8 = nn.Sequential(
            nn.Conv2d(2 * w, 3 * w, 3, 2, 1),
            nn.ReLU(),
            nn.Conv2d(3 * w, 3 * w, 3, 1, 2, dilation=2),
            nn.ReLU(),
            nn.Conv2d(3 * w, 3 * w, 3, 1, 1),
            nn.ReLU(),
        )
        self.skip = nn.Conv2d(2 * w, 3 * w, 1)
        self.out = nn.Conv2d(3 * w, 5, 1)
        # A prior of few centres, as in CenterNet: the heat map starts near 0.01 everywhere.
        nn.init.constant_(self.out.bias[:1], -4.6)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        quarter = self.down4(x)
        deep = F.interpolate(self.down8(quarter), scale_factor=2.0, mode="bilinear", align_corners=False)
        return self.out(F.relu(deep + self.skip(quarter)))


def centre_loss(out: torch.Tensor, heat: torch.Tensor, regress: torch.Tensor, centre: torch.Tensor) -> torch.Tensor:
    """The fit's loss for a batch: ``out (B, 5, h, w)``, targets ``heat (B, h, w)``, ``regress (B, 4,
    h, w)`` and ``centre (B, h, w)`` bool (:func:`~litchi_torch.recognition.judge.centres.centre_targets`).

    Focal: ``-(1 - p)^2 log p`` on centre cells, ``-(1 - heat)^4 p^2 log(1 - p)`` elsewhere, summed
    and divided by the number of centres (at least 1); plus :data:`REGRESS_WEIGHT` times the mean
    L1 error of the regression on the centre cells.
    """
    z = out[:, 0]
    p = torch.sigmoid(z)
    pos = centre.to(z.dtype)
    focal = -(pos * (1 - p) ** 2 * F.logsigmoid(z) + (1 - pos) * (1 - heat) ** 4 * p**2 * F.logsigmoid(-z)).sum()
    n = centre.sum().clamp_min(1)
    loss = focal / n
    if centre.any():
        mask = centre[:, None].expand_as(regress)
        loss = loss + REGRESS_WEIGHT * (out[:, 1:][mask] - regress[mask]).abs().sum() / (4 * n)
    return loss


def _targets(
    boxes: np.ndarray, shape: tuple[int, int], diameter_px: float
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    heat, regress, centre = centre_targets(boxes, shape, diameter_px)
    return torch.from_numpy(heat), torch.from_numpy(regress), torch.from_numpy(centre)


def _crop(x: np.ndarray, boxes: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """A random :data:`CROP_PX` square of a padded input ``(4, H, W)`` (zero-padded further where it
    is smaller) and the boxes moved with it; its corner lies on the map's cells."""
    _, H, W = x.shape
    out = np.zeros((4, CROP_PX, CROP_PX), np.float32)
    y0 = int(rng.integers(0, max(1, (H - CROP_PX) // STRIDE + 1))) * STRIDE
    x0 = int(rng.integers(0, max(1, (W - CROP_PX) // STRIDE + 1))) * STRIDE
    part = x[:, y0 : y0 + CROP_PX, x0 : x0 + CROP_PX]
    out[:, : part.shape[1], : part.shape[2]] = part
    return out, boxes - (x0, y0, x0, y0)


def _flip(x: np.ndarray, boxes: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Random left-right and up-down flips of a crop ``(4, S, S)`` and its boxes (pixel centres at
    integers: ``x -> S - 1 - x``)."""
    s = x.shape[-1] - 1
    if rng.random() < 0.5:
        x, boxes = x[:, :, ::-1], np.column_stack([s - boxes[:, 2], boxes[:, 1], s - boxes[:, 0], boxes[:, 3]])
    if rng.random() < 0.5:
        x, boxes = x[:, ::-1], np.column_stack([boxes[:, 0], s - boxes[:, 3], boxes[:, 2], s - boxes[:, 1]])
    return np.ascontiguousarray(x), boxes


def fit_centre_net(
    images: Sequence[tuple[np.ndarray, np.ndarray, np.ndarray]],
    diameter_px: float,
    epochs: int = EPOCHS,
    crops_per_image: int = 4,
    width: int = WIDTH,
    seed: int = 0,
    batch: int = 16,
    lr: float = 3e-3,
    progress: Callable[[str], None] | None = None,
) -> CentreNet:
    """Fit a :class:`CentreNet` on working images with their true fruit.

    Args:
        images: ``(work uint8 (H, W, 3), union (H, W), boxes (N, 4))`` per image, in working px.
        diameter_px: the working fruit diameter the sizes are relative to.
        epochs, crops_per_image, width, seed, batch, lr: passes, random crops of each image per
            pass, the network's width (:class:`CentreNet`), seed of the weights and the crops, batch
            size, peak learning rate.
    """
    if not images or not any(len(b) for _, _, b in images):
        raise InputError("the centre map needs images with fruit")
    if epochs < 1 or crops_per_image < 1:
        raise InputError(f"need at least one epoch and one crop per image, got {epochs}, {crops_per_image}")
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    inputs = [
        (map_input(work, union)[0], np.asarray(boxes, np.float64).reshape(-1, 4)) for work, union, boxes in images
    ]
    net = CentreNet(width)
    n = len(inputs) * crops_per_image
    steps = -(-n // batch)
    opt = torch.optim.AdamW(net.parameters(), lr / 1.5, weight_decay=1e-3)
    schedule = torch.optim.lr_scheduler.OneCycleLR(opt, lr, total_steps=epochs * steps)
    net.train()
    for epoch in range(epochs):
        order = rng.permutation(n) // crops_per_image
        total = 0.0
        for start in range(0, n, batch):
            xs, targets = [], []
            for k in order[start : start + batch]:
                x, boxes = _flip(*_crop(*inputs[k], rng), rng)
                xs.append(torch.from_numpy(x))
                targets.append(_targets(boxes, (CROP_PX, CROP_PX), diameter_px))
            heat, regress, centre = (torch.stack(t) for t in zip(*targets))
            loss = centre_loss(net(torch.stack(xs)), heat, regress, centre)
            opt.zero_grad()
            loss.backward()
            opt.step()
            schedule.step()
            total += float(loss.detach()) * len(xs)
        if progress:
            progress(f"centre map epoch {epoch + 1}/{epochs}: loss {total / n:.4f}")
    return net.eval()


def export_centre_net(net: CentreNet) -> bytes:
    """The network as ONNX bytes, image size dynamic (input ``image``, output ``centres``)."""
    return export_onnx(
        net, torch.zeros(1, 4, 8 * PAD, 8 * PAD), input_name=INPUT, output_names=[OUTPUT], dynamic_hw=True, min_size=PAD
    )
