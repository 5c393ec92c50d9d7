"""Named datasets: the shared real photographs, synthetic scene folders, and plain annotated folders.

:func:`load_dataset` turns a name (or a path) and a split into a list of
:class:`~litchi_torch.data.annotations.Sample`. The real sets live under
:func:`~litchi_torch.data.paths.shared_data_root` (``$LITCHI_SHARED_DATA`` or ``../shared/data``)
and are read in place, never copied. Their layouts and quirks are described in that folder's
``MANIFEST.md``; the choices made here:

``hope_diamond``
    Pascal VOC XML (the repaired, authoritative labels). ``litchi`` boxes are whole **clusters**
    (role ``cluster``); ``stem`` boxes are ignored. Splits ``train`` (140), ``test`` (60), ``all``.
``yisama_lychee``
    YOLO-seg polygons, one per fruit. The shipped split is 428 train / 1 test image, so the
    ``train`` / ``test`` splits here are our own, made from the **on-tree** images only
    (:func:`is_on_tree`): an image goes to ``test`` when it is the shipped test image or when the
    first 32 bits (8 hex digits) of the SHA-1 of its source-image id (the file-name part before
    ``_jpg.rf.``) are 0 modulo 4 (about a quarter), else to ``train``. ``all`` is every on-tree
    image; ``off_tree`` every other one (206: stock shots of single fruit and piles, mostly on
    white; never in ``test``, so it can be added to ``train`` without touching the held-out split);
    ``shipped_train`` / ``shipped_test`` / ``shipped_all`` are the folders as shipped, with no filtering.
``gr1nc_canopy``
    Pascal VOC with Chinese phenology-stage class names; the three fruit stages are ``fruit``,
    the flowering and new-shoot stages ``ignore``. Split ``all``: the 8 fruit-stage images (697
    fruit boxes). Split ``mature``: its 5 mature-stage images (429 boxes): the fruit a harvesting
    robot picks; the other three show green, young fruit, which the red-fruit classifiers are
    not meant to find. Split ``labelled``: every image with an XML file (the flowering ones add
    background only); ``tree_201_xh7_20210319064500`` is skipped there with a warning, because
    its XML gives another image size than the JPEG. The set is too small for a train/test split.
``ataraxia_closeups``
    One fruit per image on a studio background; the folder is the variety. No boxes: every
    sample has ``fruit_only=True`` (the patch builder finds the fruit by colour). Splits ``train``
    (1,088), ``test`` (60), ``all``.

``synthetic:<DIR>``, or a path to a folder of synthetic scenes, reads the project's own renderer
output. Any other path is auto-detected: a COCO ``.json`` file; a folder with ``images/`` and
``labels/`` (YOLO, segmentation when a line has more than four coordinates; every class is fruit);
a folder of VOC ``.xml`` files beside their images (``annotations/`` + ``images/`` also works;
every class is fruit). A COCO file or VOC folder with other classes needs an explicit reader from
:mod:`~litchi_torch.data.annotations`.
"""

from __future__ import annotations

import hashlib
import re
import xml.etree.ElementTree as ET
from collections.abc import Callable
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import cv2
import numpy as np

from litchi_torch.data.annotations import (
    IMAGE_SUFFIXES,
    Sample,
    read_coco,
    read_synthetic,
    read_voc,
    read_voc_dir,
    read_yolo_dir,
)
from litchi_torch.data.paths import shared_data_root
from litchi_torch.errors import DataError
from litchi_torch.io import read_image, read_json

__all__ = [
    "DatasetSpec",
    "DATASETS",
    "GR1NC_CLASSES",
    "HOPE_DIAMOND_CLASSES",
    "list_datasets",
    "load_dataset",
    "is_on_tree",
    "on_tree_scores",
    "dataset_summary",
    "select_fold",
]

#: hope_diamond VOC classes: each ``litchi`` box is a whole cluster; stems are not fruit.
HOPE_DIAMOND_CLASSES = {"litchi": "cluster", "stem": "ignore"}
#: gr1nc_canopy VOC classes (phenology stages): the three fruit stages are fruit.
GR1NC_CLASSES = {
    "果实发育期": "fruit",  # fruit development
    "果实成熟期": "fruit",  # fruit mature
    "幼果分大小期": "fruit",  # young fruit
    "开花始期": "ignore",  # flowering start
    "开花盛期": "ignore",  # flowering full
    "开花末期": "ignore",  # flowering end
    "抽穗期": "ignore",  # panicle emergence
    "抽新梢期": "ignore",  # new-shoot emergence
    "新梢生长期": "ignore",  # new-shoot growth
}
_GR1NC_FRUIT_STAGE = re.compile(r"^(fruitgrowthperiod|matureperiod|youngfruitperiod)\d+$")

# On-tree heuristic (yisama_lychee). Stock photos are shot on white; on-tree photos show foliage.
#: HSV (OpenCV: H 0..180, S and V 0..255) of "foliage green" pixels.
_GREEN_HUE = (35, 85)
_GREEN_MIN_SAT, _GREEN_MIN_VAL = 60, 40
#: "near white": low saturation and bright.
_WHITE_MAX_SAT, _WHITE_MIN_VAL = 40, 200
#: An image is on-tree when at least this share of its pixels is foliage green...
ON_TREE_MIN_GREEN = 0.05
#: ...and less than this share is near white.
ON_TREE_MAX_WHITE = 0.30


@dataclass(frozen=True)
class DatasetSpec:
    """A registered dataset: how to read each of its splits from the shared-data root."""

    name: str
    folder: str
    splits: tuple[str, ...]
    default_split: str
    description: str
    reader: Callable[[Path, str, bool], list[Sample]]


# ----------------------------------------------------------------------------- on-tree heuristic


@lru_cache(maxsize=4096)
def on_tree_scores(path: Path) -> tuple[float, float]:
    """``(green_share, white_share)`` of an image: the pixel shares of foliage green and near white.

    Green: OpenCV HSV hue in [35, 85] (of 0..180), saturation >= 60, value >= 40. Near white:
    saturation < 40 and value > 200. Computed on the full image. Cached per path.
    """
    hsv = cv2.cvtColor(read_image(path), cv2.COLOR_RGB2HSV)
    h, s, v = hsv[..., 0], hsv[..., 1], hsv[..., 2]
    green = (h >= _GREEN_HUE[0]) & (h <= _GREEN_HUE[1]) & (s >= _GREEN_MIN_SAT) & (v >= _GREEN_MIN_VAL)
    white = (s < _WHITE_MAX_SAT) & (v > _WHITE_MIN_VAL)
    return float(green.mean()), float(white.mean())


def is_on_tree(path: str | Path) -> bool:
    """Whether a photograph shows fruit on the tree rather than a stock shot on white.

    Deterministic rule: at least :data:`ON_TREE_MIN_GREEN` (5 %) of the pixels are foliage green
    and less than :data:`ON_TREE_MAX_WHITE` (30 %) are near white. It drops fruit piles and cut
    fruit (little green), white-background shots with a leaf (much white), and also on-tree photos
    inside a thick white frame: it is a data filter, not a classifier, and errs on dropping.
    """
    green, white = on_tree_scores(Path(path))
    return green >= ON_TREE_MIN_GREEN and white < ON_TREE_MAX_WHITE


# ----------------------------------------------------------------------------- readers


def _hope_diamond(root: Path, split: str, lenient: bool) -> list[Sample]:
    base = root / "Calculate_picking_points" / "object_detect_data_voc"
    parts = {"train": ("train_140/train_hlm", "train_140/train_img"), "test": ("test_60/test_hml", "test_60/test_img")}
    names = ("train", "test") if split == "all" else (split,)
    out: list[Sample] = []
    for name in names:
        xml_dir, img_dir = parts[name]
        out += read_voc_dir(base / xml_dir, base / img_dir, HOPE_DIAMOND_CLASSES, lenient=lenient)
    return out


def _yisama_source_id(path: Path) -> str:
    return path.name.split("_jpg.rf.")[0]


def _yisama_is_test(path: Path, shipped_test: bool) -> bool:
    digest = hashlib.sha1(_yisama_source_id(path).encode()).hexdigest()
    return shipped_test or int(digest[:8], 16) % 4 == 0


def _yisama(root: Path, split: str, lenient: bool) -> list[Sample]:
    base = root / "lychee_dataset" / "lychee3"

    def shipped(name: str) -> list[Sample]:
        return read_yolo_dir(base / name / "images", base / name / "labels", {0: "fruit"}, seg=True, lenient=lenient)

    if split.startswith("shipped_"):
        which = split.removeprefix("shipped_")
        return shipped("train") + shipped("test") if which == "all" else shipped(which)
    tagged = [(s, False) for s in shipped("train")] + [(s, True) for s in shipped("test")]
    if split == "off_tree":
        return [s for s, _ in tagged if not is_on_tree(s.image_path)]
    on_tree = [(s, t) for s, t in tagged if is_on_tree(s.image_path)]
    if split == "all":
        return [s for s, _ in on_tree]
    want_test = split == "test"
    return [s for s, t in on_tree if _yisama_is_test(s.image_path, t) == want_test]


def _gr1nc(root: Path, split: str, lenient: bool) -> list[Sample]:
    out = []
    images = sorted(p for d in ("img", "mosaic") for p in (root / d).glob("*") if p.suffix.lower() in IMAGE_SUFFIXES)
    for image in images:
        if split == "all" and not _GR1NC_FRUIT_STAGE.match(image.stem):
            continue
        if split == "mature" and not image.stem.startswith("matureperiod"):
            continue
        xml = root / "xml" / f"{image.stem}.xml"
        if not xml.is_file():
            continue  # img/1.jpg has no annotation
        # The flowering images are read leniently: tree_201's XML size does not fit its JPEG.
        sample = read_voc(xml, GR1NC_CLASSES, image, lenient=lenient or split == "labelled")
        if sample is not None:
            out.append(sample)
    return out


def _ataraxia(root: Path, split: str, lenient: bool) -> list[Sample]:
    data = root / "data"
    folders = {"train": sorted((data / "train").glob("[0-9]")), "test": [data / "test"]}
    chosen = folders["train"] + folders["test"] if split == "all" else folders[split]
    out = []
    for folder in chosen:
        variety = folder.name if folder.parent.name == "train" else None
        for image in sorted(p for p in folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES):
            out.append(
                Sample(
                    image,
                    condition=None if variety is None else f"variety_{variety}",
                    source=str(folder),
                    image_size=(480, 270),
                    fruit_only=True,
                )
            )
    return out


DATASETS: dict[str, DatasetSpec] = {
    spec.name: spec
    for spec in (
        DatasetSpec(
            "hope_diamond",
            "litchi/hope_diamond",
            ("train", "test", "all"),
            "train",
            "200 on-tree photos, one VOC box per cluster (521)",
            _hope_diamond,
        ),
        DatasetSpec(
            "yisama_lychee",
            "litchi/yisama_lychee",
            ("train", "test", "all", "off_tree", "shipped_train", "shipped_test", "shipped_all"),
            "train",
            "429 photos (512x512) with per-fruit polygons; train/test/all = on-tree images only, off_tree the rest",
            _yisama,
        ),
        DatasetSpec(
            "gr1nc_canopy",
            "litchi/gr1nc_canopy",
            ("all", "mature", "labelled"),
            "all",
            "8 whole-canopy photos with 697 per-fruit boxes (mature: 5 photos, 429 boxes)",
            _gr1nc,
        ),
        DatasetSpec(
            "ataraxia_closeups",
            "litchi/ataraxia_closeups",
            ("train", "test", "all"),
            "train",
            "1,148 studio close-ups of one fruit, no boxes (positives only)",
            _ataraxia,
        ),
    )
}


def list_datasets() -> list[str]:
    """Names of the registered datasets."""
    return sorted(DATASETS)


# ----------------------------------------------------------------------------- entry point


def _is_synthetic_dir(path: Path) -> bool:
    return (path / "truth.json").is_file() or any(path.glob("scenes/*/truth.json"))


def _auto_detect(path: Path, lenient: bool) -> list[Sample]:
    """Read a plain path by its layout (see the module docstring)."""
    if path.is_file() and path.suffix.lower() == ".json":
        data = read_json(path)
        if isinstance(data, dict) and "annotations" in data and "categories" in data:
            names = {c.get("name") for c in data["categories"] if isinstance(c, dict)}
            return read_coco(path, {n: "fruit" for n in names if n is not None}, lenient=lenient)
        raise DataError(f"{path}: a JSON dataset must be a COCO file (with 'annotations' and 'categories')")
    if not path.is_dir():
        raise DataError(f"dataset not found: {path} (give a registered name: {', '.join(list_datasets())}, or a path)")
    if _is_synthetic_dir(path):
        return read_synthetic(path)
    if (path / "images").is_dir() and (path / "labels").is_dir():
        rows = [line.split() for f in sorted((path / "labels").glob("*.txt")) for line in f.read_text().splitlines()]
        rows = [r for r in rows if r]
        seg = any(len(r) > 5 for r in rows)
        # Every class id that parses is fruit; the reader reports the lines that do not parse.
        classes = {int(float(r[0])): "fruit" for r in rows if re.fullmatch(r"\d+(\.0*)?", r[0])}
        return read_yolo_dir(path / "images", path / "labels", classes or {0: "fruit"}, seg=seg, lenient=lenient)
    for xml_dir, img_dir in (
        (path, path),
        (path / "annotations", path / "images"),
        (path / "Annotations", path / "JPEGImages"),
    ):
        xmls = sorted(xml_dir.glob("*.xml")) if xml_dir.is_dir() else []
        if xmls:
            names = set()
            for xml in xmls:
                try:
                    names |= {(o.findtext("name") or "").strip() for o in ET.parse(xml).getroot().iter("object")}
                except ET.ParseError:
                    pass  # read_voc_dir reports it with the line
            return read_voc_dir(xml_dir, img_dir, {n: "fruit" for n in names}, lenient=lenient)
    raise DataError(
        f"cannot tell the annotation format of {path}: expected a COCO .json file, images/ + labels/ (YOLO), "
        "VOC .xml files, or synthetic scenes (truth.json)"
    )


def load_dataset(
    name: str | Path,
    split: str | None = None,
    *,
    root: str | Path | None = None,
    lenient: bool = False,
) -> list[Sample]:
    """Load a dataset as a list of samples.

    Args:
        name: a registered name (:func:`list_datasets`), ``"synthetic:<DIR>"``, or a path (a
            synthetic scene folder, a COCO file, a YOLO or VOC folder; see the module docstring).
        split: a split of the registered set (default: its ``default_split``); must be ``None``
            for a path.
        root: the shared-data root (default :func:`~litchi_torch.data.paths.shared_data_root`).
        lenient: warn and skip malformed annotation lines and files instead of raising.

    Returns:
        The samples, in a fixed order (sorted by file name within each folder).

    Raises:
        DataError: unknown name or split, shared data absent (set ``LITCHI_SHARED_DATA``), a
            malformed annotation, or an empty dataset.
    """
    text = str(name)
    if text.startswith("synthetic:"):
        samples, label = read_synthetic(Path(text.removeprefix("synthetic:"))), text
    elif text in DATASETS:
        spec = DATASETS[text]
        split = split or spec.default_split
        if split not in spec.splits:
            raise DataError(f"dataset {text!r} has no split {split!r}; its splits are: {', '.join(spec.splits)}")
        base = Path(root) if root is not None else shared_data_root()
        if base is None:
            raise DataError(
                f"dataset {text!r} needs the shared data folder, which was not found: "
                "set LITCHI_SHARED_DATA to the folder that holds litchi/ (see MANIFEST.md)"
            )
        folder = base / spec.folder
        if not folder.is_dir():
            raise DataError(f"dataset {text!r} not found at {folder}: set LITCHI_SHARED_DATA to the shared data folder")
        samples, label = spec.reader(folder, split, lenient), f"{text} (split {split!r})"
    elif Path(text).exists() or "/" in text or text.endswith(".json"):
        if split is not None:
            raise DataError(f"a dataset path takes no split (got split {split!r} for {text})")
        samples, label = _auto_detect(Path(text), lenient), text
    else:
        raise DataError(
            f"unknown dataset {text!r}: use one of {', '.join(list_datasets())}, 'synthetic:<DIR>' or a path"
        )
    if not samples:
        raise DataError(f"dataset {label} is empty: no annotated images were found")
    return samples


_FOLD = re.compile(r"(~?)(\d+)/(\d+)")


def select_fold(samples: list[Sample], fold: str) -> list[Sample]:
    """One fold of a dataset, for cross-validation: ``"K/N"`` keeps samples ``K, K + N, K + 2N, ...``
    (in the dataset's fixed order), ``"~K/N"`` keeps every other one.

    So ``NAME:train@~0/4`` trains on three quarters of a train split and ``NAME:train@0/4``
    evaluates on the fourth (:func:`~litchi_torch.commands.train.load_samples`).

    Raises:
        DataError: ``fold`` is not ``K/N`` or ``~K/N`` with ``0 <= K < N``, or selects no sample.
    """
    match = _FOLD.fullmatch(fold.strip())
    if not match or not int(match[2]) < int(match[3]):
        raise DataError(
            f"fold {fold!r} must be K/N or ~K/N with 0 <= K < N (e.g. @0/4, or @~0/4 for the other three quarters)"
        )
    rest, k, n = match[1] == "~", int(match[2]), int(match[3])
    chosen = [s for i, s in enumerate(samples) if (i % n == k) != rest]
    if not chosen:
        raise DataError(f"fold {fold!r} of {len(samples)} samples is empty")
    return chosen


def dataset_summary(samples: list[Sample]) -> dict[str, int]:
    """Counts for reports: images, fruit boxes/polygons, cluster boxes, fruit-only images."""
    return {
        "images": len(samples),
        "fruit": int(sum(s.num_fruit for s in samples)),
        "clusters": int(sum(0 if s.cluster_boxes is None else len(s.cluster_boxes) for s in samples)),
        "fruit_only_images": int(sum(s.fruit_only for s in samples)),
        "images_with_fruit": int(np.sum([s.num_fruit > 0 for s in samples])),
    }
