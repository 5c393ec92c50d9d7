"""Batch work on Ray Data (the optional ``ray`` extra): the same tasks as
:func:`~litchi_torch.runtime.batch.ordered_map`, over the actors of a Ray cluster.

Each actor builds the task once (its own onnxruntime sessions) and runs it on batches of items;
results come back in the order of the items. Items and records travel as JSON text, so that
Arrow never has to guess a schema for nested records. The actors read the images and write the
overlays by path: on a cluster, those folders must be on a file system that every node sees.
"""

from __future__ import annotations

import json
import logging
from collections.abc import Callable, Iterator, Sequence
from typing import Any

from litchi_torch import errors
from litchi_torch.errors import InputError, LitchiError
from litchi_torch.io import json_default

__all__ = ["ray_map"]


class _Actor:
    """A Ray Data callable class: ``make_task()`` once, then ``task(item)`` for each row of a batch.
    A user mistake in a task comes back as a record ``{"litchi_error": class name, "message": text}``:
    Ray would wrap the exception in its own, with the remote traceback."""

    def __init__(self, make_task: Callable[[], Callable[[Any], dict]]) -> None:
        self.task = make_task()

    def __call__(self, batch: dict[str, Any]) -> dict[str, list]:
        # An item comes back as a tuple of strings: the tasks take paths as strings too.
        records = [json.dumps(self._run(tuple(json.loads(text))), default=json_default) for text in batch["item"]]
        return {"index": list(batch["index"]), "record": records}

    def _run(self, item: tuple) -> dict:
        try:
            return self.task(item)
        except LitchiError as err:
            return {_ERROR: type(err).__name__, "message": str(err)}


#: The key of a record that carries a task's error instead of a result.
_ERROR = "litchi_error"


def _raise(record: dict) -> None:
    """Raise the error a record carries, as the class the task raised (any other as a LitchiError)."""
    kind = getattr(errors, record[_ERROR], None)
    if not (isinstance(kind, type) and issubclass(kind, LitchiError)):
        kind = LitchiError
    raise kind(record["message"])


def _start(address: str, workers: int, progress: bool) -> None:
    """Join (or start, for ``local``) the Ray cluster at ``address``, quietly."""
    try:
        import ray
        import ray.data
    except ImportError:
        raise InputError("--ray needs Ray Data: pip install 'litchi_torch[ray]'") from None
    if not ray.is_initialized():
        where = {"num_cpus": workers} if address == "local" else {"address": address}
        try:
            ray.init(**where, include_dashboard=False, logging_level=logging.WARNING, log_to_driver=False)
        except ConnectionError as err:
            raise InputError(f"--ray {address}: cannot reach the Ray cluster ({err})") from None
    logging.getLogger("ray.data").setLevel(logging.ERROR)  # its plan, state lines and notices
    context = ray.data.DataContext.get_current()
    context.enable_progress_bars = progress
    context.execution_options.preserve_order = True


def ray_map(
    make_task: Callable[[], Callable[[Any], dict]],
    items: Sequence[tuple],
    address: str = "local",
    workers: int = 1,
    *,
    batch_size: int = 8,
    progress: bool = True,
) -> Iterator[dict]:
    """``task(item)`` for each item on Ray Data, in the order of ``items``; as
    :func:`~litchi_torch.runtime.batch.ordered_map`, with ``workers`` actors.

    Args:
        make_task: builds the task in each actor (picklable: a ``functools.partial`` of a
            module-level function); built here first, so that a mistake in the options is one
            clear error before Ray starts.
        items: tuples of paths and names (JSON-serialisable).
        address: ``local`` (start Ray on this machine), ``auto`` or ``ray://HOST:PORT``.
        workers: the number of actors (each takes one CPU).
        batch_size: items per call of an actor.

    Raises:
        InputError: Ray is not installed or the cluster cannot be reached; any
            :class:`LitchiError` a task raised, as it raised it.
    """
    make_task()
    _start(address, workers, progress)
    import ray.data

    rows = [{"index": i, "item": json.dumps(item, default=json_default)} for i, item in enumerate(items)]
    dataset = ray.data.from_items(rows).map_batches(
        _Actor,
        fn_constructor_args=(make_task,),
        batch_size=batch_size,
        batch_format="default",
        compute=ray.data.ActorPoolStrategy(size=workers),
        num_cpus=1,
    )
    for index, row in enumerate(dataset.iter_rows()):
        if row["index"] != index:  # preserve_order is set: anything else is a fault of ours
            raise RuntimeError(f"Ray returned item {row['index']} where {index} was due")
        record = json.loads(row["record"])
        if _ERROR in record:
            _raise(record)
        yield record
