"""A bundle's judge files: the names this version writes, and a bundle written under the old names
(``scorer.json``, ``scorer.onnx``, ``proposals.onnx``, the centre map under ``proposals``) still loads."""

from __future__ import annotations

import hashlib

import numpy as np

from litchi_torch.io import read_json, write_json
from litchi_torch.recognition.judge.centres import CentreMap
from litchi_torch.recognition.judge.cnn import CnnJudge
from litchi_torch.recognition.judge.files import (
    CENTRE_MODEL_FILE,
    JUDGE_FILE,
    JUDGE_MODEL_FILE,
    OLD_FILES,
    read_judge,
    upgrade_record,
    write_judge,
)
from litchi_torch.recognition.judge.logistic import FEATURES, LogisticJudge
from litchi_torch.training.judge.centre_net import CentreNet, export_centre_net
from litchi_torch.training.judge.cnn_net import CnnJudgeNet, export_cnn_judge_net


def _sha(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def _write_old_cnn_bundle(folder, net: bytes, centres: bytes) -> None:
    """A CNN judge with its centre map as a bundle written before the rename held it, by hand."""
    (folder / "scorer.onnx").write_bytes(net)
    (folder / "proposals.onnx").write_bytes(centres)
    write_json(
        folder / "scorer.json",
        {
            "kind": "cnn",
            "model": "scorer.onnx",
            "sha256": _sha(net),
            "threshold": 0.4,
            "crop": 32,
            "context": 1.5,
            "region_threshold": 0.3,
            "radius_min_px": 6.0,
            "grid_stride_px": 0.0,
            "summary": {"images": 6, "heads": 2, "proposals": True},
            "proposals": {
                "model": "proposals.onnx",
                "sha256": _sha(centres),
                "threshold": 0.2,
                "limit": 200,
                "fine_scale": 2.0,
                "summary": {},
            },
        },
    )


def test_the_new_names_are_written() -> None:
    assert (JUDGE_FILE, JUDGE_MODEL_FILE, CENTRE_MODEL_FILE) == ("judge.json", "judge.onnx", "centres.onnx")
    assert OLD_FILES == {"judge.json": "scorer.json", "judge.onnx": "scorer.onnx", "centres.onnx": "proposals.onnx"}


def test_a_cnn_judge_under_the_old_names_loads_and_a_refit_replaces_it(tmp_path) -> None:
    net, centres = export_cnn_judge_net(CnnJudgeNet().eval()), export_centre_net(CentreNet().eval())
    _write_old_cnn_bundle(tmp_path, net, centres)
    judge = read_judge(tmp_path, threads=2)
    assert isinstance(judge, CnnJudge) and isinstance(judge.centre_map, CentreMap)
    assert judge.model == tmp_path / "scorer.onnx" and judge.centre_map.model == tmp_path / "proposals.onnx"
    assert (judge.threshold, judge.region_threshold, judge.radius_min_px) == (0.4, 0.3, 6.0)
    assert judge.centre_map.fine_scale == 2.0 and judge.centre_map.threads == 2
    assert judge.summary == {"images": 6, "networks": 2, "centre_map": True}  # the summary's keys renamed too
    rng = np.random.default_rng(0)
    work, union = rng.integers(0, 256, (40, 56, 3), dtype=np.uint8), rng.random((40, 56)).astype(np.float32)
    moved, p, _ = judge.judge(work, union, np.array([[20.0, 20.0, 8.0]]))
    assert moved.shape == (1, 3) and 0 < p[0] < 1  # its network runs
    assert judge.centre_map.run(work, union).shape == (5, 10, 14)
    # Written again, it is under the new names, and the old files are gone: one judge per bundle.
    write_judge(tmp_path, net, judge.threshold, judge.summary, centre_map=centres, fine_scale=2.0)
    assert sorted(f.name for f in tmp_path.iterdir()) == sorted([JUDGE_FILE, JUDGE_MODEL_FILE, CENTRE_MODEL_FILE])
    record = read_json(tmp_path / JUDGE_FILE)
    assert record["model"] == JUDGE_MODEL_FILE and record["centre_map"]["model"] == CENTRE_MODEL_FILE
    again = read_judge(tmp_path)
    assert again.sha256 == judge.sha256 and again.centre_map.sha256 == judge.centre_map.sha256


def test_a_logistic_judge_under_the_old_name_loads(tmp_path) -> None:
    n = len(FEATURES)
    old = LogisticJudge((0.0,) * n, (1.0,) * n, (0.5,) * n, -1.0, 0.2, region_threshold=0.3, summary={"images": 3})
    write_json(tmp_path / "scorer.json", old.to_dict())
    assert read_judge(tmp_path) == old
    write_judge(tmp_path, old)
    assert [f.name for f in tmp_path.iterdir()] == [JUDGE_FILE] and read_judge(tmp_path) == old


def test_the_new_record_is_read_before_an_old_one(tmp_path) -> None:
    """A bundle that holds both (an old judge left beside a new one by hand) is judged by the new."""
    n = len(FEATURES)
    new, old = (LogisticJudge((0.0,) * n, (1.0,) * n, (0.0,) * n, b, 0.2) for b in (1.0, -1.0))
    write_json(tmp_path / "scorer.json", old.to_dict())
    write_json(tmp_path / JUDGE_FILE, new.to_dict())
    assert read_judge(tmp_path) == new


def test_upgrade_record_keeps_new_keys_and_other_values() -> None:
    record = {"kind": "cnn", "proposals": {"limit": 5}, "summary": {"heads": 2, "epochs": 3}}
    assert upgrade_record(record) == {
        "kind": "cnn",
        "centre_map": {"limit": 5},
        "summary": {"networks": 2, "epochs": 3},
    }
    assert record["proposals"] == {"limit": 5}  # the record read is left as it was
    current = {"centre_map": {"limit": 1}, "summary": {"networks": 1}}
    assert upgrade_record(current) == current and upgrade_record([1, 2]) == [1, 2]
