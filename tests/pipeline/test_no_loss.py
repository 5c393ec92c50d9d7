"""Nothing lost: a command's output never replaces its inputs or a file of another kind, SIGTERM
cleans up like Ctrl-C, and a run killed at any point leaves the earlier output intact and no
temporary file that outlives the next run."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import cv2
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from litchi_torch.cli import main
from litchi_torch.config import config_to_dict
from litchi_torch.io import read_image, read_json, write_image, write_yaml
from litchi_torch.runtime.pipeline import load_calibration
from litchi_torch.runtime.recognizer import Recognizer

KILLS = settings(
    max_examples=2, deadline=None, derandomize=True, suppress_health_check=list(HealthCheck), database=None
)


def _run(argv: list[str], capsys) -> tuple[int, str]:
    code = main(argv)
    return code, capsys.readouterr().err.strip()


def _hidden(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if p.name.startswith("."))


def test_a_file_output_never_replaces_an_input(trained, synthetic_sets, tmp_path, capsys) -> None:
    """The cases of the report: detect onto its image or into its bundle, locate onto its
    calibration, calibrate onto a board image, an overlay onto a user's picture: each one line,
    exit 2, and the input byte for byte as it was."""
    _, bundle = trained
    scene = synthetic_sets["test"] / "scenes" / "0000"
    image = tmp_path / "img.png"
    image.write_bytes((scene / "left.png").read_bytes())
    calib = tmp_path / "cal.yaml"
    load_calibration(synthetic_sets["test"] / "calibration_true.yaml").save(calib)
    (tmp_path / "viz").mkdir()
    mine = tmp_path / "viz" / "img_detect.png"
    cv2.imwrite(str(mine), cv2.imread(str(image)))  # a picture of the user's, under an overlay's name
    before = {p: p.read_bytes() for p in (image, calib, mine, *bundle.iterdir())}
    common = ["--model", str(bundle)]
    for argv, message in [
        (["detect", str(image), *common, "--out", str(image)], "img.png is the input"),
        (["detect", str(image), *common, "--out", str(bundle / "manifest.json")], "lies inside the input"),
        (["locate", str(image), str(image), "--calib", str(calib), *common, "--out", str(calib)], "is the input"),
        (["calibrate", "--left", str(tmp_path / "i*.png"), "--right", str(image), "--out", str(image)], "is the input"),
        (
            ["detect", str(image), *common, "--out", str(tmp_path / "r.json"), "--viz", str(tmp_path / "viz")],
            "img_detect.png is there and is not a picture that litchi drew",
        ),
        (["detect", str(image), *common, "--out", str(tmp_path / "viz")], "is there and is not a results document"),
    ]:
        code, err = _run(argv, capsys)
        assert code == 2 and len(err.splitlines()) == 1 and message in err, (argv, err)
    assert {p: p.read_bytes() for p in before} == before
    # Its own kinds are replaced: the results and the overlay of an earlier run.
    mine.unlink()
    for _ in range(2):
        argv = ["detect", str(image), *common, "--out", str(tmp_path / "r.json"), "--viz", str(tmp_path / "viz")]
        assert _run(argv, capsys)[0] == 0
    assert read_json(tmp_path / "r.json")["command"] == "detect" and mine.is_file()


def test_demo_refuses_a_folder_of_ones_own_files(tmp_path, capsys) -> None:
    keep = tmp_path / "work"
    keep.mkdir()
    (keep / "notes.txt").write_text("precious")
    code, err = _run(["demo", "--out", str(keep)], capsys)
    assert code == 2 and "work is there and is not a demo folder, so it is not replaced" in err, err
    assert sorted(p.name for p in keep.iterdir()) == ["notes.txt"] and not _hidden(tmp_path)


def _spawn(argv: list[str], cwd: Path) -> subprocess.Popen:
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[2]), "OMP_NUM_THREADS": "1"}
    return subprocess.Popen(
        [sys.executable, "-m", "litchi_torch.cli", *argv], cwd=cwd, env=env, stderr=subprocess.PIPE, text=True
    )


def _kill_after(child: subprocess.Popen, folder: Path, delay_s: float, sig: int) -> int:
    """Wait for the child's first temporary file in ``folder`` (or its end), then ``delay_s``,
    then send ``sig``; the child's exit code."""
    deadline = time.monotonic() + 60
    while child.poll() is None and not _hidden(folder) and time.monotonic() < deadline:
        time.sleep(0.02)
    time.sleep(delay_s)
    if child.poll() is None:
        child.send_signal(sig)
    return child.wait(timeout=120)


def test_sigterm_cleans_up_like_ctrl_c(synthetic_sets, tmp_path) -> None:
    """SIGTERM (what ``timeout`` and service managers send) mid-render: exit 143, one line, the
    half-written set removed and the earlier set intact."""
    assert main(["synth", "--out", str(tmp_path / "set"), "--scenes", "1"]) == 0
    before = sorted(p.relative_to(tmp_path) for p in (tmp_path / "set").rglob("*"))
    child = _spawn(["synth", "--out", "set", "--scenes", "200", "--quiet"], tmp_path)
    code = _kill_after(child, tmp_path, 0.5, signal.SIGTERM)
    err = child.stderr.read().strip()
    assert code == 143 and err == "litchi synth: terminated", (code, err)
    assert not _hidden(tmp_path) and sorted(p.relative_to(tmp_path) for p in (tmp_path / "set").rglob("*")) == before


@KILLS
@given(delay_s=st.floats(0, 1.5), sig=st.sampled_from([signal.SIGTERM, signal.SIGKILL]))
def test_a_killed_synth_leaves_the_earlier_set(delay_s, sig, tmp_path_factory) -> None:
    root = tmp_path_factory.mktemp("synth")
    assert main(["synth", "--out", str(root / "set"), "--scenes", "1", "--seed", "3"]) == 0
    truth = (root / "set" / "scenes" / "0000" / "truth.json").read_bytes()
    _kill_after(_spawn(["synth", "--out", "set", "--scenes", "200", "--quiet"], root), root, delay_s, sig)
    assert main(["synth", "--out", str(root / "other"), "--scenes", "1"]) == 0  # the next run into that folder
    scenes = sorted(p.name for p in (root / "set" / "scenes").iterdir())
    assert scenes == ["0000"] and (root / "set" / "scenes" / "0000" / "truth.json").read_bytes() == truth
    assert not _hidden(root)


@KILLS
@given(delay_s=st.floats(0, 1.0), sig=st.sampled_from([signal.SIGTERM, signal.SIGKILL]))
def test_a_killed_detect_leaves_the_earlier_results(delay_s, sig, trained, synthetic_sets, tmp_path_factory) -> None:
    _, bundle = trained
    root = tmp_path_factory.mktemp("detect")
    images = sorted(str(p) for p in (synthetic_sets["test"] / "scenes").glob("*/left.png"))
    argv = ["detect", *images, "--model", str(bundle), "--out", "r.json", "--viz", "viz"]
    assert main([*argv[:2], "--model", str(bundle), "--out", str(root / "r.json")]) == 0
    first = (root / "r.json").read_bytes()
    _kill_after(_spawn(argv, root), root, delay_s, sig)
    got = json.loads((root / "r.json").read_text())  # whole: the earlier one, or the new one complete
    assert (root / "r.json").read_bytes() == first or len(got["images"]) == len(images)
    write_image(root / "viz" / "next.png", read_image(images[0]))  # the next write into each folder
    assert main(["detect", images[0], "--model", str(bundle), "--out", str(root / "r.json")]) == 0
    assert not _hidden(root) and not _hidden(root / "viz")


@settings(max_examples=2, deadline=None, derandomize=True, suppress_health_check=list(HealthCheck), database=None)
@given(delay_s=st.floats(0, 3.0), sig=st.sampled_from([signal.SIGTERM, signal.SIGKILL]))
def test_a_killed_train_leaves_the_earlier_bundle(delay_s, sig, trained, synthetic_sets, tmp_path_factory) -> None:
    """The bundle of an earlier run still loads, its files matching its manifest's digests."""
    result, bundle = trained
    root = tmp_path_factory.mktemp("train")
    shutil.copytree(bundle, root / "b")  # the earlier run's bundle
    write_yaml(root / "small.yaml", config_to_dict(result.net.cfg))
    argv = ["train", "--data", f"synthetic:{synthetic_sets['test']}", "--config", "small.yaml", "--out", "b", "--quiet"]
    _kill_after(_spawn(argv, root), root, delay_s, sig)
    assert main(["synth", "--out", str(root / "set"), "--scenes", "1"]) == 0  # the next run into that folder
    assert not _hidden(root)
    Recognizer(root / "b")  # whole, the earlier bundle or the new one: its files match their digests
