"""Image and file I/O: RGB order, atomic writes, clear errors."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from litchi_torch.errors import DataError, InputError
from litchi_torch.io import atomic_write, check_rgb_uint8, read_image, read_json, read_yaml, write_image, write_json


def test_images_are_rgb_at_the_api_edge(tmp_path) -> None:
    img = np.zeros((4, 5, 3), np.uint8)
    img[..., 0] = 200  # red
    write_image(tmp_path / "a.png", img)
    assert cv2.imread(str(tmp_path / "a.png"))[0, 0].tolist() == [0, 0, 200]  # OpenCV sees BGR
    np.testing.assert_array_equal(read_image(tmp_path / "a.png"), img)


def test_read_errors(tmp_path) -> None:
    with pytest.raises(DataError, match="not found"):
        read_image(tmp_path / "missing.png")
    (tmp_path / "x.png").write_bytes(b"not an image")
    with pytest.raises(DataError, match="cannot decode"):
        read_image(tmp_path / "x.png")
    (tmp_path / "bad.json").write_text('{"a": 1,\n "b": }')
    with pytest.raises(DataError, match=r"bad.json:2"):
        read_json(tmp_path / "bad.json")
    (tmp_path / "bad.yaml").write_text("a: [1\nb: 2\n")
    with pytest.raises(DataError, match="bad.yaml"):
        read_yaml(tmp_path / "bad.yaml")


def test_atomic_write_leaves_the_old_file_on_failure(tmp_path) -> None:
    path = tmp_path / "r.json"
    write_json(path, {"ok": 1})
    with pytest.raises(RuntimeError):
        with atomic_write(path) as fh:
            fh.write('{"half": ')
            raise RuntimeError("interrupted")
    assert read_json(path) == {"ok": 1}
    assert [p.name for p in tmp_path.iterdir()] == ["r.json"]


@pytest.mark.parametrize("bad", [np.zeros((4, 4), np.uint8), np.zeros((4, 4, 4), np.uint8), np.zeros((4, 4, 3), np.float32), [1, 2]])
def test_check_rgb_uint8(bad) -> None:
    with pytest.raises(InputError):
        check_rgb_uint8(bad)
