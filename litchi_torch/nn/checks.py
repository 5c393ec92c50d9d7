"""Input checks for tensors at the edge of every torch op: they come first and name what is expected."""

from __future__ import annotations

import torch

from litchi_torch.errors import InputError

__all__ = ["check_image_tensor"]


def check_image_tensor(
    x: object,
    channels: int | None = 3,
    min_size: int = 1,
    name: str = "image",
    unit_range: bool = True,
) -> torch.Tensor:
    """Check a ``(B, C, H, W)`` floating tensor; returns it unchanged.

    Args:
        x: the tensor.
        channels: the expected C, or ``None`` for any.
        min_size: the smallest allowed H and W (px).
        name: how the error messages call it.
        unit_range: also require values in [0, 1] (RGB images).

    Raises:
        InputError: not a tensor, wrong rank / channels / dtype, too small, NaN / inf, or out of range.
    """
    if not isinstance(x, torch.Tensor):
        raise InputError(f"{name} must be a torch.Tensor of shape (B, {channels or 'C'}, H, W), got {type(x).__name__}")
    if x.ndim != 4 or (channels is not None and x.shape[1] != channels):
        raise InputError(f"{name} must have shape (B, {channels or 'C'}, H, W), got {tuple(x.shape)}")
    if not x.is_floating_point():
        raise InputError(f"{name} must be a floating tensor (float32 RGB in [0, 1]), got {x.dtype}")
    if x.shape[-1] < min_size or x.shape[-2] < min_size:
        raise InputError(f"{name} is {x.shape[-1]}x{x.shape[-2]} px, smaller than the {min_size}x{min_size} window")
    # Value checks need data; under tracing / export they would freeze into the graph, so skip them.
    if not torch.jit.is_tracing() and not torch.compiler.is_compiling():
        v = x.detach()
        if not bool(torch.isfinite(v).all()):
            raise InputError(f"{name} contains NaN or inf values")
        if unit_range and v.numel() and (float(v.min()) < 0.0 or float(v.max()) > 1.0):
            raise InputError(f"{name} must hold values in [0, 1] (divide uint8 images by 255)")
    return x
