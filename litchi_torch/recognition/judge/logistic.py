"""The logistic judge of candidate circles: a logistic regression over 14 numbers per candidate.

The searches order their circles by the edges alone, and the blobs' rim test knows the rim alone.
The logistic judge weighs the rim, the classifiers' maps inside the disk, the edge contrast, the
size and the search that found a circle together (:func:`candidate_features`). The masks take the
candidates most likely first, and only those at or above its threshold; the rest of the chain is
unchanged, and a fruit's score is its candidate's probability. It can keep or drop a candidate but
not move it (the CNN judge, :mod:`~litchi_torch.recognition.judge.cnn`, does both). numpy only; the
fit is :mod:`litchi_torch.training.judge.logistic`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from litchi_torch.errors import BundleError, InputError
from litchi_torch.numeric import sigmoid
from litchi_torch.recognition.candidates import SOURCES, CandidateSet, rim_supports
from litchi_torch.recognition.circles import circle_fill
from litchi_torch.recognition.judge.cnn import RADIUS_MIN_BEFORE, REGION_THRESHOLD_BEFORE, read_candidate_search

__all__ = [
    "FEATURES",
    "LogisticJudge",
    "candidate_features",
]

#: The candidate's numbers, in column order (see :func:`candidate_features`).
FEATURES = (
    "rim_4",
    "rim_8",
    "rim_16",
    "fill_max",
    "fill_mean",
    "prob_max",
    "prob_mean",
    "contrast",
    "log_size",
    "log_size_sq",
    "coarse",
    "fine",
    "blob",
    "rank",
)
#: Outward falls (0..255 levels per px) at which the rim share is read.
_RIM_DROPS = (4.0, 8.0, 16.0)
#: Points where the maps are read, in radii from the centre: the centre and four at half a radius.
_PROBE = ((0.0, 0.0), (0.5, 0.0), (-0.5, 0.0), (0.0, 0.5), (0.0, -0.5))
#: Radii (in the candidate's radius) of the inner and outer rings of the contrast, 16 samples each.
_RINGS = (0.5, 1.3)
_RING_SAMPLES = 16


def _sample(image: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """``image`` at the nearest pixels of ``(x, y)`` (same shapes), clamped to the image."""
    h, w = image.shape
    return image[np.clip(np.rint(y).astype(np.int64), 0, h - 1), np.clip(np.rint(x).astype(np.int64), 0, w - 1)]


def candidate_features(
    cands: CandidateSet, maps: Sequence[np.ndarray], threshold: float, radius_px: float
) -> np.ndarray:
    """``float64 (N, 14)``: the numbers the logistic judge reads, columns as in :data:`FEATURES`.

    - ``rim_4``, ``rim_8``, ``rim_16``: :func:`~litchi_torch.recognition.candidates.rim_support` at
      falls of 4, 8 and 16 levels per px of the blurred edge channel;
    - ``fill_max``, ``fill_mean``: the share of the disk where a map exceeds ``threshold``, best and
      mean over the maps;
    - ``prob_max``, ``prob_mean``: a map's mean at the centre and four points half a radius out,
      best and mean over the maps;
    - ``contrast``: the edge channel's mean on a ring at 0.5 r minus that at 1.3 r, over 255;
    - ``log_size``, ``log_size_sq``: ``log(r / radius_px)`` and its square;
    - ``coarse``, ``fine``, ``blob``: which search found it (one-hot,
      :data:`~litchi_torch.recognition.candidates.SOURCES`);
    - ``rank``: its place in that search's list, 0 to just under 1.

    Args:
        cands: the candidates (:func:`~litchi_torch.recognition.candidates.candidate_set`).
        maps: the fruit probability maps in use, each ``(H, W)`` in [0, 1] at the candidates' pixels.
        threshold: a map's fruit threshold (``classifiers.probability_threshold``).
        radius_px: the expected fruit radius at these pixels (px), > 0.
    """
    if not len(maps) or radius_px <= 0:
        raise InputError(
            f"candidate features need at least one map and a positive radius, got {len(maps)} maps, {radius_px} px"
        )
    xyr = cands.xyr.reshape(-1, 3)
    x, y, r = xyr[:, 0], xyr[:, 1], xyr[:, 2]
    cols = list(rim_supports(cands.channel, xyr, _RIM_DROPS).T)
    fills = np.stack([circle_fill(xyr, (m > threshold).astype(np.uint8)) for m in maps])
    probs = np.stack([np.mean([_sample(m, x + dx * r, y + dy * r) for dx, dy in _PROBE], axis=0) for m in maps])
    a = np.linspace(0.0, 2.0 * math.pi, _RING_SAMPLES, endpoint=False)
    channel = cands.channel.astype(np.float64)
    ring = [
        _sample(channel, x[:, None] + s * r[:, None] * np.cos(a), y[:, None] + s * r[:, None] * np.sin(a)).mean(1)
        for s in _RINGS
    ]
    log_size = np.log(r / radius_px)
    onehot = [cands.source == k for k in range(len(SOURCES))]
    cols += [
        fills.max(0),
        fills.mean(0),
        probs.max(0),
        probs.mean(0),
        (ring[0] - ring[1]) / 255.0,
        log_size,
        log_size**2,
        *onehot,
        cands.rank,
    ]
    return np.column_stack(cols).astype(np.float64).reshape(-1, len(FEATURES))


@dataclass(frozen=True)
class LogisticJudge:
    """A fitted logistic regression over :data:`FEATURES`, standardised.

    Attributes:
        mean, scale: per-feature standardisation (``(X - mean) / scale``).
        weights, bias: the model on the standardised features.
        threshold: candidates below this probability are no fruit, in [0, 1).
        region_threshold, radius_min_px: its candidates are searched where the union of the maps
            exceeds this, from this radius (px at a 40 px fruit), as when it was fitted
            (:data:`~litchi_torch.recognition.judge.cnn.REGION_THRESHOLD_BEFORE` when not recorded).
        summary: what it was fitted on (counts, options), for the record.
    """

    mean: tuple[float, ...]
    scale: tuple[float, ...]
    weights: tuple[float, ...]
    bias: float
    threshold: float
    region_threshold: float = REGION_THRESHOLD_BEFORE
    radius_min_px: float = RADIUS_MIN_BEFORE
    summary: dict[str, Any] = field(default_factory=dict)

    def probability(self, features: np.ndarray) -> np.ndarray:
        """``(N,)`` probability that each candidate is a fruit (IoU >= 0.5 with one)."""
        z = ((np.asarray(features, np.float64) - self.mean) / self.scale) @ np.asarray(self.weights) + self.bias
        return sigmoid(z)

    def order(self, features: np.ndarray) -> np.ndarray:
        """Indices of the candidates at or above the threshold, most likely first (ties keep order)."""
        p = self.probability(features)
        idx = np.argsort(-p, kind="stable")
        return idx[p[idx] >= self.threshold]

    def to_dict(self) -> dict[str, Any]:
        return {
            "features": list(FEATURES),
            "mean": list(self.mean),
            "scale": list(self.scale),
            "weights": list(self.weights),
            "bias": self.bias,
            "threshold": self.threshold,
            "region_threshold": self.region_threshold,
            "radius_min_px": self.radius_min_px,
            "summary": self.summary,
        }

    @classmethod
    def from_dict(cls, data: Any, source: str = "judge") -> LogisticJudge:
        """Raises ``BundleError`` when ``data`` is not a logistic judge of this version's features."""
        try:
            if list(data["features"]) != list(FEATURES):
                raise BundleError(f"{source} was fitted on other candidate features; refit it with `litchi fit-judge`")
            n = len(FEATURES)
            mean, scale, weights = (tuple(float(v) for v in data[k]) for k in ("mean", "scale", "weights"))
            if not len(mean) == len(scale) == len(weights) == n or min(scale) <= 0:
                raise BundleError(f"{source} needs {n} means, positive scales and weights")
            threshold, search = float(data["threshold"]), read_candidate_search(data, source)
            if not 0 <= threshold < 1:
                raise BundleError(f"{source} threshold must be in [0, 1), got {threshold}")
            return cls(mean, scale, weights, float(data["bias"]), threshold, *search, dict(data.get("summary", {})))
        except (KeyError, TypeError, ValueError) as err:
            raise BundleError(f"{source} is not a logistic judge ({err}); refit it with `litchi fit-judge`") from None
