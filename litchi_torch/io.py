"""Reading and writing images, JSON and YAML: RGB everywhere, atomic writes, clear errors.

OpenCV reads BGR; this is the one place that converts, so every other module sees ``uint8 (H,W,3)``
RGB. Every writer goes through :func:`~litchi_torch.outputs.atomic_write`, so an interrupted run
never leaves a half written file where a result was expected. A PNG written here carries a text
chunk that names this package, so that a later run recognises its own pictures (:func:`is_own_png`)
and replaces nothing else.
"""

from __future__ import annotations

import errno
import json
import os
import struct
import zlib
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import yaml

from litchi_torch.errors import DataError, InputError
from litchi_torch.outputs import atomic_write

__all__ = [
    "check_image_file",
    "is_own_png",
    "is_tagged",
    "read_image",
    "write_image",
    "write_json",
    "read_json",
    "write_yaml",
    "read_yaml",
    "check_rgb_uint8",
]

_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
#: The text chunk (keyword NUL text) that marks a PNG this package wrote.
_PNG_MARK = b"Software\x00litchi_torch"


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
    if image.shape[0] == 0 or image.shape[1] == 0:
        raise InputError(f"{name} is empty (shape {tuple(image.shape)})")
    return image


def check_image_file(path: str | Path) -> Path:
    """``path``, once it is sure to be a file (not yet that it decodes).

    Raises:
        DataError: it is a folder, missing, a symlink loop or a symlink to nothing.
    """
    path = Path(path)
    if path.is_dir():
        raise DataError(
            f"{path} is a folder, not an image file; name the image files (a shell glob such as {path}/*.png does)"
        )
    if not path.is_file():
        raise DataError(_missing(path, "image"))
    return path


def read_image(path: str | Path) -> np.ndarray:
    """Read an image file as ``uint8 (H, W, 3)`` RGB (grey images are expanded to three channels).

    Raises:
        DataError: the file is missing (:func:`check_image_file`) or does not decode as an image.
    """
    path = check_image_file(path)
    try:
        data = np.fromfile(str(path), dtype=np.uint8)
    except OSError as exc:
        raise DataError(f"cannot read image: {path} ({exc.strerror or exc})") from None
    img = cv2.imdecode(data, cv2.IMREAD_COLOR) if data.size else None
    if img is None:
        raise DataError(f"cannot decode image: {path} (is it a PNG/JPEG file?)")
    return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)


def _missing(path: Path, what: str) -> str:
    """Why ``path`` (not a file) cannot be read: a symlink loop, a symlink to nothing, or nothing."""
    if path.is_symlink():
        try:
            path.stat()
        except OSError as exc:
            if exc.errno == errno.ELOOP:
                return f"{path} is a symlink loop, not an {what}; point it at the {what} file"
        return f"{path} is a symlink to {os.readlink(path)}, which does not exist"
    return f"{what} not found: {path}"


def _png_text_chunk(data: bytes) -> bytes:
    """A PNG ``tEXt`` chunk of ``data`` (length, type, data, CRC of type and data)."""
    return struct.pack(">I", len(data)) + b"tEXt" + data + struct.pack(">I", zlib.crc32(b"tEXt" + data))


def is_own_png(path: str | Path) -> bool:
    """Whether ``path`` is a PNG that :func:`write_image` wrote (its mark is the first chunk after the header)."""
    try:
        with open(path, "rb") as fh:
            head = fh.read(8 + 25 + 12 + len(_PNG_MARK))
    except OSError:
        return False
    return head.startswith(_PNG_SIGNATURE) and head[33:] == _png_text_chunk(_PNG_MARK)


def write_image(path: str | Path, image: np.ndarray) -> None:
    """Write an RGB ``uint8 (H, W, 3)`` (or grey ``(H, W)``) image atomically; format from the
    suffix. A PNG carries the package's mark (:func:`is_own_png`)."""
    path = Path(path)
    if image.ndim == 3:
        image = cv2.cvtColor(check_rgb_uint8(image), cv2.COLOR_RGB2BGR)
    ok, buf = cv2.imencode(path.suffix or ".png", image)
    if not ok:
        raise InputError(f"cannot encode an image as '{path.suffix}' for {path}")
    data = buf.tobytes()
    if data.startswith(_PNG_SIGNATURE):  # the header chunk (IHDR) is 25 bytes; the mark follows it
        data = data[:33] + _png_text_chunk(_PNG_MARK) + data[33:]
    with atomic_write(path, "wb") as fh:
        fh.write(data)


def json_default(obj: Any) -> Any:
    """``json.dump``'s fallback: numpy scalars and arrays as plain numbers and lists."""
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
        json.dump(data, fh, indent=2, default=json_default)
        fh.write("\n")


def read_text(path: Path) -> str:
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
    text = read_text(path)
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise DataError(f"{path}:{exc.lineno}: not valid JSON ({exc.msg})") from None


def write_yaml(path: str | Path, data: Any) -> None:
    """Write YAML atomically."""
    with atomic_write(path) as fh:
        yaml.safe_dump(json.loads(json.dumps(data, default=json_default)), fh, sort_keys=False)


#: The largest file :func:`is_tagged` parses as YAML (a YAML parser is slow; a calibration is a few kB).
_MAX_TAGGED_YAML = 1 << 20


def is_tagged(path: str | Path, key: str, value: str) -> bool:
    """Whether ``path`` is a JSON or YAML mapping, or JSON Lines whose first line is one, whose
    ``key`` is ``value``: how a later run recognises the results documents, calibrations and
    tables this package writes. A JSON Lines file is read no further than its first line."""
    path = Path(path)
    try:
        with open(path, encoding="utf-8") as fh:
            first = fh.readline(_MAX_TAGGED_YAML)
            if _is_tagged_mapping(first, key, value):
                return True
            text = first + fh.read()
    except (OSError, UnicodeDecodeError):
        return False
    if _is_tagged_mapping(text, key, value):
        return True
    if len(text) > _MAX_TAGGED_YAML:
        return False
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError:
        return False
    return isinstance(data, dict) and data.get(key) == value


def _is_tagged_mapping(text: str, key: str, value: str) -> bool:
    """Whether ``text`` is JSON of a mapping whose ``key`` is ``value``."""
    try:
        data = json.loads(text)
    except ValueError:
        return False
    return isinstance(data, dict) and data.get(key) == value


def read_yaml(path: str | Path) -> Any:
    """Read a YAML file. Raises :class:`DataError` naming the file and the line of a syntax error."""
    path = Path(path)
    text = read_text(path)
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        line = f":{mark.line + 1}" if mark is not None else ""
        raise DataError(f"{path}{line}: not valid YAML ({getattr(exc, 'problem', exc)})") from None
