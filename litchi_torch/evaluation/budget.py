"""``litchi bench budget``: per stage of a stereo pair, the work it must do, the time it takes and a
floor under that time on this machine (a roofline: the work at the core's measured peak rate).

The work of an ONNX graph is read from onnxruntime's own profile of one run: the multiply-adds of
its convolutions and matrix products (from each node's weight and output shapes) and the bytes of
every tensor its nodes write. The floors come from a fresh process with one BLAS thread: a dense
float32 matrix product gives the multiply-add rate, a large array copy the memory bandwidth. A
stage's floor is the larger of its work at each rate; what is not a graph (rectification, the
masks and circles, NCC) is given the floor of one pass over what it must read and write.
"""

from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from collections import defaultdict
from pathlib import Path

import numpy as np

from litchi_torch.errors import InputError

__all__ = ["bench_budget", "graph_work", "machine_peaks"]

# One thread of BLAS and a single-threaded copy, in a fresh process so that the parent's thread
# pools cannot change them: the rates a one-core robot computer could reach at best.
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


def machine_peaks() -> dict[str, float]:
    """This machine's float32 multiply-add rate (``mac_per_s``, a 1024x1024 matrix product) and
    memory bandwidth (``bytes_per_s``, read and write of a 64 MB copy) on one thread, best of seven."""
    env = {**os.environ, **dict.fromkeys(_ONE_THREAD, "1")}
    run = subprocess.run([sys.executable, "-c", _PEAKS_CHILD], capture_output=True, text=True, env=env, check=True)
    return json.loads(run.stdout)


def _macs(op: str, inputs: list[list[int]], outputs: list[list[int]]) -> int:
    """Multiply-adds of one node from its input and output shapes (0 for other operators)."""
    if op in ("Conv", "FusedConv") and len(inputs) > 1:
        w = inputs[1]  # (C_out, C_in / groups, kh, kw): each output element sums C_in / groups * kh * kw
        return int(np.prod(outputs[0], dtype=np.int64) * np.prod(w[1:], dtype=np.int64))
    if op in ("MatMul", "FusedMatMul") and inputs:
        # (..., n, k) @ (k, m): each output element sums k products (a constant operand is not listed)
        return int(np.prod(outputs[0], dtype=np.int64) * inputs[0][-1])
    return 0


def _shapes(args: dict, key: str) -> list[list[int]]:
    return [next(iter(t.values())) for t in args.get(key, [])]


def graph_work(model: str | Path | bytes, feeds: dict[str, np.ndarray], threads: int, repeat: int) -> dict:
    """The work and time of one ONNX graph on ``feeds``.

    The shapes come from a profiled session at onnxruntime's basic optimisation level (its nodes
    keep their own layouts); the time is the median of ``repeat`` runs after warm-up of a session
    as the runtime makes it (:func:`~litchi_torch.sessions.make_session`, ``threads`` threads).

    Returns:
        ``macs`` (multiply-adds), ``bytes`` (written by its nodes, float32 or as typed), ``ms`` and
        ``ops`` (the five operator types of most time in the profile, ms per run).
    """
    import onnxruntime as ort

    from litchi_torch.sessions import make_session

    session = make_session(model, threads)
    for _ in range(3):
        session.run(None, feeds)
    times = []
    for _ in range(repeat):
        start = time.perf_counter()
        session.run(None, feeds)
        times.append((time.perf_counter() - start) * 1e3)
    with tempfile.TemporaryDirectory() as tmp:
        so = ort.SessionOptions()
        so.intra_op_num_threads, so.inter_op_num_threads = threads, 1
        so.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_BASIC
        so.enable_profiling, so.profile_file_prefix = True, str(Path(tmp) / "profile")
        source = model if isinstance(model, bytes) else str(model)
        profiled = ort.InferenceSession(source, sess_options=so, providers=["CPUExecutionProvider"])
        profiled.run(None, feeds)
        events = json.loads(Path(profiled.end_profiling()).read_text())
    macs = written = 0
    per_op: dict[str, float] = defaultdict(float)
    for e in events:
        if e.get("cat") != "Node" or not e["name"].endswith("_kernel_time"):
            continue
        args = e["args"]
        outputs = _shapes(args, "output_type_shape")
        macs += _macs(args["op_name"], _shapes(args, "input_type_shape"), outputs)
        written += 4 * sum(int(np.prod(s, dtype=np.int64)) for s in outputs)
        per_op[args["op_name"]] += e["dur"] / 1e3
    ops = dict(sorted(per_op.items(), key=lambda kv: -kv[1])[:5])
    return {"macs": macs, "bytes": written, "ms": statistics.median(times), "ops": ops}


def _floor_ms(peaks: dict[str, float], macs: float, nbytes: float) -> float:
    return 1e3 * max(macs / peaks["mac_per_s"], nbytes / peaks["bytes_per_s"])


def _row(stage: str, work: str, ms: float, floor: float) -> dict:
    return {"stage": stage, "work": work, "ms": round(ms, 2), "floor_ms": round(floor, 3), "gap": round(ms / floor, 1)}


def bench_budget(size: tuple[int, int], threads: int, repeat: int, model: Path | None) -> dict:
    """Per stage of a stereo pair at ``size`` (the pipeline benchmark's rendered pair): its work, its
    median time with the bundle (``threads`` threads, ``repeat`` runs) and its floor on this
    machine; the graphs' five most costly operator types.

    Raises:
        InputError: no bundle, or an unsupported size.
    """
    from litchi_torch.evaluation.bench import torch_threads
    from litchi_torch.evaluation.pipeline_bench import _pair
    from litchi_torch.recognition.detector import DETECTOR_MODEL_FILE, detector_input
    from litchi_torch.runtime.pipeline import StereoLocator

    if model is None:
        raise InputError("the budget needs a bundle: pass --model BUNDLE (e.g. litchi_torch/models/default)")
    if size not in ((640, 480), (1280, 960)):
        raise InputError("the budget renders the paper's rig: --size 640x480 or 1280x960")
    peaks = machine_peaks()
    rows, ops = [], {}
    with tempfile.TemporaryDirectory() as tmp, torch_threads(threads):
        left, right, calib, _ = _pair(Path(tmp), size, None)
        locator = StereoLocator.from_bundle(model, calib, threads=threads, fusion="or")
        for _ in range(3):
            locator.locate(left, right)
        runs = [locator.locate(left, right).timing_ms for _ in range(repeat)]
        ms = {k: statistics.median(r[k] for r in runs) for k in runs[0]}
        rec = locator.recognizer
        work, _ = rec.working_image(locator.rectify(left, right)[0])
        wh, px = work.shape[:2], size[0] * size[1]
        x = np.ascontiguousarray(work.transpose(2, 0, 1)[None], np.float32) / np.float32(255)
        graphs = {"graph (features, classifiers, fusion)": (Path(model) / "model.onnx", x)}
        if (Path(model) / DETECTOR_MODEL_FILE).is_file():
            dx, _ = detector_input(left, rec.cfg.recognition.detector.max_side_px)
            graphs["detector graph"] = (Path(model) / DETECTOR_MODEL_FILE, dx)
    # Rectification reads each view and its two float32 maps and writes the view: 3 + 8 + 3 bytes a pixel.
    rows.append(_row("rectify (2 views)", f"{2 * px / 1e6:.2f} Mpx", ms["rectify"], _floor_ms(peaks, 0, 2 * px * 14)))
    for name, (path, feeds) in graphs.items():
        g = graph_work(path, {"rgb": feeds}, threads, repeat)
        shape = "x".join(map(str, feeds.shape[2:][::-1]))
        work_text = f"{shape}: {g['macs'] / 1e6:.0f} M multiply-adds, {g['bytes'] / 2**20:.0f} MB written"
        rows.append(_row(name, work_text, g["ms"], _floor_ms(peaks, g["macs"], g["bytes"])))
        ops[name] = {k: round(v, 2) for k, v in g["ops"].items()}
    # Post-processing reads each classifier's map once; matching reads both views' channels once.
    n_maps = len(rec.classifiers)
    maps_bytes = n_maps * wh[0] * wh[1] * 4
    rows.append(
        _row(
            "post-processing, OR",
            f"{n_maps} maps of {wh[1]}x{wh[0]}",
            ms["postprocess"],
            _floor_ms(peaks, 0, maps_bytes),
        )
    )
    rows.append(
        _row("NCC matching", f"2 channels of {size[0]}x{size[1]}", ms["match"], _floor_ms(peaks, 0, 2 * px * 4))
    )
    return {
        "stage": "budget",
        "size": f"{size[0]}x{size[1]}",
        "rows": rows,
        "reference": f"floors on this machine, one thread: {peaks['mac_per_s'] / 1e9:.1f} G multiply-adds/s (1024x1024 "
        f"float32 matrix product), {peaks['bytes_per_s'] / 1e9:.1f} GB/s (64 MB copy); floor = the larger of the "
        "work at each rate; gap = time / floor",
        "operators": ops,
    }
