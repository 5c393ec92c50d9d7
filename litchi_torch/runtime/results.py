"""The one results schema of every command and of the Python API (versioned, torch-free).

A results document::

    {"schema": "litchi_torch.results", "version": 2, "command": "detect" | "locate" | "eval",
     "images": [IMAGE, ...]                       # detect
     "pairs":  [{"left_rectified": IMAGE, "right": PATH, "rectified_scale": s, "matches": [MATCH, ...],
                 "timing_ms": {...}}, ...]}                                           # locate
     "data": [...], "judge": {...} | null, "recognition": {...}, ...   # eval: its tables

As JSON Lines (``--jsonl``), the first line is the document without its records and with
``"lines": "images" | "pairs"``, and each further line is one record.

    IMAGE = {"image": PATH, "width": W, "height": H, "fusion": "or" | "vote" | "learned" | "judge" | "detector",
             "scale": working px per input px along x (along y: scale / fruit_aspect),
             "fruit_diameter_px": the expected fruit diameter used (px at the working size;
                 per image with --fruit-diameter auto; the detector: the median it found, input px),
             "fruit_aspect": the fruit height / width used (per image with --fruit-aspect auto),
             "judged": whether the bundle's judge of candidates chose the circles (fruit scores
                 are then its probabilities),
             "fruit": [{"id", "x", "y", "r" (half-width), "box": [x1, y1, x2, y2], "score", "classifiers": [names]}],
             "clusters": [{"id", "category": "A" | "B" | "C", "box", "centre": [x, y], "members": [fruit ids]}],
             "per_classifier": {name: [{"x", "y", "r", "score"}]}, "timing_ms": {...}}
    MATCH = {"cluster": id, "status": "matched" | "undetermined" | "rejected", "reason": str,
             "box_right": [x1, y1, x2, y2] | null, "disparity_px": d | null, "ncc": s | null,
             "xyz_mm": [X, Y, Z] | null, "box_left_rectified": [...], "box_right_rectified": [...] | null}

Coordinates are pixels of the image the user passed in (x right, y down, origin at the top-left
pixel centre); fields in the rectified frame say so in their name. Millimetres are in the left
rectified camera frame.
"""

from __future__ import annotations

import contextlib
import json
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

from litchi_torch.errors import DataError
from litchi_torch.io import is_tagged, json_default, read_text, write_json
from litchi_torch.outputs import OutputKind, atomic_write
from litchi_torch.recognition.labels import fruit_labels
from litchi_torch.runtime.recognizer import Recognition

__all__ = [
    "RESULTS_KIND",
    "SCHEMA",
    "SCHEMA_VERSION",
    "recognition_to_dict",
    "document",
    "results_writer",
    "read_results",
]

SCHEMA = "litchi_torch.results"
#: 2: ``scored`` became ``judged``, and the fusion and the source ``scored`` became ``judge``.
SCHEMA_VERSION = 2
#: A results document, recognised by its schema tag: what ``detect``, ``locate`` and ``eval`` may replace.
RESULTS_KIND = OutputKind("a results document", lambda path: is_tagged(path, "schema", SCHEMA))


def _r(v: float, nd: int = 2) -> float:
    return round(float(v), nd)


def recognition_to_dict(image: str | Path, rec: Recognition) -> dict[str, Any]:
    """The ``IMAGE`` record of one recognition."""
    w, h = rec.image_size
    return {
        "image": str(image),
        "width": w,
        "height": h,
        "fusion": rec.fusion,
        "scale": _r(rec.scale, 5),
        "fruit_diameter_px": _r(rec.fruit_diameter_px),
        "fruit_aspect": _r(rec.fruit_aspect, 3),
        "judged": rec.judged,
        "fruit": [
            {
                "id": i,
                "x": _r(c.x),
                "y": _r(c.y),
                "r": _r(c.r),
                "box": [_r(v) for v in box],
                "score": _r(c.score, 3),
                "classifiers": sorted(c.sources),
            }
            for i, (c, box) in enumerate(zip(rec.fruit, fruit_labels(rec.fruit, (h, w))))
        ],
        "clusters": [
            {
                "id": k,
                "category": cl.category,
                "box": [_r(v) for v in cl.box],
                "centre": [_r(v) for v in cl.centre],
                "members": list(cl.members),
            }
            for k, cl in enumerate(rec.clusters)
        ],
        "per_classifier": {
            name: [{"x": _r(c.x), "y": _r(c.y), "r": _r(c.r), "score": _r(c.score, 3)} for c in circles]
            for name, circles in rec.per_classifier.items()
        },
        "timing_ms": {k: _r(v) for k, v in rec.timing_ms.items()},
    }


def document(command: str, **items: Any) -> dict[str, Any]:
    """A whole results document (``images=[...]`` for detect, ``pairs=[...]`` for locate)."""
    return {"schema": SCHEMA, "version": SCHEMA_VERSION, "command": command, **items}


@contextlib.contextmanager
def results_writer(path: str | Path, command: str, key: str, jsonl: bool = False) -> Iterator[Callable[[dict], None]]:
    """A function that takes one record (an ``IMAGE`` or a pair) at a time, and writes the results
    of ``command`` to ``path`` when the block ends without an error (nothing is written otherwise).

    JSON: one :func:`document` whose ``key`` lists the records. JSON Lines (``jsonl``): a header line,
    the document without its records and ``"lines": key``, then one record per line, each written as
    it comes, so that a long run holds no more than one record in memory.
    """
    if jsonl:
        with atomic_write(path) as fh:
            fh.write(json.dumps(document(command, lines=key)) + "\n")
            yield lambda record: fh.write(json.dumps(record, default=json_default) + "\n")
        return
    records: list[dict] = []
    yield records.append
    write_json(path, document(command, **{key: records}))


def read_results(path: str | Path) -> dict[str, Any]:
    """A results document from ``path``, written as JSON or as JSON Lines (then gathered into one).

    Raises:
        DataError: the file is not a results document of this package.
    """
    path = Path(path)
    text = read_text(path)
    try:
        data = json.loads(text)
    except json.JSONDecodeError:
        data = _gather_lines(path, text)
    if not (isinstance(data, dict) and data.get("schema") == SCHEMA):
        raise DataError(f"{path} is not a litchi_torch results document")
    return data


def _gather_lines(path: Path, text: str) -> dict[str, Any]:
    """The document of a JSON Lines results file."""
    try:
        head, *lines = [json.loads(line) for line in text.splitlines() if line.strip()]
    except (json.JSONDecodeError, ValueError):
        raise DataError(f"{path} is neither JSON nor JSON Lines") from None
    if not isinstance(head, dict) or "lines" not in head:
        raise DataError(f"{path} is not a litchi_torch results document")
    key = head.pop("lines")
    return {**head, key: lines}
