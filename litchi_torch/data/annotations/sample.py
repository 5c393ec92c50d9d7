"""The record every annotation reader returns, and the rules the readers share.

:class:`Sample` is one annotated image; a class mapping gives every class a :data:`Role`; with
``lenient=True`` a malformed line or file is warned about (:class:`AnnotationWarning`) and skipped
instead of raised. Apart from the format readers, so that what reads samples needs no format code.
"""

from __future__ import annotations

import hashlib
import warnings
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np

from litchi_torch.data.annotations.geometry import polygons_to_boxes
from litchi_torch.errors import DataError, LitchiWarning

Role = Literal["fruit", "cluster", "ignore"]
_ROLES = ("fruit", "cluster", "ignore")


class AnnotationWarning(LitchiWarning):
    """A malformed annotation line or file was skipped under ``lenient=True``."""


@dataclass(frozen=True, eq=False)
class Sample:
    """One annotated image.

    Attributes:
        image_path: the image file.
        fruit_boxes: ``(N, 4)`` float64 ``(x1, y1, x2, y2)`` px, one per fruit; ``None`` = not given.
        fruit_polygons: N outlines, each ``(K, 2)`` float64 ``(x, y)`` px, in the order of
            ``fruit_boxes`` (whose rows are then the polygons' bounding boxes); ``None`` = not given.
        cluster_boxes: ``(M, 4)`` float64 px, one per bunch of fruit; ``None`` = not given.
        condition: a scene condition tag (lighting, occlusion...) where the format gives one.
        source: where the annotation came from (file, or ``file:annotation``), for messages.
        image_size: ``(width, height)`` px when known (YOLO and VOC readers fill it in).
        fruit_only: the image is known to show fruit but has no localisation at all (a folder-level
            class, as in close-up sets); every annotation field is then ``None``.
    """

    image_path: Path
    fruit_boxes: np.ndarray | None = None
    fruit_polygons: tuple[np.ndarray, ...] | None = None
    cluster_boxes: np.ndarray | None = None
    condition: str | None = None
    source: str = ""
    image_size: tuple[int, int] | None = None
    fruit_only: bool = False

    @property
    def has_fruit_annotation(self) -> bool:
        """Whether fruit are localised per fruit (boxes or polygons), even if there are none."""
        return self.fruit_boxes is not None or self.fruit_polygons is not None

    @property
    def boxes_of_fruit(self) -> np.ndarray | None:
        """``(N, 4)`` per-fruit boxes ``(x1, y1, x2, y2)`` px: the annotated boxes, else the outlines'
        bounding boxes (a COCO fruit has both, and they may differ: the box is the annotator's);
        ``None`` when fruit are not localised. Training, patches and evaluation all read this one."""
        if self.fruit_boxes is not None:
            return self.fruit_boxes
        return None if self.fruit_polygons is None else polygons_to_boxes(self.fruit_polygons)

    @property
    def num_fruit(self) -> int:
        """Annotated fruit (0 when not given)."""
        if self.fruit_polygons is not None:
            return len(self.fruit_polygons)
        return 0 if self.fruit_boxes is None else len(self.fruit_boxes)


def samples_digest(samples: Iterable[Sample]) -> str:
    """The SHA-256 of a list of samples, as a record of what a model was fitted on: each image's
    name and content and its fruit and cluster boxes, in the order of the names."""
    digest = hashlib.sha256()
    for s in sorted(samples, key=lambda s: (Path(s.image_path).name, str(s.image_path))):
        digest.update(
            Path(s.image_path).name.encode() + b"\0" + hashlib.sha256(Path(s.image_path).read_bytes()).digest()
        )
        for boxes in (s.fruit_boxes, s.cluster_boxes):
            digest.update(b"-" if boxes is None else np.ascontiguousarray(boxes, np.float64).tobytes() + b";")
    return digest.hexdigest()


def sample_folders(samples: Iterable[Sample]) -> list[Path]:
    """The folders that hold the samples' images, each once: the inputs an output must keep apart from."""
    return list(dict.fromkeys(Path(s.image_path).parent for s in samples))


def _problem(message: str, lenient: bool) -> None:
    """Raise ``message`` as a DataError, or warn under ``lenient`` (the caller then skips)."""
    if not lenient:
        raise DataError(message)
    warnings.warn(message + " (skipped)", AnnotationWarning, stacklevel=3)


def _check_roles(classes: Mapping[Any, str]) -> None:
    bad = {k: v for k, v in classes.items() if v not in _ROLES}
    if bad:
        key, value = next(iter(bad.items()))
        raise DataError(f"class {key!r} has role {value!r}; a role must be one of {list(_ROLES)}")
