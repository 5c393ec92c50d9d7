"""The feature extractor: RGB pixels to the ten standardised features on a strided grid.

One operator serves training and inference (DESIGN.md section 3): a training patch's feature is the
value of this module's map at the patch's centre cell (:meth:`FeatureExtractor.patch_features`), and
a whole image's feature map is the same module applied to the whole image.
"""

from __future__ import annotations

import torch

from litchi_torch.config import FeatureConfig
from litchi_torch.errors import InputError
from litchi_torch.feature_maps import FEATURE_NAMES
from litchi_torch.features.colour import colour_window_means
from litchi_torch.features.normalise import IlluminationNorm
from litchi_torch.features.pooling import patch_cell_index
from litchi_torch.features.texture import TamuraTexture
from litchi_torch.nn.checks import check_image_tensor

__all__ = ["FEATURE_NAMES", "FeatureExtractor"]


class FeatureExtractor(torch.nn.Module):
    """``(B, 3, H, W)`` RGB in [0, 1] to ``(B, 10, ceil(H/s), ceil(W/s))`` standardised features.

    Channels follow :data:`FEATURE_NAMES`. Cell ``(i, j)`` summarises the ``window x window``
    neighbourhood centred at :func:`~litchi_torch.features.pooling.cell_centre` ``(i)``,
    ``cell_centre(j)``: the texture over all of it, the colour over its central ``colour_window``
    px (ours; the paper takes both over the 40x40 window). A fruit half the expected size fills a
    quarter of the 40x40 window, so its mean colour there reads as leaf; the central 16x16 is
    fruit, while the texture statistics still get the whole window they need. The
    standardisation statistics are buffers fitted on training patches
    (:meth:`fit_standardisation`), so an exported graph takes raw pixels.

    Args:
        cfg: the feature configuration (window, stride, Tamura parameters, normalisation).

    Example:
        >>> from litchi_torch.config import FeatureConfig
        >>> fx = FeatureExtractor(FeatureConfig())
        >>> fx(torch.rand(1, 3, 48, 64)).shape
        torch.Size([1, 10, 12, 16])
    """

    def __init__(self, cfg: FeatureConfig | None = None) -> None:
        super().__init__()
        self.cfg = cfg or FeatureConfig()
        self.window, self.stride = self.cfg.window, self.cfg.stride
        self.normalise = IlluminationNorm(self.cfg.illumination_norm, self.window)
        self.texture = TamuraTexture(self.cfg)
        self.register_buffer("mean", torch.zeros(len(FEATURE_NAMES)))
        self.register_buffer("std", torch.ones(len(FEATURE_NAMES)))

    def raw(self, rgb: torch.Tensor) -> torch.Tensor:
        """Unstandardised features ``(B, 10, h, w)`` (colour in its own units, texture as defined)."""
        check_image_tensor(rgb, 3, min_size=self.window, name="rgb")
        rgb = self.normalise(rgb)
        colour = colour_window_means(rgb, self.cfg.colour_window, self.stride)
        # Grey = mean of R, G, B, as two adds: onnxruntime's ReduceMean over channels is slower.
        texture = self.texture((rgb[:, 0:1] + rgb[:, 1:2] + rgb[:, 2:3]) * (1.0 / 3.0))
        return torch.cat([colour, texture], dim=1)

    def standardise(self, raw: torch.Tensor) -> torch.Tensor:
        """Apply the fitted statistics to raw features ``(B, 10, ...)``."""
        shape = (1, -1) + (1,) * (raw.ndim - 2)
        return (raw - self.mean.view(shape)) / self.std.view(shape)

    def forward(self, rgb: torch.Tensor) -> torch.Tensor:
        return self.standardise(self.raw(rgb))

    @torch.no_grad()
    def fit_standardisation(self, raw: torch.Tensor) -> None:
        """Fit mean and std on raw patch features ``(N, 10)`` (std floored at 1e-6 for constant features)."""
        if raw.ndim != 2 or raw.shape[1] != len(FEATURE_NAMES) or raw.shape[0] < 2:
            raise InputError(
                f"standardisation needs raw features of shape (N >= 2, {len(FEATURE_NAMES)}), got {tuple(raw.shape)}"
            )
        self.mean.copy_(raw.mean(dim=0))
        self.std.copy_(raw.std(dim=0).clamp_min(1e-6))

    @property
    def context_px(self) -> int:
        """Pixels beyond the window that a cell's features read: the largest coarseness scale 2^k,
        rounded up to a multiple of the stride. A patch with this much context on every side gives
        exactly its whole-image feature at its centre cell."""
        reach = 2**self.cfg.coarseness_max_k
        return -(-reach // self.stride) * self.stride

    def patch_features(
        self, patches: torch.Tensor, neighbourhood: bool = False, raw: bool = False, context: int = 0
    ) -> torch.Tensor:
        """Features of ``window x window`` patches: the map's value at each patch's centre cell.

        Args:
            patches: ``(N, 3, window + 2 context, window + 2 context)`` RGB in [0, 1].
            neighbourhood: return the 3x3 cells around the centre, ``(N, 10, 3, 3)`` (the BP net's
                input, section 2.4.2), instead of the centre cell ``(N, 10)``.
            raw: skip the standardisation (to fit it).
            context: px of surroundings around each patch, a multiple of the stride. With
                :attr:`context_px` of it the result equals the whole-image map at the patch centre;
                without, the texture near the patch border sees repeated edge pixels instead.
        """
        side = self.window + 2 * context
        if context % self.stride:
            raise InputError(f"patch context ({context} px) must be a multiple of the stride ({self.stride})")
        check_image_tensor(patches, 3, min_size=self.window, name="patches")
        if patches.shape[-1] != side or patches.shape[-2] != side:
            raise InputError(
                f"patches must be {side}x{side} px ({self.window} + 2 x {context} context), "
                f"got {tuple(patches.shape[-2:])}"
            )
        maps = self.raw(patches) if raw else self(patches)
        c = patch_cell_index(self.window, self.stride) + context // self.stride
        if not neighbourhood:
            return maps[:, :, c, c]
        if maps.shape[-1] < 3:
            raise InputError("the 3x3 neighbourhood needs a window of at least 3 strides")
        lo = min(max(c - 1, 0), maps.shape[-1] - 3)
        return maps[:, :, lo : lo + 3, lo : lo + 3]
