"""Image and file I/O: RGB order, atomic writes, clear errors."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from litchi_torch.errors import DataError, InputError
from litchi_torch.io import check_rgb_uint8, is_own_png, is_tagged, read_image, read_json, read_yaml, write_image


def test_images_are_rgb_at_the_api_edge(tmp_path) -> None:
    img = np.zeros((4, 5, 3), np.uint8)
    img[..., 0] = 200  # red
    write_image(tmp_path / "a.png", img)
    assert cv2.imread(str(tmp_path / "a.png"))[0, 0].tolist() == [0, 0, 200]  # OpenCV sees BGR
    np.testing.assert_array_equal(read_image(tmp_path / "a.png"), img)


def test_own_pictures_are_marked(tmp_path) -> None:
    """A PNG written here carries the package's text chunk and decodes to the same pixels in
    OpenCV (libpng checks the chunk's CRC); OpenCV's own PNG, a JPEG or a text file is not ours."""
    img = np.random.default_rng(0).integers(0, 256, (9, 13, 3), dtype=np.uint8)
    write_image(tmp_path / "ours.png", img)
    assert is_own_png(tmp_path / "ours.png")
    np.testing.assert_array_equal(cv2.imread(str(tmp_path / "ours.png"))[..., ::-1], img)
    cv2.imwrite(str(tmp_path / "theirs.png"), img)
    write_image(tmp_path / "ours.jpg", img)
    (tmp_path / "notes.png").write_text("hello")
    for other in ("theirs.png", "ours.jpg", "notes.png", "missing.png"):
        assert not is_own_png(tmp_path / other)


def test_tagged_files(tmp_path) -> None:
    """JSON and YAML mappings are recognised by one key's value; anything else is not."""
    (tmp_path / "a.json").write_text('{"schema": "x", "n": 1}')
    (tmp_path / "a.yaml").write_text("format: x\nn: 1\n")
    (tmp_path / "list.json").write_text('["schema", "x"]')
    (tmp_path / "bin").write_bytes(bytes([0xFF, 0x00]))
    assert is_tagged(tmp_path / "a.json", "schema", "x") and is_tagged(tmp_path / "a.yaml", "format", "x")
    assert not is_tagged(tmp_path / "a.json", "schema", "y")
    assert not any(is_tagged(tmp_path / n, "schema", "x") for n in ("list.json", "bin", "missing", "."))


def test_a_symlink_loop_or_a_dangling_link_says_so(tmp_path) -> None:
    (tmp_path / "loop.png").symlink_to(tmp_path / "loop.png")
    with pytest.raises(DataError, match="loop.png is a symlink loop, not an image"):
        read_image(tmp_path / "loop.png")
    (tmp_path / "gone.png").symlink_to(tmp_path / "nothing.png")
    with pytest.raises(DataError, match="gone.png is a symlink to .*nothing.png, which does not exist"):
        read_image(tmp_path / "gone.png")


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
    (tmp_path / "binary.json").write_bytes(bytes([0x7B, 0xFF, 0xFE]))
    with pytest.raises(DataError, match=r"binary.json: not a text file \(byte 1 is not UTF-8\)"):
        read_json(tmp_path / "binary.json")
    with pytest.raises(DataError, match="cannot read .*: Is a directory"):
        read_yaml(tmp_path)


@pytest.mark.parametrize(
    "bad", [np.zeros((4, 4), np.uint8), np.zeros((4, 4, 4), np.uint8), np.zeros((4, 4, 3), np.float32), [1, 2]]
)
def test_check_rgb_uint8(bad) -> None:
    with pytest.raises(InputError):
        check_rgb_uint8(bad)
