"""Reading and writing images, JSON and YAML: RGB everywhere, atomic writes, clear errors.

OpenCV reads BGR; this is the one place that converts, so every other module sees ``uint8 (H,W,3)``
RGB. Every writer goes through :func:`atomic_write`, so an interrupted run never leaves a half
written file where a result was expected.
"""

from __future__ import annotations

import contextlib
import errno
import json
import os
import shutil
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import IO, Any

import cv2
import numpy as np
import yaml

from litchi_torch.errors import DataError, InputError, OutputError

__all__ = [
    "atomic_write",
    "check_replaceable",
    "check_writable",
    "output_errors",
    "read_image",
    "write_image",
    "write_json",
    "read_json",
    "write_yaml",
    "read_yaml",
    "replacing_folder",
    "check_rgb_uint8",
]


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
    there: its folder is made and a file tried in it. Commands call it before the work, so that an
    hour's training does not end in an error about its output.

    Raises:
        OutputError: it cannot (:func:`output_errors`), or a file is asked for where a folder is.
    """
    path = Path(path)
    place = path if folder else path.parent
    with output_errors(path):
        place.mkdir(parents=True, exist_ok=True)
        if not folder and path.is_dir():
            raise IsADirectoryError(errno.EISDIR, "a folder is there", str(path))
        fd, probe = tempfile.mkstemp(prefix=".probe.", dir=place)
        os.close(fd)
        os.unlink(probe)
    return path


def _umask() -> int:
    """The process's umask (read by setting it, then set back)."""
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def check_replaceable(path: str | Path, is_kind: Callable[[Path], bool], kind: str) -> Path:
    """``path``, once it is sure that a folder of ``kind`` may be written there by
    :func:`replacing_folder`: nothing stands there yet, or an empty folder, or a folder for which
    ``is_kind`` holds (the output of an earlier run, which it will replace), and a folder can be
    made beside it. Anything else is a user's and is never replaced. Commands call it before the work.

    Raises:
        OutputError: something else stands there, the path names no folder (``.``, ``/``), or it
            cannot be written (:func:`check_writable`).
    """
    path = Path(path)
    if path.name in ("", ".."):  # ".", "/" and "" have no name
        raise OutputError(
            f"cannot write {kind} to {path}: name a new folder for it, e.g. {Path('runs') / kind.split()[-1]}"
        )
    if path.exists() and not (path.is_dir() and (is_kind(path) or not any(path.iterdir()))):
        raise OutputError(f"{path} is there and is not {kind}, so it is not replaced; choose a new folder or remove it")
    check_writable(path.parent, folder=True)
    return path


@contextlib.contextmanager
def replacing_folder(path: str | Path, is_kind: Callable[[Path], bool], kind: str) -> Iterator[Path]:
    """A temporary folder beside ``path`` to write ``kind`` into; moved over ``path`` only if the
    block succeeds, so an interrupted run leaves the previous folder (or nothing) behind.

    Raises:
        OutputError: as :func:`check_replaceable`, or the folder cannot be written (:func:`output_errors`).
    """
    path = check_replaceable(path, is_kind, kind)
    with output_errors(path):
        tmp = Path(tempfile.mkdtemp(prefix=f".{path.name}.", dir=path.parent))
        try:
            os.chmod(tmp, 0o777 & ~_umask())  # mkdtemp's folder is private (0700); a result is not
            yield tmp
            if path.exists():
                old = path.with_name(f".{path.name}.old")
                shutil.rmtree(old, ignore_errors=True)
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
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
        try:
            os.chmod(tmp, 0o666 & ~_umask())  # mkstemp's file is private (0600); a result is not
            with os.fdopen(fd, mode, **({} if "b" in mode else {"encoding": "utf-8"})) as fh:
                yield fh
            os.replace(tmp, path)
        except BaseException:
            with contextlib.suppress(FileNotFoundError):
                os.unlink(tmp)
            raise


def check_rgb_uint8(image: Any, name: str = "image") -> np.ndarray:
    """Validate an API-edge image: ``numpy.uint8`` array of shape (H, W, 3), RGB.

    Raises:
        InputError: not a numpy array, wrong dtype, or not three channels.
    """
    if not isinstance(image, np.ndarray):
        raise InputError(f"{name} must be a numpy.uint8 array of shape (H, W, 3), got {type(image).__name__}")
    if image.ndim != 3 or image.shape[2] != 3:
        raise InputError(f"{name} must have shape (H, W, 3) RGB, got {tuple(image.shape)}")
    if image.dtype != np.uint8:
        raise InputError(f"{name} must be uint8 (0..255), got dtype {image.dtype}")
    return image


def read_image(path: str | Path) -> np.ndarray:
    """Read an image file as ``uint8 (H, W, 3)`` RGB (grey images are expanded to three channels).

    Raises:
        DataError: the file is missing or does not decode as an image.
    """
    path = Path(path)
    if path.is_dir():
        raise DataError(
            f"{path} is a folder, not an image file; name the image files (a shell glob such as {path}/*.png does)"
        )
    if not path.is_file():
        raise DataError(f"image not found: {path}")
    try:
        data = np.fromfile(str(path), dtype=np.uint8)
    except OSError as exc:
        raise DataError(f"cannot read image: {path} ({exc.strerror or exc})") from None
    img = cv2.imdecode(data, cv2.IMREAD_COLOR) if data.size else None
    if img is None:
        raise DataError(f"cannot decode image: {path} (is it a PNG/JPEG file?)")
    return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)


def write_image(path: str | Path, image: np.ndarray) -> None:
    """Write an RGB ``uint8 (H, W, 3)`` (or grey ``(H, W)``) image atomically; format from the suffix."""
    path = Path(path)
    if image.ndim == 3:
        image = cv2.cvtColor(check_rgb_uint8(image), cv2.COLOR_RGB2BGR)
    ok, buf = cv2.imencode(path.suffix or ".png", image)
    if not ok:
        raise InputError(f"cannot encode an image as '{path.suffix}' for {path}")
    with atomic_write(path, "wb") as fh:
        fh.write(buf.tobytes())


def _json_default(obj: Any) -> Any:
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"not JSON serialisable: {type(obj).__name__}")


def write_json(path: str | Path, data: Any) -> None:
    """Write JSON atomically (numpy scalars and arrays become plain numbers and lists)."""
    with atomic_write(path) as fh:
        json.dump(data, fh, indent=2, default=_json_default)
        fh.write("\n")


def _read_text(path: Path) -> str:
    """A UTF-8 text file's contents. Raises :class:`DataError` naming the file."""
    try:
        return path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise DataError(f"file not found: {path}") from None
    except UnicodeDecodeError as exc:
        raise DataError(f"{path}: not a text file (byte {exc.start} is not UTF-8); is it the right file?") from None
    except OSError as exc:  # a folder, no permission
        raise DataError(f"cannot read {path}: {exc.strerror or exc}") from None


def read_json(path: str | Path) -> Any:
    """Read a JSON file. Raises :class:`DataError` naming the file and the line of a syntax error."""
    path = Path(path)
    text = _read_text(path)
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise DataError(f"{path}:{exc.lineno}: not valid JSON ({exc.msg})") from None


def write_yaml(path: str | Path, data: Any) -> None:
    """Write YAML atomically."""
    with atomic_write(path) as fh:
        yaml.safe_dump(json.loads(json.dumps(data, default=_json_default)), fh, sort_keys=False)


def read_yaml(path: str | Path) -> Any:
    """Read a YAML file. Raises :class:`DataError` naming the file and the line of a syntax error."""
    path = Path(path)
    text = _read_text(path)
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        line = f":{mark.line + 1}" if mark is not None else ""
        raise DataError(f"{path}{line}: not valid YAML ({getattr(exc, 'problem', exc)})") from None
