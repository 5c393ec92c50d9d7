"""Annotation readers: YOLO boxes, YOLO segmentation, Pascal VOC, COCO and the synthetic scenes.

Every reader returns :class:`Sample` objects, one per image, in the pixel convention of DESIGN.md
section 3 (x right, y down, boxes ``(x1, y1, x2, y2)``). What a format gives:

=================  ===============  ===================  ===============  =========
format             ``fruit_boxes``  ``fruit_polygons``   ``cluster_boxes``  condition
=================  ===============  ===================  ===============  =========
YOLO boxes         role "fruit"     ``None``             role "cluster"   ``None``
YOLO segmentation  from polygons    role "fruit"         role "cluster"   ``None``
Pascal VOC         role "fruit"     ``None``             role "cluster"   ``None``
COCO JSON          role "fruit"     if ``segmentation``  role "cluster"   ``None``
synthetic scene    from polygons    instances.png        truth.json       as given
=================  ===============  ===================  ===============  =========

An array with zero rows means "annotated, and there are none"; ``None`` means "this format or
this class mapping does not say". A class mapping names the role of every class: ``"fruit"``
(one box or outline per fruit), ``"cluster"`` (one box per bunch) or ``"ignore"``. A class that
the mapping does not name is an error, so that a wrong mapping cannot silently drop fruit.

YOLO normalised coordinates are scaled by the image size (``x = u * W``), with no half-pixel
shift: that is how VOC-to-YOLO converters (among them the shared set's ``labels_yolo_from_xml``)
map VOC corner coordinates, so a YOLO file and the VOC file it came from give the same boxes.

A malformed file raises :class:`~litchi_torch.errors.DataError` naming the file and the line
(``labels/012.txt:3: expected 5 numbers (class cx cy w h), got 4``). With ``lenient=True`` the
reader warns (:class:`AnnotationWarning`) and skips that line, or the whole file when the file
itself is unusable.
"""

from __future__ import annotations

import json
import struct
import warnings
import xml.etree.ElementTree as ET
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import cv2
import numpy as np

from litchi_torch.errors import DataError, LitchiWarning
from litchi_torch.io import read_image

__all__ = [
    "Role",
    "Sample",
    "AnnotationWarning",
    "IMAGE_SUFFIXES",
    "image_size",
    "find_image",
    "read_yolo",
    "read_yolo_seg",
    "read_yolo_dir",
    "read_voc",
    "read_voc_dir",
    "read_coco",
    "read_synthetic",
    "polygon_to_box",
    "polygons_to_boxes",
    "polygons_to_mask",
    "boxes_to_mask",
]

Role = Literal["fruit", "cluster", "ignore"]
_ROLES = ("fruit", "cluster", "ignore")
#: Image file suffixes the readers look for beside an annotation (lower case; matched case-insensitively).
IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png", ".bmp", ".tif", ".tiff")


class AnnotationWarning(LitchiWarning):
    """A malformed annotation line or file was skipped under ``lenient=True``."""


def _boxes(rows: Iterable[Any] = ()) -> np.ndarray:
    out = np.asarray(list(rows), dtype=np.float64)
    return out.reshape(-1, 4)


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


# ----------------------------------------------------------------------------- small helpers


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


def _jpeg_size(data: bytes) -> tuple[int, int] | None:
    """Width and height from a JPEG's first SOF marker, or None when none is found."""
    i = 2
    while i + 9 < len(data):
        if data[i] != 0xFF:
            return None
        marker = data[i + 1]
        if marker in (0xD8, 0x01) or 0xD0 <= marker <= 0xD7:  # markers without a length field
            i += 2
            continue
        (length,) = struct.unpack(">H", data[i + 2 : i + 4])
        if 0xC0 <= marker <= 0xCF and marker not in (0xC4, 0xC8, 0xCC):
            height, width = struct.unpack(">HH", data[i + 5 : i + 9])
            return int(width), int(height)
        i += 2 + length
    return None


def image_size(path: str | Path) -> tuple[int, int]:
    """``(width, height)`` of an image file, px.

    PNG and JPEG headers are parsed directly (no decode); other files, or a header that does not
    parse, are decoded with :func:`litchi_torch.io.read_image`. EXIF orientation is not applied,
    which matches OpenCV's decoder, and so the pixels the pipeline sees.

    Raises:
        DataError: the file is missing or is not an image.
    """
    path = Path(path)
    try:
        with path.open("rb") as fh:
            head = fh.read(1 << 16)
    except OSError:
        raise DataError(f"image not found: {path}") from None
    if head[:8] == b"\x89PNG\r\n\x1a\n" and head[12:16] == b"IHDR":
        width, height = struct.unpack(">II", head[16:24])
        return int(width), int(height)
    if head[:2] == b"\xff\xd8":
        size = _jpeg_size(head)
        if size is None:  # the SOF marker lies beyond the first 64 KiB (large EXIF thumbnail)
            size = _jpeg_size(path.read_bytes())
        if size is not None:
            return size
    img = read_image(path)
    return img.shape[1], img.shape[0]


def find_image(folder: Path, stem: str) -> Path | None:
    """The image ``folder/stem.<suffix>`` for any suffix of :data:`IMAGE_SUFFIXES` (any case)."""
    for suffix in IMAGE_SUFFIXES:
        for cand in (folder / f"{stem}{suffix}", folder / f"{stem}{suffix.upper()}"):
            if cand.is_file():
                return cand
    return None


# ----------------------------------------------------------------------------- geometry


def polygon_to_box(polygon: np.ndarray) -> np.ndarray:
    """Bounding box of one polygon.

    Args:
        polygon: ``(K, 2)`` vertices ``(x, y)`` px, K >= 1.

    Returns:
        ``(4,)`` float64 ``(x1, y1, x2, y2)``: the vertices' minimum and maximum.
    """
    poly = np.asarray(polygon, dtype=np.float64).reshape(-1, 2)
    return np.concatenate([poly.min(axis=0), poly.max(axis=0)])


def polygons_to_boxes(polygons: Iterable[np.ndarray]) -> np.ndarray:
    """``(N, 4)`` bounding boxes of N polygons (``(0, 4)`` for none)."""
    return _boxes(polygon_to_box(p) for p in polygons)


_FILL_SHIFT = 4  # fillPoly fixed-point bits: vertices keep 1/16 px precision


def polygons_to_mask(polygons: Iterable[np.ndarray], height: int, width: int) -> np.ndarray:
    """Rasterise polygons (their union) into a boolean mask with ``cv2.fillPoly``.

    A pixel is inside when its centre is inside the polygon (OpenCV also fills the pixels that
    the outline passes through, so edge pixels count as inside).

    Args:
        polygons: outlines, each ``(K, 2)`` float ``(x, y)`` px.
        height: mask rows.
        width: mask columns.

    Returns:
        ``(height, width)`` bool.
    """
    mask = np.zeros((height, width), np.uint8)
    pts = [np.round(np.asarray(p, np.float64).reshape(-1, 2) * (1 << _FILL_SHIFT)).astype(np.int32) for p in polygons]
    pts = [p for p in pts if len(p) >= 3]
    if pts:
        cv2.fillPoly(mask, pts, 1, lineType=cv2.LINE_8, shift=_FILL_SHIFT)
    return mask.astype(bool)


def boxes_to_mask(boxes: np.ndarray, height: int, width: int) -> np.ndarray:
    """Union of boxes as a boolean mask: pixel centres with ``x1 <= x <= x2`` and ``y1 <= y <= y2``.

    Args:
        boxes: ``(N, 4)`` ``(x1, y1, x2, y2)`` px.
        height: mask rows.
        width: mask columns.

    Returns:
        ``(height, width)`` bool.
    """
    mask = np.zeros((height, width), bool)
    for x1, y1, x2, y2 in np.asarray(boxes, np.float64).reshape(-1, 4):
        c0, c1 = max(int(np.ceil(x1)), 0), min(int(np.floor(x2)), width - 1)
        r0, r1 = max(int(np.ceil(y1)), 0), min(int(np.floor(y2)), height - 1)
        if c0 <= c1 and r0 <= r1:
            mask[r0 : r1 + 1, c0 : c1 + 1] = True
    return mask


# ----------------------------------------------------------------------------- YOLO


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
    if cls_f != int(cls_f) or int(cls_f) not in classes:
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


# ----------------------------------------------------------------------------- Pascal VOC


def _voc_number(obj: ET.Element, tag: str, where: str) -> float:
    text = obj.findtext(f"bndbox/{tag}")
    if text is None:
        raise DataError(f"{where}: <bndbox> has no <{tag}>")
    try:
        return float(text)
    except ValueError:
        raise DataError(f"{where}: <{tag}> is not a number: {text!r}") from None


def read_voc(
    xml_path: str | Path,
    classes: Mapping[str, str],
    image_path: str | Path | None = None,
    *,
    lenient: bool = False,
    check_size: bool = True,
) -> Sample | None:
    """Read one Pascal VOC XML file.

    Box corners are taken as given (``xmin, ymin, xmax, ymax`` px).

    Args:
        xml_path: the ``.xml`` file.
        classes: class name -> role, e.g. ``{"果实成熟期": "fruit", "开花盛期": "ignore", ...}`` for
            phenology-stage class names.
        image_path: its image; default: ``<filename>`` of the XML beside the XML file.
        lenient: warn and skip a malformed object (or, for a file-level problem, the whole file:
            the function then returns ``None``).
        check_size: compare ``<size>`` with the image's real size; a mismatch means the boxes
            belong to another version of the image.

    Returns:
        A :class:`Sample` (``fruit_polygons = None``), or ``None`` when skipped under ``lenient``.

    Raises:
        DataError: unparsable XML, a box without numbers, an unknown class, a missing image or a
            size mismatch, each naming the file (and the line of the object).
    """
    _check_roles(classes)
    xml_path = Path(xml_path)
    try:
        # The parser records no line numbers; iterparse's position gives each object's line.
        root, lines = _parse_xml_with_lines(xml_path)
    except FileNotFoundError:
        raise DataError(f"annotation file not found: {xml_path}") from None
    except ET.ParseError as exc:
        _problem(f"{xml_path}:{exc.position[0]}: not valid XML ({exc})", lenient)
        return None
    if image_path is None:
        name = root.findtext("filename")
        if not name:
            _problem(f"{xml_path}: no <filename>, and no image path was given", lenient)
            return None
        image_path = xml_path.parent / name
    image_path = Path(image_path)
    if not image_path.is_file():
        _problem(f"{xml_path}: image not found: {image_path}", lenient)
        return None
    width, height = image_size(image_path)
    if check_size:
        try:
            xw, xh = int(root.findtext("size/width") or 0), int(root.findtext("size/height") or 0)
        except ValueError:
            xw = xh = 0
        if (xw, xh) != (0, 0) and (xw, xh) != (width, height):
            _problem(
                f"{xml_path}: <size> says {xw}x{xh} but {image_path.name} is {width}x{height}; "
                "the boxes belong to another version of the image",
                lenient,
            )
            return None
    fruit: list[list[float]] = []
    clusters: list[list[float]] = []
    for obj, line in zip(root.iter("object"), lines, strict=True):
        where = f"{xml_path}:{line}"
        name = (obj.findtext("name") or "").strip()
        if name not in classes:
            _problem(f"{where}: class {name!r} is not in the class mapping {sorted(classes)}", lenient)
            continue
        try:
            box = [_voc_number(obj, t, where) for t in ("xmin", "ymin", "xmax", "ymax")]
        except DataError as exc:
            _problem(str(exc), lenient)
            continue
        if box[2] < box[0] or box[3] < box[1]:
            _problem(f"{where}: box {box} has xmax < xmin or ymax < ymin", lenient)
            continue
        role = classes[name]
        if role == "fruit":
            fruit.append(box)
        elif role == "cluster":
            clusters.append(box)
    roles = set(classes.values())
    return Sample(
        image_path=image_path,
        fruit_boxes=_boxes(fruit) if "fruit" in roles else None,
        cluster_boxes=_boxes(clusters) if "cluster" in roles else None,
        source=str(xml_path),
        image_size=(width, height),
    )


def _parse_xml_with_lines(path: Path) -> tuple[ET.Element, list[int]]:
    """Parse XML; also return the source line of every ``<object>`` start tag, in order."""
    parser = ET.XMLPullParser(events=("start",))
    lines: list[int] = []
    root = None
    with path.open("rb") as fh:
        for lineno, raw in enumerate(fh, 1):
            parser.feed(raw)
            for _, elem in parser.read_events():
                if root is None:
                    root = elem
                if elem.tag == "object":
                    lines.append(lineno)
    parser.close()
    if root is None:
        raise ET.ParseError("no element found")
    return root, lines


def read_voc_dir(
    xml_dir: str | Path,
    images_dir: str | Path,
    classes: Mapping[str, str],
    *,
    lenient: bool = False,
    check_size: bool = True,
) -> list[Sample]:
    """Read every ``*.xml`` of ``xml_dir`` (sorted) with the image of the same stem in ``images_dir``.

    Raises:
        DataError: the folder is missing or has no XML; a file-level problem (unless ``lenient``).
    """
    xml_dir, images_dir = Path(xml_dir), Path(images_dir)
    files = sorted(xml_dir.glob("*.xml")) if xml_dir.is_dir() else []
    if not files:
        raise DataError(f"no Pascal VOC .xml files in {xml_dir}")
    out = []
    for xml in files:
        image = find_image(images_dir, xml.stem)
        if image is None:
            _problem(f"{xml}: no image {xml.stem}.* in {images_dir}", lenient)
            continue
        sample = read_voc(xml, classes, image, lenient=lenient, check_size=check_size)
        if sample is not None:
            out.append(sample)
    return out


# ----------------------------------------------------------------------------- COCO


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
        name = cat.get("name") if isinstance(cat, dict) else None
        if name not in classes:
            _problem(
                f"{json_path}: categories[{i}]: category {name!r} is not in the class mapping {sorted(classes)}",
                lenient,
            )
            continue
        cat_role[cat.get("id")] = classes[name]
    images: dict[Any, dict[str, Any]] = {}
    for i, img in enumerate(data["images"]):
        if not isinstance(img, dict) or "id" not in img or "file_name" not in img:
            _problem(f"{json_path}: images[{i}] needs 'id' and 'file_name'", lenient)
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
    if ann["image_id"] not in images:
        _problem(f"{where}: image_id {ann['image_id']!r} is not in 'images'", lenient)
        return None
    if ann["category_id"] not in cat_role:
        _problem(f"{where}: category_id {ann['category_id']!r} is not a mapped category", lenient)
        return None
    bbox = ann["bbox"]
    if (
        not (isinstance(bbox, list) and len(bbox) == 4 and all(isinstance(v, (int, float)) for v in bbox))
        or min(bbox[2:]) < 0
    ):
        _problem(f"{where}: 'bbox' must be [x, y, width, height] with width, height >= 0, got {bbox!r}", lenient)
        return None
    x, y, w, h = (float(v) for v in bbox)
    polys = None
    seg = ann.get("segmentation")
    if seg:
        if not isinstance(seg, list) or not all(isinstance(p, list) and len(p) >= 6 and len(p) % 2 == 0 for p in seg):
            _problem(
                f"{where}: 'segmentation' must be polygon lists [x1, y1, x2, y2, x3, y3, ...] (RLE is not supported)",
                lenient,
            )
            return None
        # One outline per fruit: of a multi-part segmentation keep the largest part.
        parts = [np.asarray(p, np.float64).reshape(-1, 2) for p in seg]
        polys = max(parts, key=lambda q: abs(cv2.contourArea(q.astype(np.float32))))
    return ann["image_id"], cat_role[ann["category_id"]], [x, y, x + w, y + h], polys


# ----------------------------------------------------------------------------- synthetic scenes


def read_synthetic(path: str | Path) -> list[Sample]:
    """Read synthetic scenes rendered by :mod:`litchi_torch.data.synthetic`.

    The folder format belongs to that package (``litchi_torch.data.synthetic.dataset.FORMAT``);
    its ``read_dataset`` lists the scenes and its ``read_scene`` reads and checks each one. Per
    scene: ``image_path`` is ``left.png``; each fruit with visible pixels in ``instances.png``
    gives the outline of its largest visible part (``fruit_polygons``, with their bounding boxes
    as ``fruit_boxes``; fruit seen on fewer than three outline vertices are left out);
    ``cluster_boxes`` are the clusters' ``box_left``; ``condition`` is the scene's condition
    code (SFP, SFN, SBP, SBN, CP, CN).

    Args:
        path: a dataset folder (``DIR`` with ``scenes/NNNN/``) or one scene folder.

    Raises:
        DataError: not a synthetic dataset or scene, or a malformed scene file.
    """
    # Imported here: the renderer is a large package that the other readers do not need.
    from litchi_torch.data.synthetic import dataset as synthetic

    path = Path(path)
    folders = [path] if (path / "truth.json").is_file() else synthetic.read_dataset(path)
    return [_synthetic_sample(folder, synthetic.read_scene(folder)) for folder in folders]


def _synthetic_sample(folder: Path, scene: Any) -> Sample:
    truth = scene.truth
    polygons = []
    for fruit in truth["fruit"]:
        visible = (scene.instances == fruit["id"]).astype(np.uint8)
        contours, _ = cv2.findContours(visible, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
        if contours:
            outline = max(contours, key=cv2.contourArea).reshape(-1, 2).astype(np.float64)
            if len(outline) >= 3:
                polygons.append(outline)
    clusters = [c["box_left"] for c in truth["clusters"] if c.get("box_left") is not None]
    return Sample(
        image_path=folder / "left.png",
        fruit_boxes=polygons_to_boxes(polygons),
        fruit_polygons=tuple(polygons),
        cluster_boxes=_boxes(clusters),
        condition=truth.get("condition"),
        source=str(folder / "truth.json"),
        image_size=(int(truth["image_size"][0]), int(truth["image_size"][1])),
    )
