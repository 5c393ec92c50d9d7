"""Thread counts are bounded before any work: on the command line by the machine's cores, in the
Python API by ``MAX_THREADS`` (a huge count would allocate a thread pool for each)."""

from __future__ import annotations

import os

import pytest

from litchi_torch.cli import main
from litchi_torch.errors import InputError
from litchi_torch.sessions import MAX_THREADS, make_session


@pytest.mark.parametrize(
    "argv",
    [
        ["detect", "img.png", "--model", "bundle"],
        ["eval", "--model", "bundle", "--data", "synthetic:x"],
        ["bench", "pipeline"],
        ["fit-detector", "--model", "bundle", "--data", "x"],
    ],
)
@pytest.mark.parametrize("threads", ["0", "100000", "two"])
def test_commands_refuse_a_thread_count_in_one_line(argv, threads, capsys) -> None:
    assert main([*argv, "--threads", threads]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "--threads" in err
    assert f"from 1 to {os.cpu_count()}" in err or "whole number" in err


@pytest.mark.parametrize("threads", [0, MAX_THREADS + 1, 1.5, True])
def test_sessions_refuse_a_thread_count(toy_detector, threads) -> None:
    with pytest.raises(InputError, match="threads"):
        make_session(toy_detector, threads=threads)
    assert make_session(toy_detector, threads=1) is not None
