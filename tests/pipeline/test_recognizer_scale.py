"""The recogniser's working scale and per-image estimates on a small synthetic set: the fruit
size and aspect estimates, stretched images, and the limits that keep the working image usable."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from litchi_torch.cli import main
from litchi_torch.errors import InputError
from litchi_torch.io import read_image, read_json
from litchi_torch.runtime.coordinates import MIN_FRUIT_PX, aspect_limits
from litchi_torch.runtime.recognizer import Recognizer


def _scene(sets, k: int = 0) -> Path:
    return sets["test"] / "scenes" / f"{k:04d}"


def test_fruit_diameter_estimate_is_near_the_true_size(trained, synthetic_sets) -> None:
    """``--fruit-diameter auto``: each scene's estimate is near its true median fruit diameter, and
    recognition then runs at it. (The estimate rests on the classifiers' maps at the configured
    size, so it refines that size rather than finding one far from it.)"""
    _, bundle = trained
    rec = Recognizer(bundle, fruit_diameter_px="auto")
    assert rec.cfg.image.estimate_fruit_diameter
    errors = []
    for k in range(3):
        scene = _scene(synthetic_sets, k)
        image = read_image(scene / "left.png")
        truth = read_json(scene / "truth.json")
        radii = np.array([f["circle_left"][2] for f in truth["fruit"] if f["visible_fraction_left"] > 0.5])
        true_d = 2 * np.sum(radii**3) / np.sum(radii**2)  # the estimate's definition: area-weighted
        est = rec.estimate_fruit_diameter(image)
        if est is not None:
            errors.append(abs(est / true_d - 1))
            assert rec.recognise(image).fruit_diameter_px == pytest.approx(est)
    assert errors and np.median(errors) < 0.2, errors
    fixed = Recognizer(bundle, fruit_diameter_px=33.0).recognise(read_image(_scene(synthetic_sets) / "left.png"))
    assert fixed.fruit_diameter_px == 33.0


def test_stretched_image_labels_map_back_as_rectangles(trained, synthetic_sets) -> None:
    """A scene stretched 1.6x vertically (as web sets squash photos): at ``fruit_aspect`` 1.6 its
    working image is the unstretched scene's, and its labels are 1.6:1 rectangles around the
    circles."""
    _, bundle = trained
    image = read_image(_scene(synthetic_sets, 1) / "left.png")
    h, w = image.shape[:2]
    tall = cv2.resize(image, (w, round(h * 1.6)), interpolation=cv2.INTER_LINEAR)
    plain, stretched = Recognizer(bundle), Recognizer(bundle, fruit_aspect=1.6)
    work, (sx, sy) = plain.working_image(image)
    work_tall, (tx, ty) = stretched.working_image(tall)
    assert work_tall.shape == work.shape and (tx, ty) == pytest.approx((sx, sx / 1.6))
    assert np.mean(np.abs(work_tall.astype(float) - work)) < 3.0  # grey levels, resampling only
    got = stretched.recognise(tall)
    assert got.fruit and got.fruit_aspect == 1.6
    boxes = np.array([c.box for c in got.fruit])
    np.testing.assert_allclose(boxes[:, 2] - boxes[:, 0], [2 * c.r for c in got.fruit], rtol=1e-6)  # r: half-width
    np.testing.assert_allclose((boxes[:, 3] - boxes[:, 1]) / (boxes[:, 2] - boxes[:, 0]), 1.6, rtol=1e-3)
    np.testing.assert_allclose((boxes[:, :2] + boxes[:, 2:]) / 2, [(c.x, c.y) for c in got.fruit], atol=0.5)
    # ``auto`` recognises at its estimate (its accuracy is tested in tests/recognition/test_aspect.py:
    # this small bundle's maps are too rough for it).
    auto = Recognizer(bundle, fruit_aspect="auto")
    assert auto.cfg.image.estimate_fruit_aspect
    assert auto.recognise(tall).fruit_aspect == pytest.approx(auto.image_config(tall).image.fruit_aspect)
    one_step = Recognizer(bundle, fruit_aspect="auto", overrides={"image": {"aspect_steps": 1}})
    assert one_step.image_config(tall).image.fruit_aspect == pytest.approx(one_step.estimate_fruit_aspect(tall) or 1.0)


def test_aspect_limits_keep_the_working_image_a_window_across(trained) -> None:
    """An estimated aspect is clipped where the working image would get thinner than the window."""
    _, bundle = trained
    rec = Recognizer(bundle)
    wide = np.zeros((100, 1000, 3), np.uint8)
    lo, hi = aspect_limits(1000, 100, rec.cfg)
    assert hi == pytest.approx(100 * 640 / (40 * 1000)) and lo == 0.25
    work, _ = rec.working_image(wide, rec.cfg.with_fruit_aspect(hi))
    assert work.shape[0] >= 40
    with pytest.raises(InputError, match="fruit aspect nearer 1"):
        rec.working_image(wide, rec.cfg.with_fruit_aspect(hi * 1.1))
    assert aspect_limits(640, 480, rec.cfg) == (0.25, 4.0)


def test_an_image_too_small_for_its_fruit_is_refused(trained, tmp_path, capsys) -> None:
    """An image in which the expected fruit would be under 4 px is refused, not enlarged over ten
    times into circles of noise; at 4 px it is recognised, and a larger --fruit-diameter admits it."""
    _, bundle = trained
    rec = Recognizer(bundle)
    noise = np.random.default_rng(0).integers(0, 256, (12, 8, 3), np.uint8)
    # Fitted into 640x480 it is 320x480 (x40), so a 40 px fruit there is 1x1 px here.
    with pytest.raises(InputError, match=r"8x12 px is too small: a fruit of the expected size would be 1\.0x1\.0 px"):
        rec.recognise(noise)
    assert MIN_FRUIT_PX == 4.0
    colour = np.random.default_rng(1).integers(0, 256, (48, 64, 3), np.uint8)
    rec.recognise(colour)  # x10: a 4 px fruit
    with pytest.raises(InputError, match="too small"):
        rec.recognise(colour[:47, :63])
    Recognizer(bundle, fruit_diameter_px=160.0).recognise(noise)  # 4x4 px
    path = tmp_path / "tiny.png"
    cv2.imwrite(str(path), noise)
    assert main(["detect", str(path), "--model", str(bundle), "--out", str(tmp_path / "r.json")]) == 2
    err = capsys.readouterr().err.strip()
    assert (
        len(err.splitlines()) == 1
        and f"{path}: image of 8x12 px is too small" in err
        and not (tmp_path / "r.json").exists()
    )
