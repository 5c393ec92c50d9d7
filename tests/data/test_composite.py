"""Copy-paste compositing: the cuts, the colour jitter against colorsys, the truth of the pasted fruit,
determinism for a seed, and the ``composite`` command."""

from __future__ import annotations

import colorsys
from pathlib import Path

import cv2
import numpy as np
import pytest

from litchi_torch.cli import main
from litchi_torch.data.annotations import Sample, polygons_to_boxes
from litchi_torch.data.composite import (
    CompositeParams,
    Cut,
    LightParams,
    cut_fruit,
    paste,
    recolour,
    relight,
    write_composites,
)
from litchi_torch.data.datasets import load_dataset
from litchi_torch.io import write_image

GREEN, RED = (40, 120, 40), (200, 30, 40)


def _disc(cx: float, cy: float, r: float, n: int = 48) -> np.ndarray:
    t = np.linspace(0, 2 * np.pi, n, endpoint=False)
    return np.column_stack([cx + r * np.cos(t), cy + r * np.sin(t)])


def _photo(discs: list[tuple[float, float, float]], size: int = 160) -> tuple[np.ndarray, list[np.ndarray]]:
    """A green ``size`` x ``size`` photograph with red discs and their outlines."""
    image = np.full((size, size, 3), GREEN, np.uint8)
    polygons = [_disc(*d) for d in discs]
    for p in polygons:
        cv2.fillPoly(image, [np.round(p).astype(np.int32)], RED)
    return image, polygons


@pytest.fixture
def photos(tmp_path: Path) -> list[Sample]:
    """Three annotated photographs on disk: separate fruit and one touching pair each."""
    samples = []
    for i in range(3):
        image, polygons = _photo([(40, 40, 14 + i), (110, 50, 12), (80 + 2 * i, 115, 13), (106 + 2 * i, 115, 13)])
        path = tmp_path / "photos" / f"{i}.png"
        path.parent.mkdir(exist_ok=True)
        write_image(path, image)
        samples.append(Sample(path, fruit_polygons=tuple(polygons), image_size=(160, 160)))
    return samples


NEUTRAL = CompositeParams(
    size=(192, 160),
    hue_shift=(0.0, 0.0),
    saturation=(1.0, 1.0),
    value=(1.0, 1.0),
    leaves=(0, 0),
    white_balance=(1.0, 1.0),
    blur_p=0.0,
    noise_sigma=(0.0, 0.0),
    jpeg_quality=(95, 95),
    diameter_px=(16.0, 40.0),
    min_visible=0.0,  # a fruit hidden in part keeps its truth, so every red pixel is some fruit's
)


def test_cut_fruit_gives_single_fruit_and_touching_clusters() -> None:
    image, polygons = _photo([(40, 40, 14), (110, 50, 12), (80, 115, 13), (106, 115, 13), (3, 150, 10)])
    fruit, clusters = cut_fruit(image, polygons)
    assert len(fruit) == 4  # the disc cut by the border is left out
    assert len(clusters) == 1 and len(clusters[0].polygons) == 2
    pair = clusters[0]
    assert pair.alpha.shape == pair.rgb.shape[:2] == (27, 53)
    np.testing.assert_allclose(pair.diameter, 26.0, atol=1.0)
    for cut in fruit:  # each cut is the disc's box, red inside, its outline in the cut's frame
        box = polygons_to_boxes(cut.polygons)[0]
        assert box.min() >= -0.5 and box[2] <= cut.alpha.shape[1] + 0.5 and box[3] <= cut.alpha.shape[0] + 0.5
        centre = cut.rgb[cut.rgb.shape[0] // 2, cut.rgb.shape[1] // 2]
        assert tuple(centre) == RED and cut.alpha[cut.alpha.shape[0] // 2, cut.alpha.shape[1] // 2] == 1.0


@pytest.mark.parametrize("shift, saturation, value", [(0, 1, 1), (40, 1, 1), (-30, 0.5, 1.2), (120, 0.8, 0.7)])
def test_recolour_matches_colorsys(shift: float, saturation: float, value: float) -> None:
    rng = np.random.default_rng(0)
    rgb = rng.integers(30, 226, (6, 7, 3), dtype=np.uint8)
    got = recolour(rgb, shift, saturation, value).astype(float)
    want = np.empty_like(got)
    for idx in np.ndindex(rgb.shape[:2]):
        h, s, v = colorsys.rgb_to_hsv(*(rgb[idx] / 255.0))
        r, g, b = colorsys.hsv_to_rgb((h + shift / 360.0) % 1.0, min(s * saturation, 1.0), min(v * value, 1.0))
        want[idx] = np.array([r, g, b]) * 255
    # OpenCV's 8-bit HSV holds hue in 2-degree steps: a few grey levels on saturated colours.
    np.testing.assert_allclose(got, want, atol=9)
    assert np.abs(got - want).mean() < 2.5


def test_recolour_turns_pure_colours() -> None:
    red = np.array([[[255, 0, 0]]], np.uint8)
    assert recolour(red, 120, 1, 1).tolist() == [[[0, 255, 0]]]
    assert recolour(red, -120, 1, 1).tolist() == [[[0, 0, 255]]]
    assert recolour(red, 0, 0, 1).tolist() == [[[255, 255, 255]]]


def _smooth(seed: int = 0) -> np.ndarray:
    """A smooth ``(48, 64, 3)`` uint8 image, which JPEG keeps within a few grey levels."""
    noise = np.random.default_rng(seed).random((48, 64, 3)).astype(np.float32)
    return np.clip(40 + 170 * cv2.GaussianBlur(noise, (0, 0), 6) / 1.0, 0, 255).astype(np.uint8)


def _still(**changes) -> LightParams:
    """Light that changes nothing but what ``changes`` says (JPEG at its best quality)."""
    base = dict(gain=(1, 1), gamma=(1, 1), hue_shift=(0, 0), saturation=(1, 1), white_balance=(1, 1), blur_p=0.0)
    return LightParams(**{**base, "noise_sigma": (0, 0), "jpeg_quality": (100, 100), **changes})


def test_relight_is_the_image_under_still_light_and_a_tone_curve_by_hand() -> None:
    image = _smooth()
    same = relight(image, np.random.default_rng(0), _still())
    assert same.shape == image.shape and same.dtype == np.uint8
    # 8-bit HSV and JPEG round trips: a few grey levels at most, under one on the mean.
    assert np.abs(same.astype(int) - image).max() <= 6 and np.abs(same.astype(int) - image).mean() < 1
    # Gamma 2 and gain 0.8: 255 * (v / 255) ** 2 * 0.8, per pixel, through the same JPEG.
    toned = relight(image, np.random.default_rng(0), _still(gamma=(2, 2), gain=(0.8, 0.8)))
    want = 255 * (image / 255.0) ** 2 * 0.8
    assert np.abs(toned - want).max() <= 6 and np.abs(toned - want).mean() < 1


def test_relight_is_deterministic_for_a_seed_and_varies_between_seeds() -> None:
    image = _smooth(1)
    a, b = (relight(image, np.random.default_rng(7)) for _ in range(2))
    np.testing.assert_array_equal(a, b)
    c = relight(image, np.random.default_rng(8))
    assert c.shape == image.shape and np.abs(c.astype(int) - a).mean() > 1


def test_paste_hides_what_it_covers_and_gives_its_own_outline() -> None:
    canvas = np.full((60, 80, 3), GREEN, np.uint8)
    under = np.zeros((60, 80), bool)
    under[20:40, 20:40] = True
    cut = Cut(
        np.full((10, 12, 3), RED, np.uint8),
        np.ones((10, 12), np.float32),
        (np.array([[0, 0], [11, 0], [11, 9], [0, 9.0]]),),
    )
    visible = [under]
    own = paste(canvas, visible, cut, 30, 25)
    assert (canvas[25:35, 30:42] == RED).all() and (canvas[:25] == GREEN).all()
    assert not under[25:35, 30:40].any() and under[20:25, 20:40].all()  # hidden under the cut only
    assert len(own) == 1 and own[0][25:35, 30:42].all() and own[0].sum() == 120
    off = paste(canvas, [], cut, 75, -5)  # clipped at the corner
    assert (canvas[:5, 75:] == RED).all() and off[0].sum() == 25


def test_composites_are_deterministic_and_their_truth_covers_the_pasted_fruit(photos, tmp_path) -> None:
    a, b = tmp_path / "a", tmp_path / "b"
    summary = write_composites(photos, a, 6, seed=3, params=NEUTRAL, preview=2)
    write_composites(photos, b, 6, seed=3, params=NEUTRAL)
    for name in sorted(p.name for p in (a / "images").iterdir()):
        assert (a / "images" / name).read_bytes() == (b / "images" / name).read_bytes()
        stem = Path(name).stem
        assert (a / "labels" / f"{stem}.txt").read_text() == (b / "labels" / f"{stem}.txt").read_text()
    assert sorted(p.name for p in (a / "preview").iterdir()) == ["00000.png", "00001.png"]
    other = tmp_path / "c"
    write_composites(photos, other, 6, seed=4, params=NEUTRAL)
    assert (other / "images" / "00000.jpg").read_bytes() != (a / "images" / "00000.jpg").read_bytes()

    samples = load_dataset(a)  # read back by the package's own YOLO-seg reader
    assert len(samples) == 6 and sum(s.num_fruit for s in samples) == summary["fruit"] > 12
    for s in samples:
        image = cv2.imread(str(s.image_path))[..., ::-1].astype(int)
        red = (image[..., 0] - image[..., 1] > 80) & (image[..., 0] - image[..., 2] > 60)
        inside = np.zeros_like(red)
        for x0, y0, x1, y1 in np.round(s.boxes_of_fruit).astype(int):
            inside[max(y0 - 1, 0) : y1 + 2, max(x0 - 1, 0) : x1 + 2] = True
        assert red.sum() > 0 and (red & ~inside).sum() <= 0.01 * red.sum(), s.image_path.name


def test_composite_command(photos, tmp_path, capsys) -> None:
    folder = photos[0].image_path.parent
    yolo = tmp_path / "yolo"
    (yolo / "images").mkdir(parents=True)
    (yolo / "labels").mkdir()
    for s in photos:
        (yolo / "images" / s.image_path.name).write_bytes(s.image_path.read_bytes())
        lines = ["0 " + " ".join(f"{v:.5f}" for v in (p / 160).ravel()) for p in s.fruit_polygons]
        (yolo / "labels" / f"{s.image_path.stem}.txt").write_text("\n".join(lines) + "\n")
    out = tmp_path / "comp"
    assert main(["composite", "--data", str(yolo), "--out", str(out), "--images", "3", "--size", "128"]) == 0
    assert "wrote 3 images" in capsys.readouterr().out
    assert len(list((out / "images").iterdir())) == 3 and len(list((out / "preview").iterdir())) == 3
    assert main(["composite", "--data", str(yolo), "--out", str(out), "--images", "2", "--size", "128"]) == 0
    assert len(list((out / "images").iterdir())) == 2  # its own kind is replaced
    assert main(["composite", "--data", str(yolo), "--out", str(folder), "--images", "2"]) == 2  # a user's folder
    assert "is not a composited set" in capsys.readouterr().err
    assert main(["composite", "--data", str(yolo), "--out", str(tmp_path / "x"), "--images", "0"]) == 2
