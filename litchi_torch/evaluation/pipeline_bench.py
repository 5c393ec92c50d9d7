"""``litchi bench pipeline``: one whole stereo pair (rectify, graph, post-processing, NCC matching)
on a synthetic 640x480 scene, per fusion and thread count (medians after warm-up): ``or`` and
``learned``, ``judge`` when the bundle has a judge of candidates and ``detector`` when it has a
detector."""

from __future__ import annotations

import json
import statistics
import tempfile
from pathlib import Path

from litchi_torch.errors import InputError

__all__ = ["bench_memory", "bench_pipeline", "rendered_pair"]


def bench_pipeline(
    size: tuple[int, int],
    threads: list[int],
    repeat: int,
    model: Path | None,
    overrides: dict | None = None,
    reference: bool = False,
    profile: int = 0,
    fruit: list[int] | None = None,
) -> dict:
    """Stage medians (ms) of :class:`~litchi_torch.runtime.pipeline.StereoLocator` on a rendered pair, the
    bundle's configuration replaced where ``overrides`` (``{section: {key: value}}``) says; with
    ``reference``, also of the OpenCV + scikit-learn reference
    (:mod:`~litchi_torch.evaluation.reference_pipeline`) in the same run, and its total over each
    fusion's; with ``profile`` > 0, also the ``profile`` functions of most own time per pair of
    each fusion (cProfile, in runs apart from the timed ones); with ``fruit``, on one pair per
    count rendered with that many fruit (as many as fit; a ``fruit`` column says how many)."""
    from litchi_torch.evaluation.bench import torch_threads
    from litchi_torch.recognition.detector import DETECTOR_FILE
    from litchi_torch.recognition.judge.files import read_judge
    from litchi_torch.runtime.pipeline import StereoLocator

    if model is None:
        raise InputError(
            "the pipeline benchmark needs a bundle: pass --model BUNDLE (e.g. litchi_torch/models/default)"
        )
    if size not in ((640, 480), (1280, 960)):
        raise InputError("the pipeline benchmark renders the paper's rig: --size 640x480 or 1280x960")
    fusions = ("or", "learned", *(("judge",) if read_judge(model) is not None else ()))
    fusions += ("detector",) if (Path(model) / DETECTOR_FILE).is_file() else ()
    if reference:
        _need_sklearn()
    rows: list[dict] = []
    profiles: dict[str, list[dict]] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for count in fruit or [None]:
            left, right, calib, n = rendered_pair(Path(tmp) / f"fruit_{count}", size, count)
            column = {} if count is None else {"fruit": n}
            label = "" if count is None else f", {n} fruit" + ("" if n == count else f" (of {count} asked)")
            for t in threads:
                for fusion in fusions:
                    with torch_threads(t):
                        locator = StereoLocator.from_bundle(model, calib, threads=t, fusion=fusion, overrides=overrides)
                        for _ in range(3):
                            locator.locate(left, right)
                        runs = [locator.locate(left, right).timing_ms for _ in range(repeat)]
                        if profile:
                            profiles[f"{fusion}, {t} thread(s){label}"] = _profile(
                                locator, left, right, repeat, profile
                            )
                    med = {k: round(statistics.median(r[k] for r in runs), 2) for k in runs[0]}
                    rows.append({"fusion": fusion, "threads": t, **column, **med, "label": label})
                if reference:
                    stages = [k for k in rows[0] if k not in ("fusion", "threads", "fruit", "label")]
                    rows.append(
                        {**_reference_row(model, locator, left, right, t, repeat, stages), **column, "label": label}
                    )
    columns = [k for k in rows[0] if k != "label"]
    result = {
        "stage": "pipeline",
        "size": f"{size[0]}x{size[1]}",
        "rows": [{k: r[k] for k in columns} for r in rows],
        "reference": "paper: 2.5 s per stereo pair (MATLAB, Core i5-2500)",
    }
    if profile:
        result["profile"] = profiles
    if reference:
        ref = {(r["threads"], r["label"]): r["total"] for r in rows if r["fusion"] == REFERENCE}
        result["speed-up"] = {
            f"{r['fusion']}, {r['threads']} thread(s){r['label']}": round(ref[r["threads"], r["label"]] / r["total"], 2)
            for r in rows
            if r["fusion"] != REFERENCE
        }
        result["reference"] += "; speed-up = the OpenCV + scikit-learn reference's total / ours, same pair and run"
    return result


def rendered_pair(folder: Path, size: tuple[int, int], fruit: int | None) -> tuple:
    """The benchmark's rendered pair (sunny, front-lit, partly hidden; seed 1000), with ``fruit``
    fruit when given: ``(left, right, calibration, fruit in it)``."""
    from litchi_torch.config import load_config
    from litchi_torch.data.synthetic import write_dataset
    from litchi_torch.io import read_image
    from litchi_torch.runtime.pipeline import load_calibration

    cfg = None if fruit is None else load_config(overrides={"synthetic": {"min_fruit": fruit, "max_fruit": fruit}})
    summary = write_dataset(folder, 1, seed=1000, condition="SFP", size=size, cfg=cfg)
    scene = folder / "scenes" / "0000"
    left, right = read_image(scene / "left.png"), read_image(scene / "right.png")
    return left, right, load_calibration(folder / "calibration_true.yaml"), int(summary["fruit"])


def _profile(locator, left, right, repeat: int, top: int) -> list[dict]:
    """The ``top`` functions of most own time in ``repeat`` located pairs, per pair (cProfile)."""
    import cProfile
    import pstats

    prof = cProfile.Profile()
    prof.enable()
    for _ in range(repeat):
        locator.locate(left, right)
    prof.disable()
    rows = [
        {
            "function": f"{Path(file).name}:{line}({name})",
            "calls": round(calls / repeat, 1),
            "own_ms": round(own * 1e3 / repeat, 2),
            "cumulative_ms": round(cumulative * 1e3 / repeat, 2),
        }
        for (file, line, name), (_, calls, own, cumulative, _) in pstats.Stats(prof).stats.items()  # type: ignore[attr-defined]
    ]
    return sorted(rows, key=lambda r: -r["own_ms"])[:top]


#: The fusion column of the reference's rows.
REFERENCE = "reference (OpenCV + scikit-learn)"


def _need_sklearn() -> None:
    try:
        import sklearn  # noqa: F401
    except ImportError:
        raise InputError(
            "bench pipeline --reference needs scikit-learn: pip install -c configs/constraints.txt '.[reference]'"
        ) from None


def _reference_row(model, locator, left, right, threads: int, repeat: int, stages: list[str]) -> dict:
    """Stage medians (ms) of the reference on the pair, in the columns of ours (``keys``)."""
    import cv2
    from threadpoolctl import threadpool_limits

    from litchi_torch.evaluation.reference_pipeline import ReferencePipeline

    ref = ReferencePipeline(model, locator.calibration, locator.working_calibration, locator.recognizer.cfg)
    previous = cv2.getNumThreads()
    cv2.setNumThreads(threads)
    try:
        with threadpool_limits(threads):
            for _ in range(3):
                ref.locate(left, right)
            runs = [ref.locate(left, right)[0] for _ in range(repeat)]
    finally:
        cv2.setNumThreads(previous)
    med = {k: statistics.median(r[k] for r in runs) for k in runs[0]}
    # Its stages under ours' names: the graph is features and classifiers; the rest has no stage of its own.
    named = {"graph": med["features and classifiers"], "postprocess": med["post-processing"], **med}
    return {"fusion": REFERENCE, "threads": threads, **{k: round(named[k], 2) if k in named else "" for k in stages}}


# A fresh interpreter with the torch-free runtime only: its peak resident memory is what a robot's
# process needs. The peak is the kernel's VmHWM, which a new program starts afresh; getrusage's
# ru_maxrss would carry this (torch-side) parent's peak over through fork and exec.
_MEMORY_CHILD = """
import json, re, sys
from pathlib import Path
def peak_mb():
    return int(re.search(r"VmHWM:\\s+(\\d+) kB", Path("/proc/self/status").read_text())[1]) / 1024
from litchi_torch.io import read_image
from litchi_torch.runtime import StereoLocator, load_calibration
bundle, calib, left, right, threads, fusion = sys.argv[1:7]
imports = peak_mb()
locator = StereoLocator.from_bundle(bundle, load_calibration(calib), threads=int(threads), fusion=fusion)
for _ in range(3):
    locator.locate(read_image(left), read_image(right))
print(json.dumps({"imports_mb": imports, "peak_mb": peak_mb(), "torch": "torch" in sys.modules}))
"""


def bench_memory(size: tuple[int, int], threads: list[int], model: str | Path | None) -> dict:
    """The torch-free runtime's peak resident memory for a stereo pair at ``size``, per fusion and
    thread count, each in a process of its own (Linux's ``VmHWM``), beside the peak of its imports
    alone, and the bundle's size on disk (all of it, and what the runtime reads).

    Raises:
        InputError: no bundle, an unsupported size, or not Linux (no ``/proc/self/status``).
    """
    import subprocess
    import sys

    from litchi_torch.data.synthetic import write_dataset
    from litchi_torch.recognition.detector import DETECTOR_FILE
    from litchi_torch.recognition.judge.files import read_judge

    if model is None:
        raise InputError("the memory benchmark needs a bundle: pass --model BUNDLE (e.g. litchi_torch/models/default)")
    if size not in ((640, 480), (1280, 960)):
        raise InputError("the memory benchmark renders the paper's rig: --size 640x480 or 1280x960")
    if not Path("/proc/self/status").is_file():
        raise InputError("the memory benchmark reads Linux's /proc/self/status, which this system has not")
    fusions = ("or", "learned", *(("judge",) if read_judge(model) is not None else ()))
    fusions += ("detector",) if (Path(model) / DETECTOR_FILE).is_file() else ()
    files = [p for p in Path(model).iterdir() if p.is_file()]
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        write_dataset(tmp, 1, seed=1000, condition="SFP", size=size)
        scene = Path(tmp) / "scenes" / "0000"
        views = [str(Path(tmp) / "calibration_true.yaml"), str(scene / "left.png"), str(scene / "right.png")]
        for t in threads:
            for fusion in fusions:
                argv = [sys.executable, "-c", _MEMORY_CHILD, str(model), *views, str(t), fusion]
                out = json.loads(subprocess.run(argv, capture_output=True, text=True, check=True).stdout)
                if out["torch"]:
                    raise RuntimeError("the runtime imported torch")  # a fault of ours: the contract says it must not
                rows.append(
                    {
                        "fusion": fusion,
                        "threads": t,
                        "imports_mb": round(out["imports_mb"], 1),
                        "peak_mb": round(out["peak_mb"], 1),
                    }
                )
    return {
        "stage": "memory",
        "size": f"{size[0]}x{size[1]}",
        "rows": rows,
        "reference": f"bundle on disk: {sum(p.stat().st_size for p in files) / 2**20:.1f} MB, of which the runtime "
        f"reads {sum(p.stat().st_size for p in files if p.name != 'state.pt') / 2**20:.1f} MB (all but state.pt)",
    }
