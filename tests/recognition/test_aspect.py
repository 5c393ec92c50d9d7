"""The fruit-aspect estimate (recognition/aspect.py), checked against polygons and drawn fruit."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from litchi_torch.errors import InputError
from litchi_torch.recognition.aspect import aspect_from_ratio, ellipse_normal_ratio, estimate_fruit_aspect, normal_ratio


def _polygon_ratio(aspect: float, n: int = 20000) -> float:
    """``sum(nx^2 ds) / sum(ny^2 ds)`` over the edges of a fine polygon on the ellipse (a plain loop)."""
    sx = sy = 0.0
    pts = [(math.cos(2 * math.pi * k / n), aspect * math.sin(2 * math.pi * k / n)) for k in range(n + 1)]
    for (x0, y0), (x1, y1) in zip(pts, pts[1:]):
        dx, dy = x1 - x0, y1 - y0
        length = math.hypot(dx, dy)
        # The unit normal of an edge is its unit tangent turned by 90 degrees: nx = dy / L, ny = -dx / L.
        sx += dy * dy / length
        sy += dx * dx / length
    return sx / sy


@pytest.mark.parametrize("aspect", [0.5, 1.0, 1.3, 2.0, 3.0])
def test_ellipse_ratio_against_a_polygon(aspect: float) -> None:
    assert ellipse_normal_ratio(aspect) == pytest.approx(_polygon_ratio(aspect), rel=1e-4)
    assert ellipse_normal_ratio(1 / aspect) == pytest.approx(1 / ellipse_normal_ratio(aspect), rel=1e-6)
    assert aspect_from_ratio(ellipse_normal_ratio(aspect)) == pytest.approx(aspect, rel=1e-3)


def test_ratio_input_errors() -> None:
    with pytest.raises(InputError, match="> 0"):
        aspect_from_ratio(0.0)
    with pytest.raises(InputError, match="shape"):
        normal_ratio(np.zeros((10, 10)), np.ones((10, 11), bool))
    assert normal_ratio(np.zeros((10, 10)), np.ones((10, 10), bool)) is None  # too small a region


def _stretched_fruit(aspect: float, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Red fruit with shaded rims and a little skin noise on noisy green leaves, then resized to
    ``aspect`` times their height, as a web set squashes photos; and the fruit mask."""
    rng = np.random.default_rng(seed)
    h, w = 320, 400
    img = np.clip(np.full((h, w, 3), (40, 110, 40), np.float64) + rng.normal(0, 8, (h, w, 3)), 0, 255).astype(np.uint8)
    mask = np.zeros((h, w), np.uint8)
    for _ in range(9):
        x, y, r = rng.uniform(40, w - 40), rng.uniform(40, h - 40), rng.uniform(16, 24)
        c = (int(x), int(y))
        cv2.circle(img, c, int(r), (120, 30, 40), -1, cv2.LINE_AA)
        cv2.circle(
            img, c, int(r) - 3, tuple(int(v) for v in rng.integers((190, 40, 50), (240, 80, 90))), -1, cv2.LINE_AA
        )
        cv2.circle(mask, c, int(r), 1, -1)
    size = (w, round(h * aspect))
    return cv2.resize(img, size, interpolation=cv2.INTER_LINEAR), cv2.resize(
        mask, size, interpolation=cv2.INTER_NEAREST
    ) > 0


@pytest.mark.parametrize("aspect", [0.7, 1.0, 1.5, 2.0])
def test_estimate_recovers_the_stretch(aspect: float) -> None:
    errors = []
    for seed in range(3):
        img, mask = _stretched_fruit(aspect, seed)
        region = cv2.dilate(mask.astype(np.uint8), np.ones((5, 5), np.uint8)) > 0  # the maps reach past the rim
        est = estimate_fruit_aspect(img, region, 1.5)
        assert est is not None
        errors.append(abs(math.log(est / aspect)))
    # Within 12%, and exact for round fruit: the estimate leans towards round, as the rim and the
    # seams between touching fruit blur into each other.
    assert max(errors) < (math.log(1.02) if aspect == 1.0 else math.log(1.12)), errors


def test_estimate_needs_a_region() -> None:
    img, mask = _stretched_fruit(1.5)
    assert estimate_fruit_aspect(img, np.zeros_like(mask), 1.5) is None


def test_estimate_on_real_stretched_photos(shared_set) -> None:
    """Web photos squashed to 512x512 from every shape: with their annotated fruit outlines as the
    region, the estimate follows each image's median box aspect (the truth here: a litchi's own
    shape is close to round), far better than assuming round."""
    from litchi_torch.data.annotations import polygons_to_boxes, polygons_to_mask
    from litchi_torch.data.datasets import load_dataset
    from litchi_torch.io import read_image

    shared_set("litchi", "yisama_lychee")
    errors, round_errors = [], []
    for sample in load_dataset("yisama_lychee", "train")[:40]:
        boxes = polygons_to_boxes(sample.fruit_polygons)
        if len(boxes) < 3:
            continue
        truth = float(np.median(np.log((boxes[:, 3] - boxes[:, 1]) / (boxes[:, 2] - boxes[:, 0]))))
        image = read_image(sample.image_path)
        # Grown a little, as the classifiers' maps reach past the fruit: the outline is then inside.
        region = (
            cv2.dilate(
                polygons_to_mask(sample.fruit_polygons, *image.shape[:2]).astype(np.uint8), np.ones((7, 7), np.uint8)
            )
            > 0
        )
        est = estimate_fruit_aspect(image, region, 1.5)
        assert est is not None
        errors.append(abs(math.log(est) - truth))
        round_errors.append(abs(truth))
    assert len(errors) >= 20
    assert np.median(errors) < 0.1 and np.median(errors) < 0.5 * np.median(round_errors), (
        np.median(errors),
        np.median(round_errors),
    )
