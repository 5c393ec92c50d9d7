"""onnxruntime sessions with explicit threading (torch-free)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import onnxruntime as ort

from litchi_torch.errors import BundleError, InputError

__all__ = ["MAX_THREADS", "make_session"]

#: The most intra-op threads a session takes (the command line allows at most the machine's cores).
MAX_THREADS = 256


def make_session(
    model: str | Path | bytes,
    threads: int = 1,
    inputs: Sequence[str] | None = None,
    outputs: Sequence[str] | None = None,
    basic: bool = False,
    profile_prefix: str | None = None,
) -> ort.InferenceSession:
    """A CPU session with ``threads`` intra-op threads (1 stands for the embedded target).

    Spinning is turned off: on a small shared CPU a spinning pool steals time from the other stage.

    Args:
        model: the ONNX file, or its bytes.
        threads: intra-op threads.
        inputs, outputs: the names the caller will feed and fetch; a graph without them is refused
            here rather than at its first run.
        basic: onnxruntime's basic graph optimisations only (each node keeps its own layout, as a
            profile that reads the nodes' shapes needs), instead of all of them.
        profile_prefix: profile every run into a JSON file starting with this path
            (``session.end_profiling()`` closes it and returns its name).

    Raises:
        InputError: ``threads`` is not a whole number from 1 to :data:`MAX_THREADS` (a huge count
            allocates a pool per thread before the first run).
        BundleError: the file is not an ONNX graph onnxruntime can load (damaged, truncated, another
            format), or it lacks the named inputs or outputs (another graph put in its place).
    """
    if isinstance(threads, bool) or not isinstance(threads, int) or not 1 <= threads <= MAX_THREADS:
        raise InputError(f"threads must be a whole number from 1 to {MAX_THREADS}, got {threads!r}")
    so = ort.SessionOptions()
    so.intra_op_num_threads = threads
    so.inter_op_num_threads = 1
    so.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    level = ort.GraphOptimizationLevel
    so.graph_optimization_level = level.ORT_ENABLE_BASIC if basic else level.ORT_ENABLE_ALL
    if profile_prefix is not None:
        so.enable_profiling, so.profile_file_prefix = True, profile_prefix
    so.add_session_config_entry("session.intra_op.allow_spinning", "0")
    so.log_severity_level = 3
    source = model if isinstance(model, bytes) else str(model)
    name = "the ONNX graph" if isinstance(model, bytes) else str(model)
    try:
        session = ort.InferenceSession(source, sess_options=so, providers=["CPUExecutionProvider"])
    except Exception as exc:  # onnxruntime's errors derive from Exception only (InvalidProtobuf, Fail, ...)
        why = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise BundleError(
            f"{name}: onnxruntime cannot load it as an ONNX graph ({why[:160]}); re-export or retrain the bundle"
        ) from None
    for kind, wanted, have in (("inputs", inputs, session.get_inputs()), ("outputs", outputs, session.get_outputs())):
        names = [n.name for n in have]
        if wanted is not None and not set(wanted) <= set(names):
            raise BundleError(
                f"{name} has {kind} {names}, not {list(wanted)}: it is another graph; re-export or retrain the bundle"
            )
    return session
