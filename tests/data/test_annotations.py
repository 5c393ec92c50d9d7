"""Annotation readers and the dataset registry: hand-written files with hand-computed values, and the real sets."""

from __future__ import annotations

import json
import warnings
from pathlib import Path

import cv2
import numpy as np
import pytest

from litchi_torch.data import datasets
from litchi_torch.data.annotations import (
    AnnotationWarning,
    Sample,
    boxes_to_mask,
    image_size,
    polygon_to_box,
    polygons_to_mask,
    read_coco,
    read_voc,
    read_voc_dir,
    read_yolo,
    read_yolo_dir,
    read_yolo_seg,
)
from litchi_torch.data.datasets import dataset_summary, is_on_tree, load_dataset
from litchi_torch.errors import DataError
from litchi_torch.io import read_image, write_image


def _image(path, width=100, height=50, colour=(0, 128, 0)):
    img = np.zeros((height, width, 3), np.uint8)
    img[:] = colour
    write_image(path, img)
    return path


# ----------------------------------------------------------------------------- geometry


def test_image_size_png_and_jpeg(tmp_path):
    for name, (w, h) in (("a.png", (37, 21)), ("b.jpg", (123, 45))):
        _image(tmp_path / name, w, h)
        assert image_size(tmp_path / name) == (w, h)
    (tmp_path / "c.jpg").write_bytes(b"not an image")
    with pytest.raises(DataError, match="c.jpg"):
        image_size(tmp_path / "c.jpg")
    with pytest.raises(DataError, match="image not found: .*missing.png"):
        image_size(tmp_path / "missing.png")
    with pytest.raises(DataError, match="is a folder, not an image file"):
        image_size(tmp_path)


@pytest.mark.parametrize("suffix", [".jpg", ".png", ".webp", ".tif", ".pgm"])
@pytest.mark.parametrize("orientation", [None, 1, 3, 6, 8])
def test_image_size_is_what_opencv_decodes(tmp_path, suffix, orientation):
    """Pillow's header size, turned by an EXIF orientation as OpenCV's decoder (``read_image``) turns
    the pixels. (``cv2.imread`` itself fails on a TIFF turned a quarter, OpenCV 5.1; ``imdecode`` does not.)"""
    from PIL import Image

    path = tmp_path / f"a{suffix}"
    exif = Image.Exif()
    if orientation is not None:
        exif[0x0112] = orientation  # EXIF Orientation
    grey = suffix == ".pgm"  # PGM carries no EXIF
    Image.fromarray(np.zeros((21, 37) if grey else (21, 37, 3), np.uint8)).save(
        path, **({} if grey else {"exif": exif.tobytes()})
    )
    height, width = read_image(path).shape[:2]
    assert image_size(path) == (width, height)


def test_image_size_reads_no_pixels(tmp_path, monkeypatch):
    """The size comes from the header alone: neither Pillow nor OpenCV decodes the picture."""
    from PIL import ImageFile

    from litchi_torch.data.annotations import images

    _image(tmp_path / "a.jpg", 123, 45)
    monkeypatch.setattr(ImageFile.ImageFile, "load", lambda self: pytest.fail("Pillow decoded the image"))
    monkeypatch.setattr(images, "read_image", lambda path: pytest.fail("OpenCV decoded the image"))
    assert image_size(tmp_path / "a.jpg") == (123, 45)


def test_image_size_of_real_photographs(shared_set):
    """Header sizes against OpenCV's decode on a few real JPEG files of each set."""
    for name in ("hope_diamond", "yisama_lychee", "gr1nc_canopy", "ataraxia_closeups"):
        folder = shared_set("litchi", name)
        for path in sorted(p for p in folder.rglob("*") if p.suffix.lower() == ".jpg")[:3]:
            height, width = cv2.imread(str(path)).shape[:2]
            assert image_size(path) == (width, height), path


def test_polygon_to_box_and_rectangle_mask():
    poly = np.array([[1.0, 1.0], [4.0, 1.0], [4.0, 3.0], [1.0, 3.0]])
    np.testing.assert_array_equal(polygon_to_box(poly), [1, 1, 4, 3])
    mask = polygons_to_mask([poly], 6, 7)
    ref = np.zeros((6, 7), bool)
    ref[1:4, 1:5] = True  # pixel centres x = 1..4, y = 1..3
    np.testing.assert_array_equal(mask, ref)
    np.testing.assert_array_equal(boxes_to_mask(np.array([[1, 1, 4, 3]]), 6, 7), ref)


def _inside(px, py, poly):
    """Plain ray-casting point-in-polygon test (reference)."""
    inside = False
    for (x1, y1), (x2, y2) in zip(poly, np.roll(poly, -1, axis=0), strict=True):
        if (y1 > py) != (y2 > py) and px < x1 + (py - y1) * (x2 - x1) / (y2 - y1):
            inside = not inside
    return inside


def _edge_distance(px, py, poly):
    d = np.inf
    for a, b in zip(poly, np.roll(poly, -1, axis=0), strict=True):
        t = np.clip(np.dot([px, py] - a, b - a) / np.dot(b - a, b - a), 0, 1)
        d = min(d, np.hypot(*([px, py] - (a + t * (b - a)))))
    return d


def test_polygon_mask_matches_point_in_polygon():
    poly = np.array([[3.2, 2.7], [27.5, 6.1], [14.3, 22.8], [6.0, 15.5]])
    mask = polygons_to_mask([poly], 26, 32)
    checked = 0
    for y in range(26):
        for x in range(32):
            if _edge_distance(x, y, poly) > 1.0:  # away from the outline the rule is unambiguous
                assert mask[y, x] == _inside(x, y, poly), (x, y)
                checked += 1
    assert checked > 200
    assert abs(mask.sum() - cv2.contourArea(poly.astype(np.float32))) < 0.15 * mask.sum()


# ----------------------------------------------------------------------------- YOLO


def test_yolo_boxes_normalised_to_pixels(tmp_path):
    img = _image(tmp_path / "im.png", 100, 50)
    lab = tmp_path / "im.txt"
    lab.write_text("1 0.5 0.5 0.2 0.4\n0 0.1 0.2 0.1 0.1\n")
    s = read_yolo(lab, img, {0: "ignore", 1: "cluster"})
    np.testing.assert_allclose(s.cluster_boxes, [[40, 15, 60, 35]])
    assert s.fruit_boxes is None and s.fruit_polygons is None and s.image_size == (100, 50)
    s = read_yolo(lab, img, {0: "fruit", 1: "cluster"})
    np.testing.assert_allclose(s.fruit_boxes, [[5, 7.5, 15, 12.5]])
    assert s.num_fruit == 1


def test_yolo_seg_polygons_and_box_lines(tmp_path):
    img = _image(tmp_path / "im.png", 100, 50)
    lab = tmp_path / "im.txt"
    lab.write_text("0 0.1 0.2 0.5 0.2 0.3 0.8\n0 0.5 0.5 0.2 0.4\n")
    s = read_yolo_seg(lab, img, {0: "fruit"})
    np.testing.assert_allclose(s.fruit_polygons[0], [[10, 10], [50, 10], [30, 40]])
    np.testing.assert_allclose(s.fruit_polygons[1], [[40, 15], [60, 15], [60, 35], [40, 35]])
    np.testing.assert_allclose(s.fruit_boxes, [[10, 10, 50, 40], [40, 15, 60, 35]])
    assert s.cluster_boxes is None


@pytest.mark.parametrize(
    ("text", "seg", "message"),
    [
        ("0 0.5 0.5 0.2 0.2\n\n0 0.5 0.5 0.2\n", False, r"im\.txt:3: expected 5 numbers \(class cx cy w h\), got 4"),
        ("0 0.5 0.5 0.2 0.2\n7 0.5 0.5 0.2 0.2\n", False, r"im\.txt:2: class 7 is not in the class mapping"),
        ("0 0.5 x 0.2 0.2\n", False, r"im\.txt:1: not a number"),
        ("0 0.5 1.7 0.2 0.2\n", False, r"im\.txt:1: normalised coordinates must lie in \[0, 1\]"),
        ("0 0.5 0.5 0.0 0.2\n", False, r"im\.txt:1: box width and height must be positive"),
        ("0 0.1 0.2 0.5 0.2 0.3\n", True, r"im\.txt:1: expected 'class cx cy w h' or 'class x1 y1"),
    ],
)
def test_yolo_malformed_names_file_and_line(tmp_path, text, seg, message):
    img = _image(tmp_path / "im.png")
    lab = tmp_path / "im.txt"
    lab.write_text(text)
    reader = read_yolo_seg if seg else read_yolo
    with pytest.raises(DataError, match=message):
        reader(lab, img, {0: "fruit"})
    with pytest.warns(AnnotationWarning, match=message):
        s = reader(lab, img, {0: "fruit"}, lenient=True)
    good = [line for line in text.splitlines() if line.split() and line.startswith("0 0.5 0.5 0.2 0.2")]
    assert s.num_fruit == len(good)


def test_yolo_dir_missing_label_means_no_objects(tmp_path):
    (tmp_path / "images").mkdir()
    (tmp_path / "labels").mkdir()
    _image(tmp_path / "images" / "a.png")
    _image(tmp_path / "images" / "b.png")
    (tmp_path / "labels" / "a.txt").write_text("0 0.5 0.5 0.2 0.2\n")
    out = read_yolo_dir(tmp_path / "images", tmp_path / "labels", {0: "fruit"})
    assert [s.image_path.name for s in out] == ["a.png", "b.png"]
    assert [s.num_fruit for s in out] == [1, 0]
    assert out[1].fruit_boxes.shape == (0, 4)
    with pytest.raises(DataError, match="no images"):
        read_yolo_dir(tmp_path / "labels", tmp_path / "labels", {0: "fruit"})


# ----------------------------------------------------------------------------- VOC

_VOC = """<annotation>
  <filename>tree.png</filename>
  <size><width>{w}</width><height>{h}</height><depth>3</depth></size>
  <object>
    <name>果实成熟期</name>
    <bndbox><xmin>10</xmin><ymin>5</ymin><xmax>30</xmax><ymax>25</ymax></bndbox>
  </object>
  <object>
    <name>开花盛期</name>
    <bndbox><xmin>1</xmin><ymin>1</ymin><xmax>4</xmax><ymax>4</ymax></bndbox>
  </object>
  <object>
    <name>{third}</name>
    <bndbox><xmin>50</xmin><ymin>20</ymin><xmax>70</xmax><ymax>44</ymax></bndbox>
  </object>
</annotation>
"""
_ROLES = {"果实成熟期": "fruit", "开花盛期": "ignore", "cluster": "cluster"}


def test_voc_roles_and_values(tmp_path):
    _image(tmp_path / "tree.png", 100, 50)
    xml = tmp_path / "tree.xml"
    xml.write_text(_VOC.format(w=100, h=50, third="cluster"), encoding="utf-8")
    s = read_voc(xml, _ROLES)
    np.testing.assert_array_equal(s.fruit_boxes, [[10, 5, 30, 25]])
    np.testing.assert_array_equal(s.cluster_boxes, [[50, 20, 70, 44]])
    assert s.image_path == tmp_path / "tree.png" and s.fruit_polygons is None
    out = read_voc_dir(tmp_path, tmp_path, _ROLES)
    assert len(out) == 1 and out[0].num_fruit == 1


def test_voc_unknown_class_names_line(tmp_path):
    _image(tmp_path / "tree.png", 100, 50)
    xml = tmp_path / "tree.xml"
    xml.write_text(_VOC.format(w=100, h=50, third="苹果"), encoding="utf-8")
    with pytest.raises(DataError, match=r"tree\.xml:12: class '苹果' is not in the class mapping"):
        read_voc(xml, _ROLES)
    with pytest.warns(AnnotationWarning, match="tree.xml:12"):
        s = read_voc(xml, _ROLES, lenient=True)
    assert s.num_fruit == 1 and len(s.cluster_boxes) == 0


def test_voc_size_mismatch_and_bad_xml(tmp_path):
    _image(tmp_path / "tree.png", 100, 50)
    xml = tmp_path / "tree.xml"
    xml.write_text(_VOC.format(w=2592, h=1944, third="cluster"), encoding="utf-8")
    with pytest.raises(DataError, match=r"says 2592x1944 but tree\.png is 100x50"):
        read_voc(xml, _ROLES)
    with pytest.warns(AnnotationWarning, match="another version of the image"):
        assert read_voc(xml, _ROLES, lenient=True) is None
    assert read_voc(xml, _ROLES, check_size=False).num_fruit == 1
    xml.write_text("<annotation>\n<object>\n</annotation>\n")
    with pytest.raises(DataError, match=r"tree\.xml:3: not valid XML"):
        read_voc(xml, _ROLES)


# ----------------------------------------------------------------------------- COCO


def _coco(tmp_path, **changes):
    data = {
        "images": [
            {"id": 1, "file_name": "a.png", "width": 100, "height": 50},
            {"id": 2, "file_name": "b.png", "width": 100, "height": 50},
        ],
        "categories": [{"id": 3, "name": "litchi"}, {"id": 4, "name": "bunch"}, {"id": 5, "name": "leaf"}],
        "annotations": [
            {
                "id": 10,
                "image_id": 1,
                "category_id": 3,
                "bbox": [10, 5, 20, 15],
                "segmentation": [[10, 5, 30, 5, 20, 20]],
            },
            {"id": 11, "image_id": 1, "category_id": 4, "bbox": [0, 0, 50, 40]},
            {"id": 12, "image_id": 1, "category_id": 5, "bbox": [60, 0, 10, 10]},
            {
                "id": 13,
                "image_id": 2,
                "category_id": 3,
                "bbox": [1.5, 2.5, 3, 4],
                "segmentation": [[1.5, 2.5, 4.5, 2.5, 4.5, 6.5, 1.5, 6.5]],
            },
        ],
    }
    data.update(changes)
    path = tmp_path / "coco.json"
    path.write_text(json.dumps(data, indent=1))
    return path


_COCO_ROLES = {"litchi": "fruit", "bunch": "cluster", "leaf": "ignore"}


def test_coco_boxes_and_polygons(tmp_path):
    a, b = read_coco(_coco(tmp_path), _COCO_ROLES)
    assert a.image_path == tmp_path / "a.png" and a.image_size == (100, 50)
    np.testing.assert_array_equal(a.fruit_boxes, [[10, 5, 30, 20]])
    np.testing.assert_array_equal(a.cluster_boxes, [[0, 0, 50, 40]])
    np.testing.assert_array_equal(a.fruit_polygons[0], [[10, 5], [30, 5], [20, 20]])
    np.testing.assert_array_equal(b.fruit_boxes, [[1.5, 2.5, 4.5, 6.5]])
    assert len(b.cluster_boxes) == 0 and len(b.fruit_polygons) == 1


def test_coco_errors(tmp_path):
    bad = _coco(tmp_path, annotations=[{"id": 7, "image_id": 1, "category_id": 3, "bbox": [1, 2, -3, 4]}])
    with pytest.raises(DataError, match=r"coco\.json: annotations\[0\] \(id 7\): 'bbox' must be"):
        read_coco(bad, _COCO_ROLES)
    with pytest.warns(AnnotationWarning):
        out = read_coco(bad, _COCO_ROLES, lenient=True)
    assert [s.num_fruit for s in out] == [0, 0]
    with pytest.raises(DataError, match="category 'leaf' is not in the class mapping"):
        read_coco(_coco(tmp_path), {"litchi": "fruit", "bunch": "cluster"})
    (tmp_path / "broken.json").write_text('{"images": [\n  {"id": 1,,}\n]}')
    with pytest.raises(DataError, match=r"broken\.json:2: not valid JSON"):
        read_coco(tmp_path / "broken.json", _COCO_ROLES)


# ----------------------------------------------------------------------------- registry


def test_load_dataset_errors(tmp_path, monkeypatch):
    monkeypatch.setattr(datasets, "shared_data_root", lambda: None)
    with pytest.raises(DataError, match="LITCHI_SHARED_DATA"):
        load_dataset("hope_diamond")
    with pytest.raises(DataError, match="unknown dataset 'nope'"):
        load_dataset("nope")
    with pytest.raises(DataError, match="has no split 'val'"):
        load_dataset("hope_diamond", "val", root=tmp_path)
    (tmp_path / "images").mkdir()
    (tmp_path / "labels").mkdir()
    with pytest.raises(DataError, match="no images"):
        load_dataset(tmp_path)
    with pytest.raises(DataError, match="cannot tell the annotation format"):
        load_dataset(tmp_path / "labels")


def test_load_dataset_autodetects_folders(tmp_path):
    yolo = tmp_path / "yolo"
    (yolo / "images").mkdir(parents=True)
    (yolo / "labels").mkdir()
    _image(yolo / "images" / "a.png")
    (yolo / "labels" / "a.txt").write_text("0 0.1 0.2 0.5 0.2 0.3 0.8\n")
    (s,) = load_dataset(yolo)
    assert s.fruit_polygons is not None and s.num_fruit == 1
    voc = tmp_path / "voc"
    voc.mkdir()
    _image(voc / "tree.png", 100, 50)
    (voc / "tree.xml").write_text(_VOC.format(w=100, h=50, third="cluster"), encoding="utf-8")
    (s,) = load_dataset(voc)
    assert s.num_fruit == 3  # every class of an auto-detected VOC folder is fruit
    with pytest.raises(DataError, match="has fruit without a 'segmentation' polygon"):
        load_dataset(_coco(tmp_path))  # every category becomes fruit, and 'bunch' has no outline
    boxes_only = [{"id": 1, "image_id": 2, "category_id": 3, "bbox": [1, 2, 3, 4]}]
    (a, b) = load_dataset(_coco(tmp_path, annotations=boxes_only))
    assert (a.num_fruit, b.num_fruit) == (0, 1) and a.fruit_polygons is None


def test_on_tree_rule(tmp_path):
    leaves = _image(tmp_path / "leaves.png", 40, 40, colour=(40, 140, 40))
    white = _image(tmp_path / "white.png", 40, 40, colour=(250, 250, 250))
    img = np.full((40, 40, 3), 250, np.uint8)
    img[:, :30] = (40, 140, 40)  # 75% foliage, 25% white: on-tree
    write_image(tmp_path / "mixed.png", img)
    assert is_on_tree(leaves) and not is_on_tree(white) and is_on_tree(tmp_path / "mixed.png")


# ----------------------------------------------------------------------------- real data (MANIFEST counts)


def test_real_hope_diamond(shared_data, shared_set):
    shared_set("litchi", "hope_diamond")
    train, test = load_dataset("hope_diamond", "train"), load_dataset("hope_diamond", "test")
    assert (len(train), len(test)) == (140, 60)
    assert sum(len(s.cluster_boxes) for s in train + test) == 521
    assert all(s.fruit_boxes is None and s.fruit_polygons is None for s in train)
    base = shared_data / "litchi/hope_diamond/Calculate_picking_points/object_detect_data_voc"
    yolo = read_yolo_dir(base / "train_140/train_img", base / "labels_yolo_from_xml/train", {0: "ignore", 1: "cluster"})
    assert [s.image_path for s in yolo] == [s.image_path for s in train]
    for v, y in zip(train, yolo, strict=True):  # YOLO regenerated from the XML gives the same boxes
        np.testing.assert_allclose(y.cluster_boxes, v.cluster_boxes, atol=0.01)


def test_real_yisama(shared_set):
    shared_set("litchi", "yisama_lychee")
    shipped = load_dataset("yisama_lychee", "shipped_all")
    assert len(shipped) == 429 and sum(s.num_fruit for s in shipped) == 6775
    assert all(s.image_size == (512, 512) for s in shipped)
    train, test, every = (load_dataset("yisama_lychee", sp) for sp in ("train", "test", "all"))
    assert len(every) == 223  # images kept by the on-tree rule
    assert {s.image_path for s in train}.isdisjoint(s.image_path for s in test)
    assert {s.image_path for s in train} | {s.image_path for s in test} == {s.image_path for s in every}
    assert (len(train), len(test)) == (161, 62)
    off = load_dataset("yisama_lychee", "off_tree")  # the rest of the shipped images, none on-tree
    assert len(off) == 206 and not any(is_on_tree(s.image_path) for s in off)
    assert {s.image_path for s in off} | {s.image_path for s in every} == {s.image_path for s in shipped}


def test_real_gr1nc(shared_set):
    shared_set("litchi", "gr1nc_canopy")
    fruit = load_dataset("gr1nc_canopy")
    assert len(fruit) == 8 and sum(s.num_fruit for s in fruit) == 697
    mature = load_dataset("gr1nc_canopy", "mature")
    assert len(mature) == 5 and sum(s.num_fruit for s in mature) == 429
    assert all(s.image_path.stem.startswith("matureperiod") for s in mature)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        labelled = load_dataset("gr1nc_canopy", "labelled")
    assert len(labelled) == 16 and dataset_summary(labelled)["fruit"] == 697
    assert any("tree_201_xh7_20210319064500" in str(w.message) for w in caught)


def test_real_ataraxia(shared_set):
    shared_set("litchi", "ataraxia_closeups")
    train, test = load_dataset("ataraxia_closeups", "train"), load_dataset("ataraxia_closeups", "test")
    assert (len(train), len(test)) == (1088, 60)
    assert all(s.fruit_only and s.fruit_boxes is None for s in train + test)
    assert image_size(train[0].image_path) == (480, 270)


def test_synthetic_scenes(tmp_path):
    from litchi_torch.data.synthetic.dataset import read_dataset, read_scene, write_dataset

    write_dataset(tmp_path / "syn", 2, seed=0, size=(160, 120))
    samples = load_dataset(f"synthetic:{tmp_path / 'syn'}")
    assert len(samples) == 2 and len(load_dataset(tmp_path / "syn")) == 2
    for folder, s in zip(read_dataset(tmp_path / "syn"), samples, strict=True):
        scene = read_scene(folder)
        assert s.image_path == folder / "left.png" and s.condition == scene.truth["condition"]
        ids = [i for i in np.unique(scene.instances) if i > 0]
        assert s.num_fruit <= len(ids) and s.num_fruit >= len(ids) - 2  # a few fruit show as specks
        mask = polygons_to_mask(s.fruit_polygons, 120, 160)
        truth = scene.instances > 0
        assert (mask & truth).sum() / (mask | truth).sum() > 0.8
        np.testing.assert_array_equal(
            s.cluster_boxes, [c["box_left"] for c in scene.truth["clusters"] if c["box_left"]]
        )


def test_folds_split_a_dataset_for_cross_validation(tmp_path, capsys):
    """``@K/N`` keeps every N-th sample from the K-th, ``@~K/N`` the others: together, the whole set."""
    from litchi_torch.cli import main
    from litchi_torch.commands.train import load_samples
    from litchi_torch.data.datasets import select_fold

    (tmp_path / "images").mkdir()
    (tmp_path / "labels").mkdir()
    for k in range(7):
        _image(tmp_path / "images" / f"{k}.png")
        (tmp_path / "labels" / f"{k}.txt").write_text("0 0.5 0.5 0.2 0.2\n")
    folder = str(tmp_path)
    every = [s.image_path.name for s in load_samples([folder], False)]
    assert every == [f"{k}.png" for k in range(7)]
    assert [s.image_path.name for s in load_samples([f"{folder}@1/3"], False)] == ["1.png", "4.png"]
    rest = [s.image_path.name for s in load_samples([f"{folder}@~1/3"], False)]
    assert rest == ["0.png", "2.png", "3.png", "5.png", "6.png"]
    for bad in ("3/3", "1/0", "a/4", "1-4", ""):
        with pytest.raises(DataError, match="must be K/N or ~K/N"):
            select_fold(load_samples([folder], False), bad)
    with pytest.raises(DataError, match="is empty"):
        select_fold(load_samples([folder], False)[:1], "1/2")
    assert main(["train", "--data", f"{folder}@4/4", "--out", str(tmp_path / "b")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "@4/4" not in err and "'4/4'" in err and not (tmp_path / "b").exists()


def test_boxes_of_fruit_are_the_annotated_boxes_else_the_outlines():
    """One precedence for training, patches and evaluation: a COCO fruit's box over its outline."""
    outline = np.array([[10.0, 20.0], [30.0, 20.0], [30.0, 50.0], [10.0, 50.0]])
    both = Sample(image_path=Path("a.png"), fruit_boxes=np.array([[8.0, 18.0, 33.0, 52.0]]), fruit_polygons=(outline,))
    np.testing.assert_array_equal(both.boxes_of_fruit, [[8.0, 18.0, 33.0, 52.0]])
    np.testing.assert_array_equal(
        Sample(image_path=Path("a.png"), fruit_polygons=(outline,)).boxes_of_fruit, [[10.0, 20.0, 30.0, 50.0]]
    )
    assert Sample(image_path=Path("a.png")).boxes_of_fruit is None
    assert Sample(image_path=Path("a.png"), fruit_polygons=()).boxes_of_fruit.shape == (0, 4)
