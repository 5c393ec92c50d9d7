"""Clustered-fruit categories (paper sections 2.3 and 2.4.4).

Fruit whose circle centres are closer than the cluster distance (40 px, the mean fruit diameter) are
linked (recognised fruit at ``recognition.clusters.link_distance_px``, 44 px: their centres scatter by a
few px, so two touching fruit 38 px apart can read 42); each connected group of linked fruit is one
cluster: one fruit is category ``A`` (single), two are ``B`` (two clustered), three or more are ``C``
(multiple clustered). A cluster's label is the
union box of its members' labels, and its centre is the intersection of that box's diagonals (the
point the stereo stage matches and triangulates, section 2.5).

Which labels (``recognition.clusters.label_source``): the paper's are the members' circle squares
(``circle``; with a CNN judge's aspect, its box of that shape around the circle); ``mask`` takes
the boxes of the mask pixels each member owns, which find a member's pixels beyond its circle;
``union`` (ours, the default) takes both, as the circle also covers the part of a fruit that a
leaf hides. The box of what is seen (the mask boxes) is kept beside it as ``seen_box``: the stereo
stage matches that, since the hidden part looks different in the other view.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from litchi_torch.errors import InputError
from litchi_torch.recognition.circles import Circle
from litchi_torch.recognition.labels import fruit_labels

__all__ = ["Cluster", "link_components", "category_of", "cluster_fruit"]


@dataclass(frozen=True)
class Cluster:
    """One cluster of fruit.

    Attributes:
        category: ``"A"`` (1 fruit), ``"B"`` (2) or ``"C"`` (3 or more).
        members: indices of its fruit in the circle list it was built from, ascending.
        box: union of the members' labels ``(x1, y1, x2, y2)`` (px).
        seen_box: union of the members' mask boxes (their circle squares where they have none),
            or ``None`` when it is ``box``.
    """

    category: str
    members: tuple[int, ...]
    box: tuple[float, float, float, float]
    seen_box: tuple[float, float, float, float] | None = None

    @property
    def seen(self) -> tuple[float, float, float, float]:
        """The box of what is seen of the cluster (``seen_box``, else ``box``)."""
        return self.box if self.seen_box is None else self.seen_box

    @property
    def centre(self) -> tuple[float, float]:
        """Intersection of the box diagonals ``(x, y)`` (px)."""
        x1, y1, x2, y2 = self.box
        return ((x1 + x2) / 2.0, (y1 + y2) / 2.0)

    def to_dict(self) -> dict[str, object]:
        """JSON-able form: ``{"category", "members", "box", "centre"}``."""
        return {
            "category": self.category,
            "members": list(self.members),
            "box": list(self.box),
            "centre": list(self.centre),
        }


def category_of(size: int) -> str:
    """The paper's category of a cluster of ``size`` fruit: 1 -> A, 2 -> B, 3+ -> C."""
    if size < 1:
        raise InputError(f"a cluster has at least one fruit, got {size}")
    return "A" if size == 1 else "B" if size == 2 else "C"


def link_components(points: np.ndarray, distance: float) -> np.ndarray:
    """Connected components of the graph linking points closer than ``distance``.

    Args:
        points: ``(N, 2)`` centres (px).
        distance: link distance (px); strictly closer points are linked (section 2.4.4).

    Returns:
        ``int64 (N,)`` component labels ``0..K-1``, numbered in order of each component's first point.
    """
    p = np.asarray(points, np.float64).reshape(-1, 2)
    n = len(p)
    if not np.isfinite(p).all():
        raise InputError("cluster centres contain NaN or inf values")
    parent = np.arange(n)

    def root(i: int) -> int:
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = int(parent[i])
        return i

    d2 = ((p[:, None, :] - p[None, :, :]) ** 2).sum(-1)
    for i, j in zip(*np.nonzero(np.triu(d2 < distance * distance, 1))):
        ri, rj = root(int(i)), root(int(j))
        if ri != rj:
            parent[max(ri, rj)] = min(ri, rj)
    roots = np.array([root(i) for i in range(n)], np.int64)
    _, labels = np.unique(roots, return_inverse=True)
    return labels.astype(np.int64)


def cluster_fruit(
    circles: Sequence[Circle], image_size: tuple[int, int], distance: float, labels: str = "mask"
) -> list[Cluster]:
    """Group fruit circles into clusters A / B / C (section 2.4.4).

    Args:
        circles: the (fused) fruit circles.
        image_size: ``(H, W)`` (labels are clipped to it).
        distance: link distance (px): ``cfg.px(cfg.synthetic.cluster_distance_px)``, the paper's
            rule, for truth; ``cfg.px(cfg.recognition.clusters.link_distance_px)`` for recognised fruit.
        labels: the members' labels the box is the union of (``recognition.clusters.label_source``):
            ``mask`` (each circle's ``box``: its mask extent where set, else its square),
            ``circle`` (the squares, or the boxes of a CNN judge's aspect) or ``union`` (both).

    Returns:
        clusters ordered by their first member.
    """
    if labels not in ("mask", "circle", "union"):
        raise InputError(f"cluster labels must be 'mask', 'circle' or 'union', got {labels!r}")
    if not circles:
        return []
    seen = fruit_labels(circles, image_size)
    squares = (
        None if labels == "mask" else fruit_labels([dataclasses.replace(c, extent=None) for c in circles], image_size)
    )
    groups = link_components(np.array([(c.x, c.y) for c in circles]), distance)
    out = []
    for k in range(int(groups.max()) + 1):
        idx = np.nonzero(groups == k)[0]
        seen_box = _union(seen[idx])
        if squares is None:
            box = seen_box
        else:
            box = _union(squares[idx] if labels == "circle" else np.concatenate([seen[idx], squares[idx]]))
        out.append(
            Cluster(category_of(len(idx)), tuple(int(i) for i in idx), box, None if seen_box == box else seen_box)
        )
    return out


def _union(boxes: np.ndarray) -> tuple[float, float, float, float]:
    """The box around ``(N, 4)`` boxes."""
    return (float(boxes[:, 0].min()), float(boxes[:, 1].min()), float(boxes[:, 2].max()), float(boxes[:, 3].max()))
