"""Many images at once: what the command line names, the pairing rule, and several processes."""

from __future__ import annotations

import functools
import os
import time
from pathlib import Path

import numpy as np
import pytest

from litchi_torch.errors import DataError, InputError
from litchi_torch.io import write_image
from litchi_torch.runtime.batch import expand_images, find_pairs, ordered_map, overlay_names, right_name


def _images(folder: Path, names: list[str]) -> list[Path]:
    paths = []
    for name in names:
        path = folder / name
        path.parent.mkdir(parents=True, exist_ok=True)
        write_image(path, np.zeros((4, 4, 3), np.uint8))
        paths.append(path)
    return paths


def test_files_folders_and_globs(tmp_path) -> None:
    a, b, c, _ = _images(tmp_path, ["a.png", "sub/b.JPG", "sub/deeper/c.png", "sub/notes.png"])
    (tmp_path / "sub" / "readme.txt").write_text("not an image")
    # a folder: its own image files, sorted, not its sub-folders'; a glob: its matches; each once
    assert expand_images([tmp_path / "sub"]) == [b, tmp_path / "sub/notes.png"]
    assert expand_images([str(tmp_path / "**" / "c.png"), a, str(a)]) == [c, a]
    assert expand_images([str(tmp_path / "sub" / "*.png")]) == [tmp_path / "sub/notes.png"]


@pytest.mark.parametrize(
    "item, message",
    [("nothing*.png", "matches no files"), ("empty", "holds no images"), ("missing.png", "image not found")],
)
def test_naming_nothing_is_one_clear_error(tmp_path, item, message) -> None:
    (tmp_path / "empty").mkdir()
    with pytest.raises(DataError, match=message):
        expand_images([str(tmp_path / item)])


@pytest.mark.parametrize(
    "left, right",
    [
        ("0001_left.png", "0001_right.png"),
        ("left/0001.png", "right/0001.png"),
        ("scene/left.png", "scene/right.png"),
        ("cam_Left_7.jpg", "cam_Right_7.jpg"),
        ("LEFT/left_a.png", "LEFT/right_a.png"),  # the last 'left' is the one that pairs
        ("instances_right.png", None),
    ],
)
def test_the_pairing_rule(left, right) -> None:
    assert right_name(left) == right


def test_pairs_in_a_folder(tmp_path) -> None:
    names = ["s/0000/left.png", "s/0000/right.png", "s/0000/mask.png", "s/0000/instances_right.png"]
    names += ["x_left.png", "x_right.png"]
    _images(tmp_path, names)
    assert find_pairs(tmp_path) == [
        (tmp_path / "s/0000/left.png", tmp_path / "s/0000/right.png"),
        (tmp_path / "x_left.png", tmp_path / "x_right.png"),
    ]
    _images(tmp_path, ["y_left.png"])
    with pytest.raises(DataError, match="y_left.png has no right view: expected .*y_right.png"):
        find_pairs(tmp_path)
    _images(tmp_path / "none", ["a.png"])
    with pytest.raises(DataError, match="holds no stereo pairs"):
        find_pairs(tmp_path / "none")


def test_overlay_names_never_collide() -> None:
    paths = [Path("a/x.png"), Path("b/x.jpg"), Path("a/y.png"), Path("a/x.jpg")]
    assert overlay_names(paths, "detect") == ["a_x_detect.png", "b_x_detect.png", "y_detect.png", "a_x_1_detect.png"]
    paths = [Path(f"d{k % 7}") / f"img{k % 300}.png" for k in range(4200)]  # each path twice
    names = overlay_names(paths, "detect")
    assert len(set(names)) == len(names) and names[:2] == ["d0_img0_detect.png", "d1_img1_detect.png"]


def _power(exponent: int, count: int = 0) -> object:
    """A task factory for the tests: a picklable module-level function, as workers need. The
    first of ``count`` items take the longest, so results in order of completion would not be in
    the order of the items; item -1 is a user mistake, item -2 kills its worker."""

    def task(item: int) -> int:
        if item == -2:
            os._exit(3)
        if item < 0:
            raise DataError(f"item {item} is negative")
        time.sleep(max(0, count - item) * 0.004)
        return item**exponent

    return task


@pytest.mark.parametrize("workers", [1, 2])
def test_ordered_map_keeps_the_order_of_the_items(workers) -> None:
    items = list(range(23))
    out = list(ordered_map(functools.partial(_power, 3, 23), items, workers, desc="t", unit="i", progress=False))
    assert out == [k**3 for k in items]


def test_a_task_error_in_a_worker_is_raised_as_it_was(tmp_path) -> None:
    with pytest.raises(DataError, match="item -1 is negative"):
        list(ordered_map(functools.partial(_power, 2), [1, 2, -1, 4], 2, desc="t", unit="i", progress=False))


def test_a_worker_that_dies_is_one_clear_error() -> None:
    with pytest.raises(InputError, match="a worker process died .* fewer --workers"):
        list(ordered_map(functools.partial(_power, 2), [1, -2, 3, 4], 2, desc="t", unit="i", progress=False))


def test_overlay_names_differ_also_without_case() -> None:
    paths = [Path("a/x/img.png"), Path("b/x/img.png"), Path("c/x_img_1.png"), Path("d/IMG.png"), Path("d/Img.PNG")]
    names = overlay_names(paths, "detect")
    assert len({n.casefold() for n in names}) == len(names), names


def test_hidden_files_and_second_names_of_a_file_are_left_out(tmp_path) -> None:
    (a,) = _images(tmp_path, ["a.png"])
    _images(tmp_path, ["._a.png"])  # macOS's resource fork beside a copied photo
    (tmp_path / "link.png").symlink_to(a)
    assert expand_images([tmp_path, a, tmp_path / "link.png"]) == [a]
