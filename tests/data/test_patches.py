"""Patch builder: balance, determinism, placement, the disk format, errors, and the real sets."""

from __future__ import annotations

import dataclasses
import json

import cv2
import numpy as np
import pytest

from litchi_torch.config import Config, ImageConfig, TrainingConfig, load_config
from litchi_torch.data.annotations import Sample, boxes_to_mask, polygons_to_boxes, polygons_to_mask
from litchi_torch.data.datasets import load_dataset
from litchi_torch.data.patches import (
    CLUSTER_MIN_RED_SHARE,
    PatchSet,
    PatchWarning,
    build_patches,
    crop_patch,
    hard_negative_patches,
    square_crop_box,
)
from litchi_torch.errors import DataError
from litchi_torch.io import write_image

RADIUS = 10


def _cfg(fruit=6, background=6, **kw):
    return Config(training=TrainingConfig(fruit_patches=fruit, background_patches=background, **kw))


def _scene(path, centres, size=(200, 160), seed=0):
    """Green leafy noise with red discs (fruit) of radius RADIUS; returns the fruit boxes."""
    w, h = size
    rng = np.random.default_rng(seed)
    img = np.clip(rng.normal((40, 120, 40), 20, (h, w, 3)), 0, 255).astype(np.uint8)
    for cx, cy in centres:
        cv2.circle(img, (cx, cy), RADIUS, (220, 30, 40), -1)
    write_image(path, img)
    return np.array([[cx - RADIUS, cy - RADIUS, cx + RADIUS, cy + RADIUS] for cx, cy in centres], np.float64)


def _samples(tmp_path, n=3):
    layouts = [[(40, 40), (120, 60), (160, 120)], [(60, 100), (150, 30)], [(30, 130), (100, 80), (170, 90)]]
    out = []
    for i in range(n):
        path = tmp_path / f"scene{i}.png"
        out.append(Sample(path, fruit_boxes=_scene(path, layouts[i], seed=i), source="test", image_size=(200, 160)))
    return out


def test_square_crop_box_and_resize():
    assert square_crop_box(np.array([10, 20, 29, 29]), 100, 80) == (10, 15, 20)  # 20x10 px box: side 20, centred
    assert square_crop_box(np.array([-5, 0, 15, 10]), 100, 80) == (0, 0, 21)  # moved inside the image
    assert square_crop_box(np.array([10, 10, 200, 30]), 100, 80) == (20, 0, 80)  # at most the shorter side, inside
    img = np.random.default_rng(0).integers(0, 256, (90, 90, 3), dtype=np.uint8)
    np.testing.assert_array_equal(
        crop_patch(img, 5, 7, 80, 40), cv2.resize(img[7:87, 5:85], (40, 40), interpolation=cv2.INTER_AREA)
    )
    np.testing.assert_array_equal(
        crop_patch(img, 5, 7, 20, 40), cv2.resize(img[7:27, 5:25], (40, 40), interpolation=cv2.INTER_LINEAR)
    )


def test_balanced_and_deterministic(tmp_path):
    samples = _samples(tmp_path)
    a = build_patches(samples, _cfg(6, 6), seed=3)
    assert a.counts == {"fruit": 6, "background": 6}
    assert a.images.shape == (12, 40, 40, 3) and a.images.dtype == np.uint8 and a.labels.dtype == np.int64
    b = build_patches(samples, _cfg(6, 6), seed=3)
    np.testing.assert_array_equal(a.images, b.images)
    assert a.sources == b.sources
    c = build_patches(samples, _cfg(6, 6), seed=4)
    assert c.sources != a.sources
    # Spread over the images: three images, six fruit patches -> two from each.
    fruit_images = [s.image for s, lab in zip(a.sources, a.labels, strict=True) if lab == 1]
    assert sorted(fruit_images.count(str(s.image_path)) for s in samples) == [2, 2, 2]
    assert len({(s.image, s.box) for s in a.sources}) == 12  # no crop twice


def test_fruit_centred_and_background_away_from_fruit(tmp_path):
    samples = _samples(tmp_path)
    ps = build_patches(samples, _cfg(8, 30, background_max_overlap=0.05), seed=0)
    boxes = {str(s.image_path): s.fruit_boxes for s in samples}
    for patch, label, src in zip(ps.images, ps.labels, ps.sources, strict=True):
        x1, y1, x2, y2 = src.box
        assert x2 - x1 == y2 - y1  # square
        fruit = boxes[src.image]
        if label == 1:
            centre = np.array([(x1 + x2) / 2, (y1 + y2) / 2])
            d = np.min(np.hypot(*(centre[:, None] - fruit.reshape(-1, 2, 2).mean(axis=1).T)))
            assert d == 0  # centred on a fruit (crop side 21 px, resized to 40)
            assert x2 - x1 + 1 == 2 * RADIUS + 1
            assert patch[20, 20, 0] > 150 and patch[20, 20, 2] < 100  # red at the centre
        else:
            assert x2 - x1 + 1 == 2 * RADIUS + 1  # background at the fruit's scale
            mask = boxes_to_mask(fruit, 160, 200)
            assert mask[y1 : y2 + 1, x1 : x2 + 1].mean() <= 0.05


def test_polygons_are_the_exclusion_zone(tmp_path):
    path = tmp_path / "p.png"
    _scene(path, [(100, 80)])
    poly = np.array(
        [[100 + RADIUS * np.cos(t), 80 + RADIUS * np.sin(t)] for t in np.linspace(0, 2 * np.pi, 24, endpoint=False)]
    )
    sample = Sample(path, fruit_boxes=np.array([[90, 70, 110, 90.0]]), fruit_polygons=(poly,), image_size=(200, 160))
    ps = build_patches([sample], _cfg(1, 40, background_max_overlap=0.0), seed=0)
    mask = polygons_to_mask([poly], 160, 200)
    assert [s.kind for s in ps.sources].count("polygon") == 1
    for src in ps.sources[1:]:
        x1, y1, x2, y2 = src.box
        assert not mask[y1 : y2 + 1, x1 : x2 + 1].any()


def test_cluster_boxes_give_red_windows(tmp_path):
    path = tmp_path / "c.png"
    _scene(path, [(70, 50)])  # one red disc in the left part of a 60x40 cluster box
    cluster = np.array([[50.0, 30.0, 109.0, 69.0]])
    sample = Sample(path, fruit_boxes=None, cluster_boxes=cluster, image_size=(200, 160))
    ps = build_patches([sample], _cfg(1, 4), seed=0)
    (src,) = [s for s, lab in zip(ps.sources, ps.labels, strict=True) if lab == 1]
    x1, y1, x2, y2 = src.box
    assert src.kind == "cluster_red" and x2 - x1 + 1 == 16  # 0.4 * shorter side (40 px)
    assert 50 <= x1 and x2 <= 109 and 30 <= y1 and y2 <= 69
    disc = np.zeros((160, 200), np.uint8)
    cv2.circle(disc, (70, 50), RADIUS, 1, -1)
    assert disc[y1 : y2 + 1, x1 : x2 + 1].mean() >= CLUSTER_MIN_RED_SHARE
    for s in ps.sources[1:]:  # background avoids the whole cluster box
        assert boxes_to_mask(cluster, 160, 200)[s.box[1] : s.box[3] + 1, s.box[0] : s.box[2] + 1].mean() <= 0.05


def test_closeup_fruit_found_by_colour(tmp_path):
    img = np.full((120, 160, 3), (150, 150, 170), np.uint8)
    cv2.circle(img, (90, 50), 25, (200, 40, 50), -1)
    write_image(tmp_path / "close.png", img)
    closeup = Sample(tmp_path / "close.png", fruit_only=True)
    ps = build_patches([closeup, *_samples(tmp_path, 1)], _cfg(4, 4), seed=0)
    (src,) = [s for s in ps.sources if s.kind == "closeup"]
    np.testing.assert_allclose(src.box, (65, 25, 115, 75), atol=2)  # the disc, less the opening's trim
    assert all(s.kind != "background" or s.image != str(tmp_path / "close.png") for s in ps.sources)


def test_save_load_round_trip(tmp_path):
    ps = build_patches(_samples(tmp_path), _cfg(7, 9), seed=1)
    ps.save(tmp_path / "set")
    back = PatchSet.load(tmp_path / "set")
    np.testing.assert_array_equal(back.images, ps.images)
    np.testing.assert_array_equal(back.labels, ps.labels)
    assert back.sources == ps.sources and back.images.dtype == np.uint8
    meta = json.loads((tmp_path / "set" / "patches.json").read_text())
    assert meta["counts"] == {"fruit": 7, "background": 9} and meta["columns"] == 20
    grid = cv2.imread(str(tmp_path / "set" / "patches.png"))
    assert grid.shape == (40, 800, 3)  # 16 patches: one row of 20
    np.testing.assert_array_equal(grid[:, 40:80, ::-1], ps.images[1])
    write_image(tmp_path / "set" / "patches.png", np.zeros((40, 800, 3), np.uint8))
    with pytest.raises(DataError, match="checksum differs"):
        PatchSet.load(tmp_path / "set")


def test_stratified_split(tmp_path):
    ps = build_patches(_samples(tmp_path), _cfg(8, 12), seed=0)
    train, held = ps.split(0.25, seed=5)
    assert held.counts == {"fruit": 2, "background": 3} and train.counts == {"fruit": 6, "background": 9}
    assert {(s.image, s.box) for s in train.sources}.isdisjoint((s.image, s.box) for s in held.sources)
    again = ps.split(0.25, seed=5)[1]
    assert again.sources == held.sources
    with pytest.raises(DataError, match="heldout_fraction"):
        ps.split(1.0)


def test_shortfall_keeps_ratio(tmp_path):
    samples = _samples(tmp_path, 1)  # 3 fruit only
    with pytest.warns(PatchWarning, match="only 3 fruit and 6 non-fruit"):
        ps = build_patches(samples, _cfg(10, 20), seed=0)
    assert ps.counts == {"fruit": 3, "background": 6}


def test_errors(tmp_path):
    with pytest.raises(DataError, match="empty"):
        build_patches([], _cfg())
    (s,) = _samples(tmp_path, 1)
    no_fruit = Sample(s.image_path, fruit_boxes=np.zeros((0, 4)), image_size=(200, 160))
    with pytest.raises(DataError, match="no fruit patches"):
        build_patches([no_fruit], _cfg())
    img = np.full((120, 160, 3), (150, 150, 170), np.uint8)
    cv2.circle(img, (90, 50), 25, (200, 40, 50), -1)
    write_image(tmp_path / "close.png", img)
    with pytest.raises(DataError, match="no non-fruit patches"):
        build_patches([Sample(tmp_path / "close.png", fruit_only=True)], _cfg())
    (tmp_path / "broken.png").write_bytes(b"\x89PNG not really")
    broken = Sample(tmp_path / "broken.png", fruit_boxes=np.array([[1.0, 1, 20, 20]]))
    with pytest.raises(DataError, match="broken.png"):
        build_patches([broken, s], _cfg(2, 2), seed=0)
    with pytest.warns(PatchWarning, match="broken.png"):
        ps = build_patches([broken, s], _cfg(2, 2), seed=0, lenient=True)
    assert len(ps) == 4 and all("broken" not in p.image for p in ps.sources)
    wrong = dataclasses.replace(s, image_size=(400, 300))
    with pytest.raises(DataError, match="is for 400x300"):
        build_patches([wrong], _cfg())


def test_real_sets_give_balanced_patches(shared_set):
    cfg = load_config()
    for name in ("hope_diamond", "yisama_lychee", "gr1nc_canopy"):
        shared_set("litchi", name)
        samples = load_dataset(name)
        ps = build_patches(samples, cfg, seed=0)
        assert ps.counts == {"fruit": 150, "background": 150}, name
        by_path = {str(s.image_path): s for s in samples}
        for src, label in zip(ps.sources, ps.labels, strict=True):
            if label == 0:
                s = by_path[src.image]
                w, h = s.image_size
                if s.fruit_polygons is not None:
                    mask = polygons_to_mask(s.fruit_polygons, h, w)
                else:
                    mask = boxes_to_mask(s.fruit_boxes if s.fruit_boxes is not None else s.cluster_boxes, h, w)
                x1, y1, x2, y2 = src.box
                assert mask[y1 : y2 + 1, x1 : x2 + 1].mean() <= cfg.training.background_max_overlap + 1e-9


def test_context_crops_hold_the_patch_at_their_centre(tmp_path) -> None:
    """A context crop is the patch plus its surroundings: its centre, resized, is the patch itself."""
    import cv2

    from litchi_torch.data.patches import PatchSet, PatchSource, context_crops
    from litchi_torch.io import write_image

    rng = np.random.default_rng(0)
    image = rng.integers(0, 255, (120, 160, 3), dtype=np.uint8)
    write_image(tmp_path / "im.png", image)
    sources = (
        PatchSource(str(tmp_path / "im.png"), (40, 30, 79, 69), "background"),  # side 40: no resize
        PatchSource(str(tmp_path / "im.png"), (0, 0, 39, 39), "background"),
    )  # at the corner: edge repeated
    patches = PatchSet(np.stack([image[30:70, 40:80], image[0:40, 0:40]]), np.array([0, 0]), sources)
    crops = context_crops(patches, 8)
    assert crops.shape == (2, 56, 56, 3)
    np.testing.assert_array_equal(crops[0], image[22:78, 32:88])
    np.testing.assert_array_equal(crops[1, 8:48, 8:48], image[0:40, 0:40])
    np.testing.assert_array_equal(crops[1, 0, 8:48], image[0, 0:40])  # replicated top edge
    assert cv2.absdiff(crops[1, 8:48, 8:48], patches.images[1]).max() == 0


def _window_cfg(fruit_window, fruit=6, background=6, diameter=128.0, **kw):
    """Images 200 px wide: a 128 px fruit at the 640 px working width is a 40 px window here."""
    return Config(
        image=ImageConfig(fruit_diameter_px=diameter),
        training=TrainingConfig(fruit_patches=fruit, background_patches=background, fruit_window=fruit_window, **kw),
    )


def test_crop_patch_repeats_the_edge_beyond_the_border():
    img = np.random.default_rng(1).integers(0, 256, (30, 50, 3), dtype=np.uint8)
    padded = np.pad(img, ((10, 10), (10, 10), (0, 0)), mode="edge")  # reference: numpy's edge padding
    np.testing.assert_array_equal(crop_patch(img, -6, -4, 20, 20), padded[6:26, 4:24])
    np.testing.assert_array_equal(crop_patch(img, 40, 20, 16, 16), padded[30:46, 50:66])


def test_expected_fruit_window_is_the_inference_window(tmp_path):
    """fruit_window: expected -> a window of the configured fruit size centred on each fruit, not resized."""
    samples = _samples(tmp_path)
    ps = build_patches(samples, _window_cfg("expected"), seed=0)
    images = {str(s.image_path): cv2.cvtColor(cv2.imread(str(s.image_path)), cv2.COLOR_BGR2RGB) for s in samples}
    boxes = {str(s.image_path): s.fruit_boxes for s in samples}
    for patch, label, src in zip(ps.images, ps.labels, ps.sources, strict=True):
        x1, y1, x2, y2 = src.box
        assert x2 - x1 + 1 == 40 and y2 - y1 + 1 == 40  # 128 px * 200 / 640
        padded = np.pad(images[src.image], ((40, 40), (40, 40), (0, 0)), mode="edge")
        np.testing.assert_array_equal(patch, padded[y1 + 40 : y2 + 41, x1 + 40 : x2 + 41])
        if label == 1:
            centres = boxes[src.image].reshape(-1, 2, 2).mean(axis=1)  # (cx, cy) of each fruit box
            # a 21 px fruit box centred at (cx, cy): the 40 px window starts at cx - 19.5, rounded half up
            assert [x1, y1] in np.floor(centres - 19.5 + 0.5).astype(int).tolist()
            assert patch[19:21, 19:21, 0].min() > 150  # the red disc, at its own 21 px size
            assert patch[0, 0, 1] > patch[0, 0, 0] or patch[-1, -1, 1] > patch[-1, -1, 0]  # leaves around it
    path = tmp_path / "border.png"
    corner = Sample(path, fruit_boxes=_scene(path, [(12, 150)]), image_size=(200, 160))
    edge = build_patches([corner], _window_cfg("expected", 1, 1), seed=0)
    assert edge.sources[0].box == (-7, 131, 32, 170)  # centred on the fruit, not moved inside the image
    padded = np.pad(cv2.cvtColor(cv2.imread(str(path)), cv2.COLOR_BGR2RGB), ((40, 40), (40, 40), (0, 0)), mode="edge")
    np.testing.assert_array_equal(edge.images[0], padded[171:211, 33:73])


def test_median_fruit_window_takes_the_image_median(tmp_path):
    path = tmp_path / "m.png"
    _scene(path, [(50, 50), (120, 60)])
    boxes = np.array([[40, 40, 60, 60], [105, 45, 135, 75], [150, 100, 180, 130.0]])  # squares of 21, 31, 31 px
    sample = Sample(path, fruit_boxes=boxes, image_size=(200, 160))
    ps = build_patches([sample], _window_cfg("median", 3, 3), seed=0)
    assert {s.box[2] - s.box[0] + 1 for s in ps.sources} == {int(np.median([21, 31, 31]))}
    fruit = sorted(s.box for s, lab in zip(ps.sources, ps.labels, strict=True) if lab == 1)
    assert fruit == [(35, 35, 65, 65), (105, 45, 135, 75), (150, 100, 180, 130)]  # the 21 px fruit, small in its window


def _nearest_fruit_distance(mask, x, y):
    """Reference: brute-force Euclidean distance (px) from pixel (x, y) to the nearest True pixel."""
    ys, xs = np.nonzero(mask)
    return float(np.min(np.hypot(xs - x, ys - y)))


def test_near_miss_windows_sit_just_off_the_fruit(tmp_path):
    path = tmp_path / "n.png"
    _scene(path, [(100, 80), (121, 80)])  # two touching discs
    polys = tuple(
        np.array(
            [[cx + RADIUS * np.cos(t), 80 + RADIUS * np.sin(t)] for t in np.linspace(0, 2 * np.pi, 32, endpoint=False)]
        )
        for cx in (100, 121)
    )
    sample = Sample(path, fruit_boxes=polygons_to_boxes(polys), fruit_polygons=polys, image_size=(200, 160))
    cfg = _window_cfg("expected", 2, 30, near_miss_share=1.0, near_miss_distance_px=[2.0, 8.0])
    ps = build_patches([sample], cfg, seed=0)
    near = [s for s in ps.sources if s.kind == "near_miss"]
    assert len(near) == 30 and ps.counts == {"fruit": 2, "background": 30}  # share 1: every non-fruit patch
    mask = polygons_to_mask(polys, 160, 200)
    for src in near:
        x1, y1, x2, _ = src.box
        assert x2 - x1 + 1 == 40
        cx, cy = x1 + 19, y1 + 19  # the centre pixel: (side - 1) // 2 from the corner
        assert not mask[cy, cx]
        assert 2.0 - 1e-3 <= _nearest_fruit_distance(mask, cx, cy) <= 8.0 + 1e-3  # side 40: no scaling
    assert max(mask[s.box[1] : s.box[3] + 1, s.box[0] : s.box[2] + 1].mean() for s in near) > 0.05  # overlap allowed
    half_cfg = dataclasses.replace(cfg, training=dataclasses.replace(cfg.training, near_miss_share=0.5))
    half = build_patches([sample], half_cfg, seed=0)
    assert ps.kinds == {"polygon": 2, "near_miss": 30}
    assert 0 < half.kinds["near_miss"] < 30 and half.kinds["near_miss"] + half.kinds["background"] == 30


def test_near_miss_distance_scales_with_the_window(tmp_path):
    path = tmp_path / "s.png"
    _scene(path, [(100, 80)])
    sample = Sample(path, fruit_boxes=np.array([[90, 70, 110, 90.0]]), image_size=(200, 160))
    cfg = _window_cfg("expected", 1, 20, diameter=256.0, near_miss_share=1.0, near_miss_distance_px=[4.0, 6.0])
    ps = build_patches([sample], cfg, seed=0)  # window 80 px: distances 8-12 px
    mask = boxes_to_mask(sample.fruit_boxes, 160, 200)  # boxes only: the box is the fruit
    for src in ps.sources[1:]:
        assert src.kind == "near_miss" and src.box[2] - src.box[0] + 1 == 80
        assert 8.0 - 1e-3 <= _nearest_fruit_distance(mask, src.box[0] + 39, src.box[1] + 39) <= 12.0 + 1e-3


def test_window_modes_off_by_default():
    tc = load_config().training
    assert tc.fruit_window == "box" and tc.near_miss_share == 0.0


def _redness(rgb: np.ndarray) -> np.ndarray:
    """A stand-in classifier: fruit probability from how red a pixel is."""
    return np.clip((rgb[..., 0].astype(np.float64) - rgb[..., 1]) / 150.0, 0.0, 1.0)


def test_hard_negatives_are_confident_windows_off_the_fruit(tmp_path):
    samples = _samples(tmp_path, 2)
    # An unannotated red square (a "decoy": a red leaf, say) in the first image.
    img = cv2.imread(str(samples[0].image_path))[..., ::-1].copy()
    img[100:150, 60:110] = (200, 40, 60)
    write_image(samples[0].image_path, img)
    cfg = _cfg(fruit=4, background=4)
    mined = hard_negative_patches(samples, cfg, _redness, want=4, max_images=10)
    assert mined is not None and 1 <= len(mined) <= 4
    assert set(mined.kinds) == {"hard_negative"} and (mined.labels == 0).all()
    fruit = boxes_to_mask(samples[0].fruit_boxes, 160, 200)
    for src in mined.sources:
        x1, y1, x2, y2 = src.box
        assert src.image == str(samples[0].image_path)  # the decoy is the only red off the fruit
        assert fruit[y1 : y2 + 1, x1 : x2 + 1].mean() <= cfg.training.background_max_overlap
        # the window's centre lies on the decoy
        assert 100 <= (y1 + y2) / 2 < 150 and 60 <= (x1 + x2) / 2 < 110
    centres = np.array([((s.box[0] + s.box[2]) / 2, (s.box[1] + s.box[3]) / 2) for s in mined.sources])
    side = mined.sources[0].box[2] - mined.sources[0].box[0] + 1
    for i in range(len(centres)):
        for j in range(i):
            assert np.abs(centres[i] - centres[j]).max() >= side / 2
    # Joining keeps every patch and its source.
    joined = build_patches(samples, cfg).extended(mined)
    assert joined.kinds["hard_negative"] == len(mined) and len(joined.sources) == len(joined)


def test_no_hard_negatives_from_images_without_per_fruit_annotation(tmp_path):
    samples = _samples(tmp_path, 1)
    boxes_only = dataclasses.replace(samples[0], fruit_boxes=None, cluster_boxes=samples[0].fruit_boxes)
    assert hard_negative_patches([boxes_only], _cfg(), _redness, want=4, max_images=10) is None
    # A model that sees no fruit anywhere gives none either.
    assert hard_negative_patches(samples, _cfg(), lambda rgb: np.zeros(rgb.shape[:2]), want=4, max_images=10) is None
