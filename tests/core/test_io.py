"""Image and file I/O: RGB order, atomic writes, clear errors."""

from __future__ import annotations

import os

import cv2
import numpy as np
import pytest

from litchi_torch.errors import DataError, InputError, OutputError
from litchi_torch.io import (
    atomic_write,
    check_rgb_uint8,
    check_writable,
    read_image,
    read_json,
    read_yaml,
    replacing_folder,
    write_image,
    write_json,
)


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
    (tmp_path / "binary.json").write_bytes(bytes([0x7B, 0xFF, 0xFE]))
    with pytest.raises(DataError, match=r"binary.json: not a text file \(byte 1 is not UTF-8\)"):
        read_json(tmp_path / "binary.json")
    with pytest.raises(DataError, match="cannot read .*: Is a directory"):
        read_yaml(tmp_path)


def test_results_keep_the_umask_permissions(tmp_path) -> None:
    """A result is as readable as any file the user makes (temporary files are born private)."""
    write_json(tmp_path / "r.json", {"ok": 1})
    with replacing_folder(tmp_path / "out", lambda p: False, "a folder") as tmp:
        (tmp / "a.txt").write_text("x")
    mask = os.umask(0o022)
    os.umask(mask)
    assert (tmp_path / "r.json").stat().st_mode & 0o777 == 0o666 & ~mask
    assert (tmp_path / "out").stat().st_mode & 0o777 == 0o777 & ~mask


def test_a_replaced_folder_is_only_ever_its_own_kind(tmp_path) -> None:
    """``replacing_folder`` replaces a folder of its kind or an empty one whole, refuses anything
    else before the block runs, and leaves nothing behind when the block fails."""
    is_kind = lambda p: (p / "mark").is_file()  # noqa: E731
    for run in range(2):
        with replacing_folder(tmp_path / "kind", is_kind, "a kind") as tmp:
            (tmp / "mark").write_text(str(run))
            (tmp / f"only_{run}").write_text("")
    assert sorted(p.name for p in (tmp_path / "kind").iterdir()) == ["mark", "only_1"]
    with pytest.raises(RuntimeError), replacing_folder(tmp_path / "kind", is_kind, "a kind") as tmp:
        (tmp / "mark").write_text("2")
        raise RuntimeError("interrupted")
    assert (tmp_path / "kind" / "mark").read_text() == "1"
    (tmp_path / "user").mkdir()
    (tmp_path / "user" / "notes").write_text("keep")
    ran = []
    with pytest.raises(OutputError, match="user is there and is not a kind, so it is not replaced"):
        with replacing_folder(tmp_path / "user", is_kind, "a kind"):
            ran.append(1)
    assert not ran and (tmp_path / "user" / "notes").read_text() == "keep"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["kind", "user"]


def test_atomic_write_leaves_the_old_file_on_failure(tmp_path) -> None:
    path = tmp_path / "r.json"
    write_json(path, {"ok": 1})
    with pytest.raises(RuntimeError):
        with atomic_write(path) as fh:
            fh.write('{"half": ')
            raise RuntimeError("interrupted")
    assert read_json(path) == {"ok": 1}
    assert [p.name for p in tmp_path.iterdir()] == ["r.json"]


def test_a_place_that_cannot_be_written_is_an_output_error(tmp_path) -> None:
    """A file where a folder must be, or a folder where the file must be: one error that names the
    output asked for, and nothing left behind (the old file intact)."""
    (tmp_path / "taken").write_text("a file")
    with pytest.raises(
        OutputError,
        match=r"cannot write .*taken/sub/r.json: a file stands in its path where a folder must be "
        r"\(.*taken/sub\); choose another output path",
    ):
        write_json(tmp_path / "taken" / "sub" / "r.json", {"ok": 1})
    with pytest.raises(OutputError, match="taken/a.png"):
        write_image(tmp_path / "taken" / "a.png", np.zeros((4, 4, 3), np.uint8))
    (tmp_path / "folder").mkdir()
    with pytest.raises(OutputError, match="cannot write .*folder"):
        write_json(tmp_path / "folder", {"ok": 1})
    assert (tmp_path / "taken").read_text() == "a file" and not list((tmp_path / "folder").iterdir())
    assert sorted(p.name for p in tmp_path.iterdir()) == ["folder", "taken"]
    assert issubclass(OutputError, OSError)  # callers that catch OS errors still do


def test_outputs_are_checked_before_the_work(tmp_path) -> None:
    """``check_writable`` makes the output's folder and leaves nothing else; a file asked for where
    a folder is, or a folder where a file is, is refused."""
    assert check_writable(tmp_path / "new" / "r.json") == tmp_path / "new" / "r.json"
    assert check_writable(tmp_path / "viz", folder=True) == tmp_path / "viz"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["new", "viz"] and not any(tmp_path.rglob("*.*"))
    with pytest.raises(OutputError, match="viz: a folder is there"):
        check_writable(tmp_path / "viz")
    (tmp_path / "r.json").write_text("{}")
    with pytest.raises(OutputError, match="r.json: a file stands in its path"):
        check_writable(tmp_path / "r.json", folder=True)


@pytest.mark.parametrize(
    "bad", [np.zeros((4, 4), np.uint8), np.zeros((4, 4, 4), np.uint8), np.zeros((4, 4, 3), np.float32), [1, 2]]
)
def test_check_rgb_uint8(bad) -> None:
    with pytest.raises(InputError):
        check_rgb_uint8(bad)
