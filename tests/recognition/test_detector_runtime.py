"""The detector at run time: the image it is shown, its record in a bundle (digest checked), and
boxes mapped back to the input's px, with a stand-in exported graph whose answer is known."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from litchi_torch.errors import BundleError
from litchi_torch.recognition.detector import (
    DETECTOR_FILE,
    DETECTOR_MODEL_FILE,
    SOURCE,
    detector_input,
    read_detector,
    write_detector,
)

#: The stand-in detector's box side (network px; ``toy_detector`` in conftest).
SIDE = 16.0


def test_input_is_scaled_and_padded_to_the_multiple() -> None:
    image = np.random.default_rng(0).integers(0, 256, (100, 150, 3), np.uint8)
    x, scale = detector_input(image, 1024)
    assert scale == 1.0 and x.shape == (1, 3, 128, 160) and x.dtype == np.float32
    np.testing.assert_allclose(x[0, :, :100, :150], image.transpose(2, 0, 1) / 255.0, atol=1e-7)
    assert x[0, :, 100:].max() == 0 and x[0, :, :, 150:].max() == 0
    x, scale = detector_input(image, 75)
    assert scale == 0.5 and x.shape == (1, 3, 64, 96)


def test_record_round_trip_and_digest(tmp_path: Path, toy_detector: bytes) -> None:
    assert read_detector(tmp_path) is None
    write_detector(tmp_path, toy_detector, 0.3, {"data": ["x"]})
    det = read_detector(tmp_path)
    assert det is not None and det.threshold == 0.3 and det.info == {"data": ["x"]}
    (tmp_path / DETECTOR_MODEL_FILE).write_bytes(toy_detector + b"\0")
    with pytest.raises(BundleError, match="digest"):
        read_detector(tmp_path)
    (tmp_path / DETECTOR_MODEL_FILE).unlink()
    with pytest.raises(BundleError, match="cannot read"):
        read_detector(tmp_path)
    (tmp_path / DETECTOR_FILE).write_text('{"threshold": 1.5}')
    with pytest.raises(BundleError, match="threshold"):
        read_detector(tmp_path)


@pytest.mark.parametrize("max_side", [1024, 150])
def test_boxes_come_back_in_input_px(tmp_path: Path, toy_detector: bytes, max_side: int) -> None:
    """A red 16 px square on cell (row 3, col 5) at network scale is one fruit there, in input px,
    whether the image is shown as it is or halved."""
    factor = 1 if max_side >= 300 else 2
    image = np.zeros((120 * factor, 150 * factor, 3), np.uint8)
    y0, x0 = 3 * 8 * factor, 5 * 8 * factor
    image[y0 : y0 + 8 * factor, x0 : x0 + 8 * factor, 0] = 255
    write_detector(tmp_path, toy_detector, 0.5, {})
    det = read_detector(tmp_path)
    (fruit,) = det.detect(image, max_side, nms_iou=0.5, max_fruit=10)
    centre = np.array([5.5, 3.5]) * 8 * factor
    assert (fruit.x, fruit.y) == pytest.approx(tuple(centre), abs=1e-3)
    assert fruit.extent == pytest.approx((*(centre - SIDE / 2 * factor), *(centre + SIDE / 2 * factor)), abs=1e-3)
    assert fruit.r == pytest.approx(SIDE / 2 * factor) and fruit.sources == {SOURCE} and fruit.score == pytest.approx(1)
