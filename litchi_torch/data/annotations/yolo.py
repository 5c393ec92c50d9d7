"""YOLO readers: box files (``class cx cy w h``) and segmentation files (``class x1 y1 x2 y2 ...``).

YOLO normalised coordinates are scaled by the image size (``x = u * W``), with no half-pixel
shift: that is how VOC-to-YOLO converters (among them the shared set's ``labels_yolo_from_xml``)
map VOC corner coordinates, so a YOLO file and the VOC file it came from give the same boxes.
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from litchi_torch.data.annotations.geometry import _boxes, polygon_to_box
from litchi_torch.data.annotations.images import IMAGE_SUFFIXES, image_size
from litchi_torch.data.annotations.sample import AnnotationWarning, Sample, _check_roles, _problem
from litchi_torch.errors import DataError


def _yolo_lines(label_path: Path, lenient: bool) -> list[tuple[int, list[str]]]:
    try:
        text = label_path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise DataError(f"label file not found: {label_path}") from None
    except UnicodeDecodeError:
        raise DataError(f"{label_path}: not a text file (expected YOLO lines 'class cx cy w h')") from None
    return [(n, line.split()) for n, line in enumerate(text.splitlines(), 1) if line.strip()]


def _parse_yolo_line(
    where: str, parts: list[str], classes: Mapping[int, str], seg: bool, lenient: bool
) -> tuple[str, np.ndarray] | None:
    """One YOLO line -> (role, normalised numbers) or None when skipped."""
    if not seg and len(parts) != 5:
        _problem(f"{where}: expected 5 numbers (class cx cy w h), got {len(parts)}", lenient)
        return None
    if seg and not (len(parts) == 5 or (len(parts) >= 7 and len(parts) % 2 == 1)):
        _problem(
            f"{where}: expected 'class cx cy w h' or 'class x1 y1 x2 y2 x3 y3 ...' (3+ points), "
            f"got {len(parts)} numbers",
            lenient,
        )
        return None
    try:
        cls_f = float(parts[0])
        values = np.array([float(p) for p in parts[1:]], np.float64)
    except ValueError:
        _problem(f"{where}: not a number in '{' '.join(parts)}'", lenient)
        return None
    if not np.isfinite(cls_f) or cls_f != int(cls_f) or int(cls_f) not in classes:
        _problem(f"{where}: class {parts[0]} is not in the class mapping {dict(classes)}", lenient)
        return None
    if not np.all(np.isfinite(values)) or values.min() < -0.01 or values.max() > 1.01:
        _problem(f"{where}: normalised coordinates must lie in [0, 1], got '{' '.join(parts[1:])}'", lenient)
        return None
    if len(values) == 4 and min(values[2], values[3]) <= 0:
        _problem(f"{where}: box width and height must be positive, got '{' '.join(parts[1:])}'", lenient)
        return None
    return classes[int(cls_f)], values


def _read_yolo(
    label_path: str | Path,
    image_path: str | Path,
    classes: Mapping[int, str],
    seg: bool,
    lenient: bool,
    source: str,
) -> Sample:
    _check_roles(classes)
    label_path, image_path = Path(label_path), Path(image_path)
    width, height = image_size(image_path)
    scale = np.array([width, height], np.float64)
    fruit_polys: list[np.ndarray] = []
    fruit_boxes: list[np.ndarray] = []
    clusters: list[np.ndarray] = []
    for lineno, parts in _yolo_lines(label_path, lenient):
        parsed = _parse_yolo_line(f"{label_path}:{lineno}", parts, classes, seg, lenient)
        if parsed is None:
            continue
        role, v = parsed
        if len(v) == 4:  # a box: centre and size
            cx, cy, w, h = v
            x1, y1, x2, y2 = cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2
            poly = np.array([[x1, y1], [x2, y1], [x2, y2], [x1, y2]])
        else:
            poly = v.reshape(-1, 2)
        poly = poly * scale
        if role == "fruit":
            fruit_polys.append(poly)
            fruit_boxes.append(polygon_to_box(poly))
        elif role == "cluster":
            clusters.append(polygon_to_box(poly))
    roles = set(classes.values())
    return Sample(
        image_path=image_path,
        fruit_boxes=_boxes(fruit_boxes) if "fruit" in roles else None,
        fruit_polygons=tuple(fruit_polys) if seg and "fruit" in roles else None,
        cluster_boxes=_boxes(clusters) if "cluster" in roles else None,
        source=source or str(label_path),
        image_size=(width, height),
    )


def read_yolo(
    label_path: str | Path,
    image_path: str | Path,
    classes: Mapping[int, str],
    *,
    lenient: bool = False,
    source: str = "",
) -> Sample:
    """Read one YOLO box file (lines ``class cx cy w h``, normalised to [0, 1]).

    Args:
        label_path: the ``.txt`` file.
        image_path: its image (its size converts the normalised coordinates to pixels).
        classes: class id -> role, e.g. ``{0: "ignore", 1: "cluster"}`` for a set whose class 0
            is the stem and class 1 a box around a whole cluster.
        lenient: warn and skip a malformed line instead of raising.
        source: a label for messages (default: the label path).

    Returns:
        A :class:`Sample` with ``fruit_boxes`` / ``cluster_boxes`` for the roles the mapping uses
        (``None`` for a role it does not use) and ``fruit_polygons = None``.

    Raises:
        DataError: a missing file, or (unless ``lenient``) a malformed line, named ``file:line``.
    """
    return _read_yolo(label_path, image_path, classes, False, lenient, source)


def read_yolo_seg(
    label_path: str | Path,
    image_path: str | Path,
    classes: Mapping[int, str],
    *,
    lenient: bool = False,
    source: str = "",
) -> Sample:
    """Read one YOLO segmentation file (lines ``class x1 y1 x2 y2 x3 y3 ...``, normalised).

    A line of exactly four numbers is a box (``cx cy w h``), as in Ultralytics' reader; it
    becomes a four-corner polygon. Fruit polygons come with their bounding boxes in
    ``fruit_boxes``. Arguments, return and errors as :func:`read_yolo`.
    """
    return _read_yolo(label_path, image_path, classes, True, lenient, source)


def read_yolo_dir(
    images_dir: str | Path,
    labels_dir: str | Path,
    classes: Mapping[int, str],
    *,
    seg: bool = False,
    lenient: bool = False,
) -> list[Sample]:
    """Read every image of ``images_dir`` with its ``labels_dir/<stem>.txt``, sorted by name.

    An image without a label file is an image without objects (the YOLO convention).

    Raises:
        DataError: the folder is missing or holds no image; a malformed file (unless ``lenient``).
    """
    images_dir, labels_dir = Path(images_dir), Path(labels_dir)
    if not images_dir.is_dir():
        raise DataError(f"image folder not found: {images_dir}")
    images = sorted(p for p in images_dir.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
    if not images:
        raise DataError(f"no images ({', '.join(IMAGE_SUFFIXES)}) in {images_dir}")
    reader = read_yolo_seg if seg else read_yolo
    out = []
    for image in images:
        label = labels_dir / f"{image.stem}.txt"
        if not label.exists():
            roles = set(classes.values())
            out.append(
                Sample(
                    image,
                    fruit_boxes=_boxes() if "fruit" in roles else None,
                    fruit_polygons=() if seg and "fruit" in roles else None,
                    cluster_boxes=_boxes() if "cluster" in roles else None,
                    source=str(label),
                    image_size=image_size(image),
                )
            )
            continue
        try:
            out.append(reader(label, image, classes, lenient=lenient))
        except DataError as exc:
            if not lenient:
                raise
            warnings.warn(f"{exc} (skipped)", AnnotationWarning, stacklevel=2)
    return out
