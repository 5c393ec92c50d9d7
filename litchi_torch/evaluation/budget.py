"""``litchi bench budget``: per stage of a stereo pair on one thread, the work it must do, the time
it takes and a floor under that time on this machine (a roofline: the work at measured rates).

The work of an ONNX graph is read from onnxruntime's own profile of a few runs: the multiply-adds
of its convolutions and matrix products (``Conv``, ``MatMul``, ``Gemm``, from each node's input and
output shapes; other operators count none) and the bytes of every tensor its nodes write. The
rates come from a fresh process with one BLAS thread: a dense float32 matrix product gives the
multiply-add rate, a large array copy the memory bandwidth. These are what this machine's own
libraries reach on one core, not the core's hardware peak. A graph's floor is the larger of its
work at each rate; what is not a graph (rectification, the masks and circles, NCC) is given the
floor of one pass over what it must read (and, for rectification, write).
"""

from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
import tempfile
from collections import defaultdict
from pathlib import Path

import numpy as np

from litchi_torch.errors import InputError

__all__ = ["bench_budget", "graph_work", "machine_peaks"]

# One thread of BLAS and a single-threaded copy, in a fresh process so that the parent's thread
# pools cannot change them: the rates a one-core robot computer reaches with these libraries.
_PEAKS_CHILD = """
import json, time, numpy as np
a = np.random.default_rng(0).random((1024, 1024), dtype=np.float32)
b = np.random.default_rng(1).random((1024, 1024), dtype=np.float32)
big = np.ones(64 * 2**20 // 4, np.float32)
out = np.empty_like(big)
def best(f, n):
    f()
    return min(_t(f) for _ in range(n))
def _t(f):
    t = time.perf_counter(); f(); return time.perf_counter() - t
gemm = best(lambda: a @ b, 7)
copy = best(lambda: np.copyto(out, big), 7)
print(json.dumps({"mac_per_s": 1024**3 / gemm, "bytes_per_s": 2 * big.nbytes / copy}))
"""

#: Environment variables that set the BLAS thread count of the peaks' process.
_ONE_THREAD = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "BLIS_NUM_THREADS")

#: Bytes per element of the tensor types a profile names.
_ITEM_BYTES = {"float": 4, "float16": 2, "double": 8, "int64": 8, "int32": 4, "int8": 1, "uint8": 1, "bool": 1}

#: Profiled runs of each graph, after one warm-up run (the per-operator times are their mean).
_PROFILED_RUNS = 3


def machine_peaks() -> dict[str, float]:
    """This machine's float32 multiply-add rate (``mac_per_s``, a 1024x1024 matrix product) and
    memory bandwidth (``bytes_per_s``, read and write of a 64 MB copy) on one thread, best of seven."""
    env = {**os.environ, **dict.fromkeys(_ONE_THREAD, "1")}
    run = subprocess.run([sys.executable, "-c", _PEAKS_CHILD], capture_output=True, text=True, env=env, check=True)
    return json.loads(run.stdout)


def _macs(op: str, inputs: list[list[int]], outputs: list[list[int]]) -> int:
    """Multiply-adds of one node from its input and output shapes (0 for other operators).

    A profile lists a constant operand of ``MatMul`` or ``Gemm`` only sometimes, so their sums are
    taken from the first operand: ``(..., n, k)`` times anything gives outputs of ``k`` products each.
    """
    if op == "Conv" and len(inputs) > 1:
        w = inputs[1]  # (C_out, C_in / groups, kh, kw): each output element sums C_in / groups * kh * kw
        return int(np.prod(outputs[0], dtype=np.int64) * np.prod(w[1:], dtype=np.int64))
    if op in ("MatMul", "Gemm") and inputs:
        return int(np.prod(outputs[0], dtype=np.int64) * inputs[0][-1])
    return 0


def _shapes(args: dict, key: str) -> list[tuple[str, list[int]]]:
    """``(type, shape)`` of each tensor a profile event lists under ``key``."""
    return [next(iter(t.items())) for t in args.get(key, [])]


def graph_work(model: str | Path | bytes, feeds: dict[str, np.ndarray], repeat: int) -> dict:
    """The work and one-thread time of one ONNX graph on ``feeds``.

    The shapes come from a profiled session at onnxruntime's basic optimisation level (its nodes
    keep their own layouts); the time is the median of ``repeat`` runs after warm-up of a session
    as the runtime makes it (:func:`~litchi_torch.sessions.make_session`).

    Returns:
        ``macs`` (multiply-adds per run), ``bytes`` (written by its nodes per run, as typed),
        ``ms`` (median ms per run) and ``ops`` (the five operator types of most time in the
        profile, mean ms per run at the basic level).
    """
    from litchi_torch.evaluation.bench import median_ms
    from litchi_torch.sessions import make_session

    session = make_session(model, 1)
    ms = median_ms(lambda: session.run(None, feeds), repeat=repeat)
    with tempfile.TemporaryDirectory() as tmp:
        profiled = make_session(model, 1, basic=True, profile_prefix=str(Path(tmp) / "profile"))
        for _ in range(1 + _PROFILED_RUNS):
            profiled.run(None, feeds)
        events = json.loads(Path(profiled.end_profiling()).read_text())
    node_runs = [e for e in events if e.get("cat") == "Node" and e["name"].endswith("_kernel_time")]
    per_run = len(node_runs) // (1 + _PROFILED_RUNS)
    macs = written = 0
    per_op: dict[str, float] = defaultdict(float)
    for e in node_runs[-per_run * _PROFILED_RUNS :]:  # the warm-up run's nodes come first
        args = e["args"]
        outputs = _shapes(args, "output_type_shape")
        macs += _macs(args["op_name"], [s for _, s in _shapes(args, "input_type_shape")], [s for _, s in outputs])
        written += sum(_ITEM_BYTES.get(t, 4) * int(np.prod(s, dtype=np.int64)) for t, s in outputs)
        per_op[args["op_name"]] += e["dur"] / 1e3 / _PROFILED_RUNS
    ops = dict(sorted(per_op.items(), key=lambda kv: -kv[1])[:5])
    return {"macs": macs // _PROFILED_RUNS, "bytes": written // _PROFILED_RUNS, "ms": ms, "ops": ops}


def _floor_ms(peaks: dict[str, float], macs: float, nbytes: float) -> float:
    """The floor (ms) of ``macs`` multiply-adds and ``nbytes`` bytes moved at ``peaks``' rates."""
    return 1e3 * max(macs / peaks["mac_per_s"], nbytes / peaks["bytes_per_s"])


def _row(stage: str, work: str, ms: float, floor: float) -> dict:
    """One row of the budget: the stage, its work in words, its time and floor (ms) and their ratio."""
    return {"stage": stage, "work": work, "ms": round(ms, 2), "floor_ms": round(floor, 3), "gap": round(ms / floor, 1)}


def bench_budget(size: tuple[int, int], repeat: int, model: Path | None) -> dict:
    """Per stage of a stereo pair at ``size`` (the pipeline benchmark's rendered pair), on one
    thread: its work, its median time with the bundle (``repeat`` runs) and its floor on this
    machine.

    Returns:
        ``rows``: per stage ``stage``, ``work`` (words), ``ms``, ``floor_ms`` and ``gap`` (time /
        floor); ``operators``: per graph its five most costly operator types (ms); ``reference``:
        the rates the floors come from.

    Raises:
        InputError: no bundle, or an unsupported size.
    """
    from litchi_torch.evaluation.pipeline_bench import rendered_pair
    from litchi_torch.recognition.detector import DETECTOR_MODEL_FILE, detector_input
    from litchi_torch.runtime.pipeline import StereoLocator

    if model is None:
        raise InputError("the budget needs a bundle: pass --model BUNDLE (e.g. litchi_torch/models/default)")
    if size not in ((640, 480), (1280, 960)):
        raise InputError("the budget renders the paper's rig: --size 640x480 or 1280x960")
    peaks = machine_peaks()
    rows, ops = [], {}
    with tempfile.TemporaryDirectory() as tmp:
        left, right, calib, _ = rendered_pair(Path(tmp), size, None)
        locator = StereoLocator.from_bundle(model, calib, threads=1, fusion="or")
        for _ in range(3):
            locator.locate(left, right)
        runs = [locator.locate(left, right).timing_ms for _ in range(repeat)]
    ms = {k: statistics.median(r[k] for r in runs) for k in runs[0]}
    rec = locator.recognizer
    # The pair is rectified to the working views, which the graphs and the matcher read.
    view = locator.rectify(left, right)[0]
    work, _ = rec.working_image(view)
    x = np.ascontiguousarray(work.transpose(2, 0, 1)[None], np.float32) / np.float32(255)
    graphs = {"graph (features, classifiers, fusion)": (Path(model) / "model.onnx", x)}
    if (Path(model) / DETECTOR_MODEL_FILE).is_file():
        graphs["detector graph"] = (
            Path(model) / DETECTOR_MODEL_FILE,
            detector_input(view, rec.cfg.recognition.detector.max_side_px)[0],
        )
    # Rectification reads each raw view and its two float32 maps and writes the view: 3 + 8 + 3 bytes a pixel.
    raw_px, view_px = size[0] * size[1], view.shape[0] * view.shape[1]
    rows.append(
        _row("rectify (2 views)", f"{2 * raw_px / 1e6:.2f} Mpx", ms["rectify"], _floor_ms(peaks, 0, 2 * raw_px * 14))
    )
    for name, (path, feeds) in graphs.items():
        g = graph_work(path, {"rgb": feeds}, repeat)
        shape = "x".join(map(str, feeds.shape[2:][::-1]))
        text = f"{shape}: {g['macs'] / 1e6:,.0f} M multiply-adds, {g['bytes'] / 1e6:,.0f} MB written"
        rows.append(_row(name, text, g["ms"], _floor_ms(peaks, g["macs"], g["bytes"])))
        ops[name] = {k: round(v, 2) for k, v in g["ops"].items()}
    # Post-processing reads each classifier's map once; matching reads both views' channels once.
    n_maps = len(rec.classifiers)
    maps_bytes = n_maps * work.shape[0] * work.shape[1] * 4
    maps_text = f"{n_maps} maps of {work.shape[1]}x{work.shape[0]}"
    rows.append(_row("post-processing, OR", maps_text, ms["postprocess"], _floor_ms(peaks, 0, maps_bytes)))
    channels = f"2 channels of {view.shape[1]}x{view.shape[0]}"
    rows.append(_row("NCC matching", channels, ms["match"], _floor_ms(peaks, 0, 2 * view_px * 4)))
    return {
        "stage": "budget",
        "size": f"{size[0]}x{size[1]}",
        "rows": rows,
        "reference": f"floors on this machine, one thread: {peaks['mac_per_s'] / 1e9:.1f} G multiply-adds/s (1024x1024 "
        f"float32 matrix product), {peaks['bytes_per_s'] / 1e9:.1f} GB/s (64 MB copy); floor = the larger of the "
        "work at each rate; gap = time / floor",
        "operators": ops,
    }
