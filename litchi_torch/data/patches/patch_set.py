"""Labelled patches (:class:`PatchSet`) and their two files: a PNG grid, and a JSON of labels and sources.

The set is what the classifiers are fitted on. :meth:`PatchSet.save` writes it for inspection and
reuse and :meth:`PatchSet.load` reads it back exactly; a checksum in the JSON ties the two files
together.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from litchi_torch.errors import DataError
from litchi_torch.io import read_image, read_json, write_image, write_json
from litchi_torch.numeric import file_sha256

FRUIT, BACKGROUND = 1, 0
#: Patches per row of the PNG grid written by :meth:`PatchSet.save`.
GRID_COLUMNS = 20


_FORMAT = "litchi_patches"
_VERSION = 1


@dataclass(frozen=True)
class PatchSource:
    """Where a patch came from.

    Attributes:
        image: the image path.
        box: the crop ``(x1, y1, x2, y2)`` px, inclusive pixel indices (a square).
        kind: ``"fruit_box"``, ``"polygon"``, ``"cluster_red"``, ``"closeup"``, ``"background"`` or
            ``"near_miss"``. Fruit-scale windows may reach beyond the image (edge repeated).
    """

    image: str
    box: tuple[int, int, int, int]
    kind: str


@dataclass(frozen=True, eq=False)
class PatchSet:
    """Labelled patches.

    Attributes:
        images: ``(N, S, S, 3)`` uint8 RGB, S = ``training.patch_size`` (40 in the paper).
        labels: ``(N,)`` int64, 1 = fruit, 0 = non-fruit.
        sources: N :class:`PatchSource`, one per patch.
    """

    images: np.ndarray
    labels: np.ndarray
    sources: tuple[PatchSource, ...]

    def __post_init__(self) -> None:
        im, lab = self.images, self.labels
        if im.ndim != 4 or im.shape[3] != 3 or im.shape[1] != im.shape[2] or im.dtype != np.uint8:
            raise DataError(f"patch images must be uint8 (N, S, S, 3), got {im.dtype} {tuple(im.shape)}")
        if lab.shape != (len(im),) or lab.dtype != np.int64 or not np.isin(lab, (0, 1)).all():
            raise DataError(
                f"patch labels must be int64 (N,) of 0/1 with N = {len(im)}, got {lab.dtype} {tuple(lab.shape)}"
            )
        if len(self.sources) != len(im):
            raise DataError(f"a patch set needs one source per patch: {len(self.sources)} sources, {len(im)} patches")

    def __len__(self) -> int:
        return len(self.labels)

    @property
    def patch_size(self) -> int:
        """S, the side of a patch (px)."""
        return int(self.images.shape[1])

    @property
    def counts(self) -> dict[str, int]:
        """``{"fruit": n1, "background": n0}``."""
        return {"fruit": int((self.labels == FRUIT).sum()), "background": int((self.labels == BACKGROUND).sum())}

    @property
    def kinds(self) -> dict[str, int]:
        """Patches per source kind (``PatchSource.kind``), e.g.
        ``{"polygon": 150, "background": 105, "near_miss": 45}``."""
        out: dict[str, int] = {}
        for src in self.sources:
            out[src.kind] = out.get(src.kind, 0) + 1
        return out

    def subset(self, index: np.ndarray) -> PatchSet:
        """The patches at ``index`` (an int array), in that order."""
        index = np.asarray(index, dtype=np.int64)
        return PatchSet(self.images[index], self.labels[index], tuple(self.sources[i] for i in index))

    def extended(self, other: PatchSet) -> PatchSet:
        """This set followed by ``other`` (same patch size)."""
        if other.patch_size != self.patch_size:
            raise DataError(f"cannot join {self.patch_size} px and {other.patch_size} px patches")
        return PatchSet(
            np.concatenate([self.images, other.images]),
            np.concatenate([self.labels, other.labels]),
            self.sources + other.sources,
        )

    def split(self, heldout_fraction: float, seed: int = 0) -> tuple[PatchSet, PatchSet]:
        """Stratified split into ``(train, heldout)``.

        Each class gives ``round(heldout_fraction * n_class)`` patches to the held-out part (at
        least one, and at least one left for training, when the class has two or more and the
        fraction is positive). Both parts keep the original order.

        Raises:
            DataError: ``heldout_fraction`` outside [0, 1).
        """
        if not 0 <= heldout_fraction < 1:
            raise DataError(f"heldout_fraction must be in [0, 1), got {heldout_fraction}")
        rng = np.random.default_rng(seed)
        held = np.zeros(len(self), bool)
        for cls in (BACKGROUND, FRUIT):
            idx = rng.permutation(np.flatnonzero(self.labels == cls))
            n = int(round(heldout_fraction * len(idx)))
            if heldout_fraction > 0 and len(idx) >= 2:
                n = min(max(n, 1), len(idx) - 1)
            held[idx[:n]] = True
        return self.subset(np.flatnonzero(~held)), self.subset(np.flatnonzero(held))

    def save(self, folder: str | Path) -> None:
        """Write ``patches.png`` (a grid, :data:`GRID_COLUMNS` per row, row-major) and ``patches.json``.

        Both files are written atomically; the JSON holds the labels, the sources and the PNG's
        SHA-256, so :meth:`load` detects a grid and a label file from different saves.
        """
        folder = Path(folder)
        n, s = len(self), self.patch_size
        rows = max(1, math.ceil(n / GRID_COLUMNS))
        grid = np.zeros((rows * GRID_COLUMNS, s, s, 3), np.uint8)
        grid[:n] = self.images
        grid = grid.reshape(rows, GRID_COLUMNS, s, s, 3).transpose(0, 2, 1, 3, 4).reshape(rows * s, GRID_COLUMNS * s, 3)
        write_image(folder / "patches.png", grid)
        digest = file_sha256(folder / "patches.png")
        write_json(
            folder / "patches.json",
            {
                "format": _FORMAT,
                "version": _VERSION,
                "patch_size": s,
                "columns": GRID_COLUMNS,
                "count": n,
                "png_sha256": digest,
                "counts": self.counts,
                "labels": self.labels.tolist(),
                "sources": [{"image": p.image, "box": list(p.box), "kind": p.kind} for p in self.sources],
            },
        )

    @classmethod
    def load(cls, folder: str | Path) -> PatchSet:
        """Read a patch set written by :meth:`save`, exactly.

        Raises:
            DataError: a missing or mismatched file, with what is wrong.
        """
        folder = Path(folder)
        meta = read_json(folder / "patches.json")
        if not isinstance(meta, dict) or meta.get("format") != _FORMAT:
            raise DataError(f"{folder / 'patches.json'} is not a patch-set file (written by PatchSet.save)")
        if meta.get("version") != _VERSION:
            raise DataError(
                f"{folder / 'patches.json'}: patch-set version {meta.get('version')}, this reader needs {_VERSION}"
            )
        png = folder / "patches.png"
        if not png.is_file():
            raise DataError(f"patch grid not found: {png}")
        if file_sha256(png) != meta["png_sha256"]:
            raise DataError(
                f"{png} does not belong to {folder / 'patches.json'} (checksum differs): save the patch set again"
            )
        s, cols, n = int(meta["patch_size"]), int(meta["columns"]), int(meta["count"])
        grid = read_image(png)
        rows = max(1, math.ceil(n / cols))
        if grid.shape != (rows * s, cols * s, 3):
            raise DataError(f"{png}: grid is {grid.shape[1]}x{grid.shape[0]}, expected {cols * s}x{rows * s}")
        images = grid.reshape(rows, s, cols, s, 3).transpose(0, 2, 1, 3, 4).reshape(rows * cols, s, s, 3)[:n]
        sources = tuple(
            PatchSource(str(p["image"]), tuple(int(v) for v in p["box"]), str(p["kind"])) for p in meta["sources"]
        )
        return cls(np.ascontiguousarray(images), np.asarray(meta["labels"], np.int64), sources)
