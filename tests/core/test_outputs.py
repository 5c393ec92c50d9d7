"""Where results go: atomic writes, outputs that never replace inputs or other kinds of file, and
temporary files that a killed run leaves for the next one to remove."""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest

from litchi_torch.errors import OutputError
from litchi_torch.io import read_json, write_image, write_json
from litchi_torch.outputs import (
    OutputKind,
    atomic_write,
    check_output,
    check_writable,
    replacing_folder,
    sweep_stale,
    temporary_folder,
)

MARKED = OutputKind("a kind", lambda p: (p / "mark").is_file(), folder=True)
NOTHING = OutputKind("a folder", lambda p: False, folder=True)
NOTE = OutputKind("a note", lambda p: p.read_text().startswith("note"))


def dead_pid() -> int:
    """The id of a process that has ended (and been reaped)."""
    child = subprocess.Popen([sys.executable, "-c", "pass"])
    child.wait()
    return child.pid


def test_results_keep_the_umask_permissions(tmp_path) -> None:
    """A result is as readable as any file the user makes (temporary files are born private)."""
    write_json(tmp_path / "r.json", {"ok": 1})
    with replacing_folder(tmp_path / "out", NOTHING) as tmp:
        (tmp / "a.txt").write_text("x")
    mask = os.umask(0o022)
    os.umask(mask)
    assert (tmp_path / "r.json").stat().st_mode & 0o777 == 0o666 & ~mask
    assert (tmp_path / "out").stat().st_mode & 0o777 == 0o777 & ~mask


def test_a_replaced_folder_is_only_ever_its_own_kind(tmp_path) -> None:
    """``replacing_folder`` replaces a folder of its kind or an empty one whole, refuses anything
    else before the block runs, and leaves nothing behind when the block fails."""
    for run in range(2):
        with replacing_folder(tmp_path / "kind", MARKED) as tmp:
            (tmp / "mark").write_text(str(run))
            (tmp / f"only_{run}").write_text("")
    assert sorted(p.name for p in (tmp_path / "kind").iterdir()) == ["mark", "only_1"]
    with pytest.raises(RuntimeError), replacing_folder(tmp_path / "kind", MARKED) as tmp:
        (tmp / "mark").write_text("2")
        raise RuntimeError("interrupted")
    assert (tmp_path / "kind" / "mark").read_text() == "1"
    (tmp_path / "user").mkdir()
    (tmp_path / "user" / "notes").write_text("keep")
    ran = []
    with pytest.raises(OutputError, match="user is there and is not a kind, so it is not replaced"):
        with replacing_folder(tmp_path / "user", MARKED):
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


def test_an_output_is_never_an_input(tmp_path) -> None:
    """The output may not be an input, lie inside one, or (a folder) hold one: compared as real
    paths, so a symlink or a ``..`` does not get past it."""
    data = tmp_path / "data"
    data.mkdir()
    (data / "img.png").write_bytes(b"image")
    (tmp_path / "link.png").symlink_to(data / "img.png")
    (tmp_path / "note.txt").write_text("note 1")
    inputs = [data / "img.png", data]
    for out, why in [
        (data / "img.png", "is the input"),
        (tmp_path / "link.png", "is the input"),
        (tmp_path / "x" / ".." / "data" / "img.png", "is the input"),
        (data / "r.json", "lies inside the input"),
    ]:
        with pytest.raises(OutputError, match=f"{why} .*; choose an output apart from the inputs"):
            check_output(out, NOTE, inputs)
    with pytest.raises(OutputError, match="holds the input"):
        check_output(tmp_path, MARKED, [data / "img.png"])
    assert check_output(tmp_path / "note.txt", NOTE, inputs) == tmp_path / "note.txt"  # its own kind
    (tmp_path / "other.txt").write_text("a user's")
    with pytest.raises(OutputError, match="other.txt is there and is not a note, so it is not replaced"):
        check_output(tmp_path / "other.txt", NOTE)
    with pytest.raises(OutputError, match="is not a note"):  # a folder where a file goes
        check_output(data, NOTE)
    with pytest.raises(OutputError, match="name a new folder"):
        check_output(tmp_path.anchor, MARKED)  # "/": no name
    (tmp_path / "loop").symlink_to(tmp_path / "loop")
    with pytest.raises(OutputError, match="symlink loop"):
        check_output(tmp_path / "loop", NOTE)
    assert (data / "img.png").read_bytes() == b"image" and (tmp_path / "other.txt").read_text() == "a user's"


def test_a_killed_runs_temporaries_go_at_the_next_write(tmp_path) -> None:
    """Temporary names record their process; the next write into the folder removes those of
    ended processes, puts back a previous output that a kill left moved aside, and leaves a
    running process's temporaries and every other file alone."""
    gone, alive = dead_pid(), os.getppid()
    (tmp_path / f".set.litchi-{gone}-abc123").mkdir()
    (tmp_path / f".set.litchi-{gone}-abc123" / "half.png").write_bytes(b"x")
    (tmp_path / f".r.json.litchi-{gone}-k9_z.tmp").write_text("{")
    (tmp_path / f".bundle.litchi-{gone}-old").mkdir()  # the old bundle, moved aside, then the kill
    (tmp_path / f".bundle.litchi-{gone}-old" / "manifest.json").write_text("{}")
    (tmp_path / f".other.litchi-{alive}-q1w2e3").mkdir()
    (tmp_path / ".hidden").write_text("a user's")
    write_json(tmp_path / "new.json", {"ok": 1})
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(
        [".hidden", f".other.litchi-{alive}-q1w2e3", "bundle", "new.json"]
    )
    assert (tmp_path / "bundle" / "manifest.json").is_file()


def test_a_folder_of_this_process_is_not_swept(tmp_path) -> None:
    """Writing many files into one's own temporary folder lists it for none of them."""
    with replacing_folder(tmp_path / "set", NOTHING) as tmp:
        stale = tmp / f".late.litchi-{dead_pid()}-x1"
        stale.mkdir()
        write_json(tmp / "sub" / "a.json", {})
        sweep_stale(tmp)
        assert stale.is_dir()


def test_a_temporary_folder_is_named_for_its_process_and_removed(tmp_path) -> None:
    with temporary_folder(tmp_path, "detect") as tmp:
        assert tmp.parent == tmp_path and tmp.name.startswith(f".detect.litchi-{os.getpid()}-")
        (tmp / "a").write_text("x")
    assert not list(tmp_path.iterdir())
