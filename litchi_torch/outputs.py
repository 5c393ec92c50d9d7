"""Where results go: outputs that never replace inputs, and temporary files that never linger.

A command names its output, the kind of output it is and its inputs; :func:`check_output` refuses,
before any work, an output that is or lies inside one of the inputs (compared as real paths, after
symlinks), a folder output that holds an input, and anything already standing at the output that
is not of the command's own kind, recognised by its content. So an output replaces only an earlier
output of the same kind.

Results are written under a temporary name beside their place and moved over it only when complete
(:func:`atomic_write`, :func:`replacing_folder`). The temporary name records the writer's process
id, so that the next write into the same folder removes what a killed process left there
(:func:`sweep_stale`), and puts back a previous output that a kill caught half-replaced.
"""

from __future__ import annotations

import contextlib
import errno
import os
import re
import shutil
import tempfile
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

from litchi_torch.errors import OutputError

__all__ = [
    "OutputKind",
    "atomic_write",
    "check_output",
    "check_writable",
    "output_errors",
    "replacing_folder",
    "sweep_stale",
    "temporary_folder",
]

#: ``.NAME.litchi-PID-TAG[.tmp]``: a temporary file or folder for NAME, made by process PID (TAG
#: ``old``: the previous output, moved aside while a folder is replaced).
_TEMPORARY = re.compile(r"^\.(?P<name>.+)\.litchi-(?P<pid>\d+)-(?P<tag>\w+?)(?:\.tmp)?$")


@dataclass(frozen=True)
class OutputKind:
    """A kind of output: ``name`` for messages ("a results document"), ``recognise`` says whether a
    path already holds one (by its content), ``folder`` whether it is a folder of files."""

    name: str
    recognise: Callable[[Path], bool]
    folder: bool = False


@contextlib.contextmanager
def output_errors(path: str | Path) -> Iterator[None]:
    """The block's OS errors (a missing or read-only place, a file where a folder must be, a full
    disk) as one :class:`~litchi_torch.errors.OutputError` that names ``path``, the output asked for."""
    try:
        yield
    except OutputError:
        raise
    except OSError as exc:
        # mkdir's "File exists" would not say that a file stands where a folder must.
        why = (
            "a file stands in its path where a folder must be"
            if isinstance(exc, (FileExistsError, NotADirectoryError))
            else exc.strerror or str(exc)
        )
        where = f" ({exc.filename})" if exc.filename and str(exc.filename) != str(path) else ""
        raise OutputError(f"cannot write {path}: {why}{where}; choose another output path") from None


def check_writable(path: str | Path, folder: bool = False) -> Path:
    """``path``, once it is sure that a file (or with ``folder``, a folder of files) can be written
    there: its folder is made and a file tried in it.

    Raises:
        OutputError: it cannot (:func:`output_errors`), or a file is asked for where a folder is.
    """
    path = Path(path)
    place = path if folder else path.parent
    with output_errors(path):
        place.mkdir(parents=True, exist_ok=True)
        if not folder and path.is_dir():
            raise IsADirectoryError(errno.EISDIR, "a folder is there", str(path))
        fd, probe = tempfile.mkstemp(prefix=_prefix("probe"), suffix=".tmp", dir=place)
        os.close(fd)
        os.unlink(probe)
    return path


def _real(path: Path, what: str) -> Path:
    """``path`` with every symlink followed (it need not exist). Raises OutputError on a loop."""
    try:
        return path.resolve()
    except (RuntimeError, OSError):  # a symlink loop (RuntimeError before Python 3.13)
        raise OutputError(f"{what} {path} is a symlink loop; give a real path") from None


def _check_apart(path: Path, real: Path, folder: bool, inputs: Iterable[str | Path]) -> None:
    """Refuse an output that is, or lies inside, an input (or a folder output that holds one)."""
    for given in inputs:
        source = _real(Path(given), "the input")
        if real == source or source in real.parents:
            where = "is" if real == source else "lies inside"
            raise OutputError(f"the output {path} {where} the input {given}; choose an output apart from the inputs")
        if folder and real in source.parents:
            raise OutputError(f"the output {path} holds the input {given}; choose an output apart from the inputs")


def check_output(path: str | Path, kind: OutputKind, inputs: Iterable[str | Path] = ()) -> Path:
    """``path``, once ``kind`` may be written there: it is apart from every input (real paths), and
    nothing stands there yet, or (for a folder) an empty folder, or an earlier output of ``kind``,
    which the new one replaces; and it can be written. Anything else there is a user's and is
    never replaced. Commands call it before the work.

    Raises:
        OutputError: the output is, lies inside or (a folder) holds an input; something of
            another kind stands there; the path names no folder (``.``, ``/``); or it cannot be
            written (:func:`check_writable`).
    """
    path = Path(path)
    real = _real(path, "the output")
    if kind.folder and path.name in ("", ".."):  # ".", "/" and "" have no name
        raise OutputError(f"cannot write {kind.name} to {path}: name a new folder for it")
    _check_apart(path, real, kind.folder, inputs)
    if path.is_symlink() and not path.exists():
        raise OutputError(f"{path} is a broken symlink; remove it or choose another output path")
    if path.exists():
        standing = path.is_dir()
        empty = standing and kind.folder and not any(path.iterdir())
        if standing != kind.folder or not (empty or kind.recognise(path)):
            raise OutputError(
                f"{path} is there and is not {kind.name}, so it is not replaced; choose another path or remove it"
            )
    if kind.folder:
        check_writable(path.parent, folder=True)
    else:
        check_writable(path)
    return path


def _prefix(name: str) -> str:
    return f".{name}.litchi-{os.getpid()}-"


def _running(pid: int) -> bool:
    """Whether process ``pid`` exists (on this machine)."""
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's process
        return True
    return True


def _in_temporary(folder: Path) -> bool:
    """Whether ``folder`` is, or lies inside, a temporary folder of this package. Its owner removes
    it whole, and it may hold many files written by other processes (workers, other machines'
    actors), so it is never swept or listed for each one written."""
    return any(_TEMPORARY.match(part.name) for part in (folder, *folder.parents))


def sweep_stale(folder: str | Path) -> None:
    """Remove from ``folder`` the temporary files and folders of processes that no longer run; a
    previous output that a killed replacement had moved aside goes back into its place if nothing
    took it. A temporary of a running process (of this machine) is left alone."""
    folder = Path(folder).absolute()
    if _in_temporary(folder):
        return
    try:
        entries = list(folder.iterdir())
    except OSError:
        return
    for entry in entries:
        found = _TEMPORARY.match(entry.name)
        if not found or _running(int(found["pid"])):
            continue
        with contextlib.suppress(OSError):  # another process may be sweeping too
            target = entry.with_name(found["name"])
            if found["tag"] == "old" and not target.exists() and not target.is_symlink():
                os.replace(entry, target)
            elif entry.is_dir() and not entry.is_symlink():
                shutil.rmtree(entry)
            else:
                entry.unlink()


def _umask() -> int:
    """The process's umask (read by setting it, then set back)."""
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


@contextlib.contextmanager
def temporary_folder(place: str | Path, name: str) -> Iterator[Path]:
    """A temporary folder in ``place`` for work towards ``name`` there, removed after the block
    (and, if this process is killed, by the next :func:`sweep_stale` there)."""
    place = Path(place)
    with output_errors(place / name):
        sweep_stale(place)
        tmp = Path(tempfile.mkdtemp(prefix=_prefix(name), dir=place))
    try:
        yield tmp
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


@contextlib.contextmanager
def replacing_folder(path: str | Path, kind: OutputKind, inputs: Iterable[str | Path] = ()) -> Iterator[Path]:
    """A temporary folder beside ``path`` to write ``kind`` into; moved over ``path`` only if the
    block succeeds, so an interrupted run leaves the previous folder (or nothing) behind.

    Raises:
        OutputError: as :func:`check_output`, or the folder cannot be written (:func:`output_errors`).
    """
    path = check_output(path, kind, inputs)
    with output_errors(path):
        sweep_stale(path.parent)
        tmp = Path(tempfile.mkdtemp(prefix=_prefix(path.name), dir=path.parent))
        try:
            os.chmod(tmp, 0o777 & ~_umask())  # mkdtemp's folder is private (0700); a result is not
            yield tmp
            if path.exists():
                old = path.with_name(f"{_prefix(path.name)}old")
                os.replace(path, old)
                os.replace(tmp, path)
                shutil.rmtree(old, ignore_errors=True)
            else:
                os.replace(tmp, path)
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise


@contextlib.contextmanager
def atomic_write(path: str | Path, mode: str = "w") -> Iterator[IO[Any]]:
    """Open a temporary file beside ``path``; move it over ``path`` only if the block succeeds.

    Raises:
        OutputError: the file cannot be written there (:func:`output_errors`).
    """
    path = Path(path)
    with output_errors(path):
        path.parent.mkdir(parents=True, exist_ok=True)
        sweep_stale(path.parent)
        fd, tmp = tempfile.mkstemp(prefix=_prefix(path.name), suffix=".tmp", dir=path.parent)
        try:
            os.chmod(tmp, 0o666 & ~_umask())  # mkstemp's file is private (0600); a result is not
            with os.fdopen(fd, mode, **({} if "b" in mode else {"encoding": "utf-8"})) as fh:
                yield fh
            os.replace(tmp, path)
        except BaseException:
            with contextlib.suppress(FileNotFoundError):
                os.unlink(tmp)
            raise
