"""COCO reader: one detection / instance-segmentation JSON file for a whole set of images.

``bbox`` boxes become fruit or cluster boxes and polygon ``segmentation`` lists fruit outlines,
per the category names' roles; errors name the file and the annotation's index (and id), since a
COCO file is one long list.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from litchi_torch.data.annotations.geometry import _boxes
from litchi_torch.data.annotations.sample import Sample, _check_roles, _problem
from litchi_torch.errors import DataError

#: The types an id may have (a list or a mapping would not do as a key).
_ID = (int, str)


def _positive_int(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool) and value > 0


def _finite_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def read_coco(
    json_path: str | Path,
    classes: Mapping[str, str],
    images_root: str | Path | None = None,
    *,
    lenient: bool = False,
) -> list[Sample]:
    """Read a COCO detection / instance-segmentation JSON file.

    ``bbox`` is ``[x, y, w, h]`` px and becomes ``(x, y, x + w, y + h)``. Polygon
    ``segmentation`` lists become ``fruit_polygons`` (of a multi-part outline, the largest part);
    run-length (RLE) masks are not supported. If a fruit annotation of the file has a polygon,
    every fruit annotation must have one.

    Args:
        json_path: the COCO file.
        classes: category *name* -> role.
        images_root: folder that ``images[].file_name`` is relative to (default: the JSON's folder).
        lenient: warn and skip a malformed annotation or image entry.

    Returns:
        One :class:`Sample` per entry of ``images`` (images without annotations have empty arrays).

    Raises:
        DataError: bad JSON (with the line), missing keys, unknown categories or image ids, each
            naming the file and the annotation index.
    """
    _check_roles(classes)
    json_path = Path(json_path)
    try:
        data = json.loads(json_path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise DataError(f"COCO file not found: {json_path}") from None
    except json.JSONDecodeError as exc:
        raise DataError(f"{json_path}:{exc.lineno}: not valid JSON ({exc.msg})") from None
    if not isinstance(data, dict) or not all(
        isinstance(data.get(k), list) for k in ("images", "annotations", "categories")
    ):
        raise DataError(f"{json_path}: a COCO file needs the lists 'images', 'annotations' and 'categories'")
    root = Path(images_root) if images_root is not None else json_path.parent
    cat_role: dict[Any, str] = {}
    for i, cat in enumerate(data["categories"]):
        name, cat_id = (cat.get("name"), cat.get("id")) if isinstance(cat, dict) else (None, None)
        if not isinstance(name, str) or name not in classes or not isinstance(cat_id, _ID):
            _problem(
                f"{json_path}: categories[{i}]: category {name!r} is not in the class mapping {sorted(classes)}, "
                f"or its id {cat_id!r} is not a number or name",
                lenient,
            )
            continue
        cat_role[cat_id] = classes[name]
    images: dict[Any, dict[str, Any]] = {}
    for i, img in enumerate(data["images"]):
        if not (isinstance(img, dict) and isinstance(img.get("id"), _ID) and isinstance(img.get("file_name"), str)):
            _problem(f"{json_path}: images[{i}] needs 'id' (a number or name) and 'file_name'", lenient)
            continue
        if not all(_positive_int(img.get(k, 1)) for k in ("width", "height")):
            _problem(f"{json_path}: images[{i}]: 'width' and 'height' must be positive integers", lenient)
            continue
        images[img["id"]] = {"entry": img, "fruit": [], "polys": [], "clusters": []}
    for i, ann in enumerate(data["annotations"]):
        where = f"{json_path}: annotations[{i}]" + (
            f" (id {ann.get('id')})" if isinstance(ann, dict) and "id" in ann else ""
        )
        parsed = _parse_coco_annotation(ann, where, cat_role, images, lenient)
        if parsed is None:
            continue
        image_id, role, box, polys = parsed
        slot = images[image_id]
        if role == "fruit":
            slot["fruit"].append(box)
            slot["polys"].append(polys)
        elif role == "cluster":
            slot["clusters"].append(box)
    roles = set(cat_role.values()) or set(classes.values())
    # Polygons are "given" for the whole file when any fruit annotation has one.
    polygons_given = any(p is not None for slot in images.values() for p in slot["polys"])
    out = []
    for slot in images.values():
        entry = slot["entry"]
        if polygons_given and any(p is None for p in slot["polys"]):
            _problem(f"{json_path}: image {entry['file_name']!r} has fruit without a 'segmentation' polygon", lenient)
            continue
        size = (int(entry["width"]), int(entry["height"])) if "width" in entry and "height" in entry else None
        out.append(
            Sample(
                image_path=root / entry["file_name"],
                fruit_boxes=_boxes(slot["fruit"]) if "fruit" in roles else None,
                fruit_polygons=tuple(slot["polys"]) if polygons_given and "fruit" in roles else None,
                cluster_boxes=_boxes(slot["clusters"]) if "cluster" in roles else None,
                source=f"{json_path}:{entry['file_name']}",
                image_size=size,
            )
        )
    return out


def _parse_coco_annotation(
    ann: Any, where: str, cat_role: Mapping[Any, str], images: Mapping[Any, Any], lenient: bool
) -> tuple[Any, str, list[float], np.ndarray | None] | None:
    if not isinstance(ann, dict) or not {"image_id", "category_id", "bbox"} <= set(ann):
        _problem(f"{where}: needs 'image_id', 'category_id' and 'bbox'", lenient)
        return None
    if not (isinstance(ann["image_id"], _ID) and isinstance(ann["category_id"], _ID)):
        _problem(f"{where}: 'image_id' and 'category_id' must be numbers or names", lenient)
        return None
    if ann["image_id"] not in images:
        _problem(f"{where}: image_id {ann['image_id']!r} is not in 'images'", lenient)
        return None
    if ann["category_id"] not in cat_role:
        _problem(f"{where}: category_id {ann['category_id']!r} is not a mapped category", lenient)
        return None
    bbox = ann["bbox"]
    if not (isinstance(bbox, list) and len(bbox) == 4 and all(_finite_number(v) for v in bbox)) or min(bbox[2:]) < 0:
        _problem(f"{where}: 'bbox' must be [x, y, width, height] with width, height >= 0, got {bbox!r}", lenient)
        return None
    x, y, w, h = (float(v) for v in bbox)
    polys = None
    seg = ann.get("segmentation")
    if seg:
        if not isinstance(seg, list) or not all(
            isinstance(p, list) and len(p) >= 6 and len(p) % 2 == 0 and all(_finite_number(v) for v in p) for p in seg
        ):
            _problem(
                f"{where}: 'segmentation' must be polygon lists [x1, y1, x2, y2, x3, y3, ...] (RLE is not supported)",
                lenient,
            )
            return None
        # One outline per fruit: of a multi-part segmentation keep the largest part.
        parts = [np.asarray(p, np.float64).reshape(-1, 2) for p in seg]
        polys = max(parts, key=lambda q: abs(cv2.contourArea(q.astype(np.float32))))
    return ann["image_id"], cat_role[ann["category_id"]], [x, y, x + w, y + h], polys
