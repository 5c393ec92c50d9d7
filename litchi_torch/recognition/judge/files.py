"""A bundle's judge of candidate circles on disk: its files, and reading and writing them."""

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

__all__ = ["CENTRE_MODEL_FILE", "JUDGE_FILE", "JUDGE_MODEL_FILE", "Judge", "read_judge", "write_judge"]

#: The judge's record in a bundle folder.
JUDGE_FILE = "scorer.json"
#: A CNN judge's network, beside its record.
JUDGE_MODEL_FILE = "scorer.onnx"
#: A CNN judge's centre map, beside its record.
CENTRE_MODEL_FILE = "proposals.onnx"

#: Either kind of judge.
Judge = LogisticJudge | CnnJudge


def read_judge(
    bundle: str | Path,
    threads: int = 1,
    flips: int = LOOK_FLIPS,
    scales: Sequence[float] = LOOK_SCALES,
    group: float = LOOK_GROUP,
) -> LogisticJudge | CnnJudge | None:
    """The bundle's judge of candidates: a logistic scorer, a CNN head (``"kind": "cnn"``, run with
    ``threads`` onnxruntime threads, its second look averaging ``flips`` mirror images and crops of
    ``scales`` times the radius, shared by corrected circles within ``group`` of each other), or
    ``None`` when it has none."""
    path = Path(bundle) / JUDGE_FILE
    if not path.is_file():
        return None
    data = read_json(path)
    if isinstance(data, dict) and data.get("kind") == CNN_KIND:
        return replace(
            CnnJudge.from_dict(data, path.parent, str(path)),
            threads=threads,
            flips=flips,
            scales=tuple(scales),
            group=group,
        )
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
    """Write a judge of candidates into the bundle folder (atomically); returns the path of its
    ``scorer.json``. ``scorer`` is a logistic scorer, or a head's ONNX bytes (then ``threshold``,
    ``summary``, where its candidates were searched, ``region_threshold``, ``radius_min_px`` and
    ``grid_stride_px``, and the ONNX bytes of its centre map, ``proposals``, with its fine pass's
    enlargement ``fine_scale``, and the share of the fruit size of its small-fruit pass,
    ``small_fruit_pass``, go with it); either replaces the bundle's previous judge."""
    folder = Path(bundle)
    path, model, centres = folder / JUDGE_FILE, folder / JUDGE_MODEL_FILE, folder / CENTRE_MODEL_FILE
    if isinstance(judge, bytes):
        for file, data in ((model, judge), (centres, centre_map)):
            if data is not None:
                with atomic_write(file, "wb") as fh:
                    fh.write(data)
        head = CnnJudge(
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
        write_json(path, head.to_dict())
    else:
        write_json(path, judge.to_dict())
        model.unlink(missing_ok=True)
    if centre_map is None or not isinstance(judge, bytes):
        centres.unlink(missing_ok=True)
    return path
