"""Pascal VOC reader: one XML file per image, box corners ``xmin ymin xmax ymax`` px as given.

Errors name the line of the ``<object>`` at fault (ElementTree records no line numbers, so the
file is read with a pull parser that counts them), and ``<size>`` is checked against the image:
a mismatch means the boxes belong to another version of it.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from collections.abc import Mapping
from pathlib import Path

from litchi_torch.data.annotations.geometry import _boxes
from litchi_torch.data.annotations.images import find_image, image_size
from litchi_torch.data.annotations.sample import Sample, _check_roles, _problem
from litchi_torch.errors import DataError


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
