"""A bundle's judge of candidate circles on disk: its files, reading and writing them, and reading
the files of a bundle written before the judge had one name.

A judge is a record, ``judge.json``: a logistic judge's weights, or a CNN judge's options with the
name and digest of its network, ``judge.onnx``, and of its centre map, ``centres.onnx``, if it has
one. Bundles written before were ``scorer.json``, ``scorer.onnx`` and ``proposals.onnx``, with the
centre map under ``proposals``; :func:`read_judge` reads them as they are, and :func:`write_judge`
removes them, so that a bundle holds one judge.
"""

from __future__ import annotations

import hashlib
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

from litchi_torch.io import atomic_write, read_json, write_json
from litchi_torch.recognition.judge.centres import CentreMap
from litchi_torch.recognition.judge.cnn import (
    CNN_KIND,
    LOOK_FLIPS,
    LOOK_GROUP,
    LOOK_SCALES,
    RADIUS_MIN_BEFORE,
    REGION_THRESHOLD_BEFORE,
    CnnJudge,
)
from litchi_torch.recognition.judge.logistic import LogisticJudge

__all__ = [
    "CENTRE_MODEL_FILE",
    "JUDGE_FILE",
    "JUDGE_MODEL_FILE",
    "OLD_FILES",
    "Judge",
    "read_judge",
    "upgrade_record",
    "write_judge",
]

#: The judge's record in a bundle folder.
JUDGE_FILE = "judge.json"
#: A CNN judge's network, beside its record.
JUDGE_MODEL_FILE = "judge.onnx"
#: A CNN judge's centre map, beside its record.
CENTRE_MODEL_FILE = "centres.onnx"

#: Either kind of judge.
Judge = LogisticJudge | CnnJudge

#: The same files in a bundle written before the rename. Its record names its own ONNX files, so
#: they are read under their old names; only the record is looked for under both.
OLD_FILES = {JUDGE_FILE: "scorer.json", JUDGE_MODEL_FILE: "scorer.onnx", CENTRE_MODEL_FILE: "proposals.onnx"}
#: Keys of such a record (new: old), and of its summary.
_OLD_KEYS = {"centre_map": "proposals"}
_OLD_SUMMARY_KEYS = {"networks": "heads", "centre_map": "proposals"}


def upgrade_record(data: Any) -> Any:
    """A judge record as this version writes it: the keys of a record written before the rename
    (its centre map, its summary's network count and centre map) under their new names."""
    if not isinstance(data, dict):
        return data
    data = _renamed(data, _OLD_KEYS)
    if isinstance(data.get("summary"), dict):
        data["summary"] = _renamed(data["summary"], _OLD_SUMMARY_KEYS)
    return data


def _renamed(data: dict[str, Any], keys: dict[str, str]) -> dict[str, Any]:
    """``data`` with each old key of ``keys`` (new: old) under its new name, unless that is there."""
    out = dict(data)
    for new, old in keys.items():
        if old in out and new not in out:
            out[new] = out.pop(old)
    return out


def _record_path(folder: Path) -> Path | None:
    """The judge's record in ``folder``: ``judge.json``, else an older bundle's, else ``None``."""
    for name in (JUDGE_FILE, OLD_FILES[JUDGE_FILE]):
        if (folder / name).is_file():
            return folder / name
    return None


def read_judge(
    bundle: str | Path,
    threads: int = 1,
    flips: int = LOOK_FLIPS,
    scales: Sequence[float] = LOOK_SCALES,
    group: float = LOOK_GROUP,
) -> Judge | None:
    """The bundle's judge, or ``None`` when it has none.

    A CNN judge runs with ``threads`` onnxruntime threads; its second look averages ``flips`` mirror
    images and crops of ``scales`` times the radius, shared by corrected circles within ``group``
    of each other (:class:`~litchi_torch.recognition.judge.cnn.CnnJudge`).

    Raises:
        BundleError: the record is not a judge, or a CNN judge's network is missing or changed.
    """
    path = _record_path(Path(bundle))
    if path is None:
        return None
    data = upgrade_record(read_json(path))
    if isinstance(data, dict) and data.get("kind") == CNN_KIND:
        judge = CnnJudge.from_dict(data, path.parent, str(path))
        return replace(judge, threads=threads, flips=flips, scales=tuple(scales), group=group)
    return LogisticJudge.from_dict(data, str(path))


def write_judge(
    bundle: str | Path,
    judge: LogisticJudge | bytes,
    threshold: float = 0.5,
    summary: dict[str, Any] | None = None,
    region_threshold: float = REGION_THRESHOLD_BEFORE,
    radius_min_px: float = RADIUS_MIN_BEFORE,
    grid_stride_px: float = 0.0,
    centre_map: bytes | None = None,
    fine_scale: float = 0.0,
    small_fruit_pass: float = 0.0,
) -> Path:
    """Write a judge into the bundle folder, in place of its previous one (atomically, file by file);
    returns the path of its record.

    Args:
        bundle: the bundle folder.
        judge: a logistic judge, or a CNN judge's ONNX bytes; the other arguments are the CNN
            judge's: its threshold, summary, where its candidates are searched
            (``region_threshold``, ``radius_min_px``, ``grid_stride_px``), its centre map's ONNX
            bytes with that map's fine-pass enlargement ``fine_scale``, and its small-fruit pass.
    """
    folder = Path(bundle)
    path, model, centres = folder / JUDGE_FILE, folder / JUDGE_MODEL_FILE, folder / CENTRE_MODEL_FILE
    if isinstance(judge, bytes):
        for file, data in ((model, judge), (centres, centre_map)):
            if data is not None:
                with atomic_write(file, "wb") as fh:
                    fh.write(data)
        cnn = CnnJudge(
            model,
            float(threshold),
            hashlib.sha256(judge).hexdigest(),
            region_threshold=float(region_threshold),
            radius_min_px=float(radius_min_px),
            grid_stride_px=float(grid_stride_px),
            summary=dict(summary or {}),
            centre_map=None
            if centre_map is None
            else CentreMap(centres, hashlib.sha256(centre_map).hexdigest(), fine_scale=float(fine_scale)),
            small_fruit_pass=float(small_fruit_pass),
        )
        write_json(path, cnn.to_dict())
    else:
        write_json(path, judge.to_dict())
        model.unlink(missing_ok=True)
    if centre_map is None or not isinstance(judge, bytes):
        centres.unlink(missing_ok=True)
    for old in OLD_FILES.values():  # an older bundle's judge, now replaced
        (folder / old).unlink(missing_ok=True)
    return path
