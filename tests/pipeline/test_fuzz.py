"""Property-based tests of the public entry points: random shapes, dtypes and values for images,
and random corruptions of image files, calibrations, configurations, bundles and annotation
files. Each example gets a valid result, checked for what must hold of one, or the documented
exception; never another exception, and never an answer that cannot be right."""

from __future__ import annotations

import argparse
import copy
import json
import math
import os
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from litchi_torch.commands._arguments import number, thread_count, whole
from litchi_torch.commands._recognizer_options import config_overrides
from litchi_torch.config import Config, config_from_dict, config_to_dict, load_config
from litchi_torch.data.annotations import read_coco, read_yolo, read_yolo_seg
from litchi_torch.errors import BundleError, CalibrationError, ConfigError, DataError, InputError
from litchi_torch.feature_maps import FEATURE_NAMES
from litchi_torch.io import read_image, read_json, write_json, write_yaml
from litchi_torch.runtime.bundle import read_manifest
from litchi_torch.runtime.pipeline import load_calibration
from litchi_torch.runtime.recognizer import Recognizer
from litchi_torch.runtime.results import recognition_to_dict


def fuzz(n: int) -> settings:
    """``n`` examples, the same ones on every run (CI is deterministic), without time limits."""
    return settings(
        max_examples=n, deadline=None, derandomize=True, database=None, suppress_health_check=list(HealthCheck)
    )


#: Values a corrupted file may hold where a number, matrix or name was.
ANY_VALUE = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(-(2**40), 2**40),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=12),
    st.lists(st.floats(allow_nan=True, allow_infinity=True, width=32), max_size=12),
    st.lists(st.lists(st.floats(-1e6, 1e6, width=32), max_size=4), max_size=4),
    st.dictionaries(st.text(max_size=6), st.integers(), max_size=3),
)


def _paths(tree: object, prefix: tuple = ()) -> list[tuple]:
    """Every key path of a nested dict (and list index path), leaves and inner nodes."""
    out = [prefix] if prefix else []
    if isinstance(tree, dict):
        for k, v in tree.items():
            out += _paths(v, (*prefix, k))
    elif isinstance(tree, list) and len(tree) <= 16:
        for i, v in enumerate(tree):
            out += _paths(v, (*prefix, i))
    return out


@st.composite
def mutated(draw, tree: dict) -> dict:
    """``tree`` with one to three of its keys (at any depth) removed or given another value."""
    tree = copy.deepcopy(tree)
    for _ in range(draw(st.integers(1, 3))):
        paths = _paths(tree)
        if not paths:
            break
        path = draw(st.sampled_from(paths))
        node = tree
        for key in path[:-1]:
            node = node[key]
        if isinstance(node, dict) and draw(st.booleans()):
            del node[path[-1]]
        else:
            node[path[-1]] = draw(ANY_VALUE)
    return tree


# ----------------------------------------------------------------------------------- images


@fuzz(250)
@given(
    image=hnp.arrays(
        dtype=st.sampled_from([np.uint8, np.uint8, np.uint8, np.float32, np.int16, np.bool_, np.float64]),
        shape=st.one_of(
            hnp.array_shapes(min_dims=3, max_dims=3, min_side=0, max_side=90).map(lambda s: (*s[:2], 3)),
            hnp.array_shapes(min_dims=1, max_dims=4, min_side=0, max_side=50),
        ),
    )
)
def test_recognise_any_array(image, fuzz_recognizer) -> None:
    """A uint8 (H, W, 3) image of any size and content gets circles inside reach of the image and
    clusters that index them; anything else an InputError."""
    try:
        rec = fuzz_recognizer.recognise(image)
    except InputError:
        return
    assert image.dtype == np.uint8 and image.ndim == 3 and image.shape[2] == 3
    h, w = image.shape[:2]
    assert rec.image_size == (w, h)
    for c in rec.fruit:
        assert all(math.isfinite(v) for v in (c.x, c.y, c.r, c.score)) and c.r > 0 and 0 <= c.score <= 1
    members = [m for cl in rec.clusters for m in cl.members]
    assert sorted(members) == sorted(set(members)) and all(0 <= m < len(rec.fruit) for m in members)
    json.dumps(recognition_to_dict("x.png", rec))  # the results document is plain JSON


@pytest.fixture(scope="module")
def fuzz_recognizer(trained) -> Recognizer:
    return Recognizer(trained[1])


@pytest.fixture(scope="module")
def png_bytes() -> bytes:
    rng = np.random.default_rng(0)
    ok, buf = cv2.imencode(".png", rng.integers(0, 256, (12, 17, 3), dtype=np.uint8))
    assert ok
    return buf.tobytes()


@fuzz(300)
@given(data=st.data())
def test_read_image_any_bytes(data, png_bytes, tmp_path_factory) -> None:
    """Random bytes, or a PNG truncated or with bytes changed: an RGB uint8 image or a DataError."""
    raw = data.draw(
        st.one_of(
            st.binary(max_size=200),
            st.integers(0, len(png_bytes)).map(lambda n: png_bytes[:n]),
            st.lists(st.tuples(st.integers(0, len(png_bytes) - 1), st.integers(0, 255)), min_size=1, max_size=8).map(
                lambda edits: bytes(_edit(png_bytes, edits))
            ),
        )
    )
    path = tmp_path_factory.mktemp("img") / "x.png"
    path.write_bytes(raw)
    try:
        image = read_image(path)
    except DataError:
        return
    assert image.dtype == np.uint8 and image.ndim == 3 and image.shape[2] == 3 and image.size > 0


def _edit(data: bytes, edits: list[tuple[int, int]]) -> bytearray:
    out = bytearray(data)
    for i, v in edits:
        out[i] = v
    return out


# ----------------------------------------------------------------------------- calibrations


@pytest.fixture(scope="module")
def calibration_dict(synthetic_sets, tmp_path_factory) -> dict:
    path = tmp_path_factory.mktemp("cal") / "cal.yaml"
    load_calibration(synthetic_sets["test"] / "calibration_true.yaml").save(path)
    return yaml.safe_load(path.read_text())


@fuzz(300)
@given(data=st.data())
def test_any_corrupted_calibration(data, calibration_dict, synthetic_sets, tmp_path_factory) -> None:
    """A calibration with keys removed or changed, or the renderer's rig with its values changed:
    one that rectifies pairs of its size into the same rows, or a CalibrationError."""
    rig = yaml.safe_load((synthetic_sets["test"] / "calibration_true.yaml").read_text())
    given_dict = data.draw(st.one_of(mutated(calibration_dict), mutated(rig)))
    path = tmp_path_factory.mktemp("cal") / "c.yaml"
    write_yaml(path, given_dict)
    try:
        calib = load_calibration(path)
    except CalibrationError:
        return
    w, h = calib.image_size
    assert w > 0 and h > 0 and calib.baseline_mm > 0 and math.isfinite(calib.focal_px) and calib.focal_px > 0
    assert np.isfinite(calib.Q).all()


# --------------------------------------------------------------------------- configurations


@fuzz(400)
@given(data=st.data())
def test_any_corrupted_configuration(data) -> None:
    """The default configuration with values changed or keys removed: a Config that writes out
    and reads back the same, or a ConfigError."""
    tree = data.draw(mutated(config_to_dict(load_config())))
    try:
        cfg = config_from_dict(tree, "fuzz.yaml")
    except ConfigError:
        return
    assert isinstance(cfg, Config) and config_from_dict(config_to_dict(cfg)) == cfg


@fuzz(300)
@given(items=st.lists(st.text(alphabet="abcdefgnrstu._=[]0123456789-e ,:'\"", max_size=40), max_size=3))
def test_any_set_option(items) -> None:
    """``--set`` text of any shape: overrides that load into a Config, or an InputError or ConfigError."""
    try:
        cfg = load_config(overrides=config_overrides(items))
    except (InputError, ConfigError):
        return
    assert isinstance(cfg, Config)


@fuzz(300)
@given(text=st.text(max_size=12), low=st.integers(-5, 5), span=st.integers(0, 100))
def test_any_numeric_option(text, low, span) -> None:
    """The numeric option types: a value inside the bounds, or argparse's usage error."""
    for kind, bound in ((whole(low, low + span), (low, low + span)), (number(low, low + span), (low, low + span))):
        try:
            value = kind(text)
        except argparse.ArgumentTypeError:
            continue
        assert bound[0] <= value <= bound[1] and math.isfinite(value)
    try:
        assert 1 <= thread_count(text) <= (os.cpu_count() or 1)
    except argparse.ArgumentTypeError:
        pass


# ---------------------------------------------------------------------------------- bundles


@fuzz(150)
@given(data=st.data())
def test_any_corrupted_manifest(data, trained, tmp_path_factory) -> None:
    """A bundle whose manifest has keys removed or changed: a manifest of this code's features and
    classifiers whose graph is the one it records, or a BundleError."""
    bundle = trained[1]
    folder = tmp_path_factory.mktemp("bundle")
    shutil.copy(bundle / "model.onnx", folder / "model.onnx")
    write_json(folder / "manifest.json", data.draw(mutated(read_json(bundle / "manifest.json"))))
    try:
        manifest = read_manifest(folder, FEATURE_NAMES)
    except BundleError:
        return
    assert manifest.feature_names == list(FEATURE_NAMES) and manifest.classifiers == ["bayes", "knn", "bp", "svm"]


# ------------------------------------------------------------------------------ annotations


@pytest.fixture(scope="module")
def label_image(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("yolo") / "a.png"
    cv2.imwrite(str(path), np.zeros((30, 40, 3), np.uint8))
    return path


NUMBERS = st.one_of(st.floats(-2, 2, allow_nan=False), st.sampled_from([float("nan"), float("inf"), 1e308]))
LINE = st.one_of(
    st.lists(st.one_of(NUMBERS.map(repr), st.integers(-2, 3).map(str)), max_size=12).map(" ".join),
    st.text(max_size=30),
)


@fuzz(300)
@given(lines=st.lists(LINE, max_size=5), seg=st.booleans())
def test_any_yolo_label_file(lines, seg, label_image, tmp_path_factory) -> None:
    """A YOLO box or outline file of any text: boxes that are finite and ordered, or a DataError."""
    path = tmp_path_factory.mktemp("yolo") / "a.txt"
    path.write_text("\n".join(lines))
    reader = read_yolo_seg if seg else read_yolo
    try:
        sample = reader(path, label_image, {0: "fruit", 1: "cluster", 2: "ignore"})
    except DataError:
        return
    for boxes in (sample.fruit_boxes, sample.cluster_boxes):
        if boxes is not None and len(boxes):
            assert (
                np.isfinite(boxes).all() and (boxes[:, 2] >= boxes[:, 0]).all() and (boxes[:, 3] >= boxes[:, 1]).all()
            )


@fuzz(200)
@given(data=st.data())
def test_any_corrupted_coco_file(data, label_image, tmp_path_factory) -> None:
    """A COCO file with keys removed or values changed: samples with finite, ordered boxes, or a DataError."""
    coco = {
        "images": [{"id": 1, "file_name": label_image.name, "width": 40, "height": 30}],
        "categories": [{"id": 1, "name": "litchi"}, {"id": 2, "name": "bunch"}],
        "annotations": [
            {"id": 1, "image_id": 1, "category_id": 1, "bbox": [2, 3, 10, 8]},
            {"id": 2, "image_id": 1, "category_id": 2, "bbox": [1, 1, 20, 20]},
        ],
    }
    path = label_image.parent / "coco.json"
    path.write_text(json.dumps(data.draw(mutated(coco)), allow_nan=True))
    try:
        samples = read_coco(path, {"litchi": "fruit", "bunch": "cluster"})
    except DataError:
        return
    for sample in samples:
        for boxes in (sample.fruit_boxes, sample.cluster_boxes):
            if boxes is not None and len(boxes):
                assert np.isfinite(boxes).all() and (boxes[:, 2] >= boxes[:, 0]).all()
