"""The ``litchi`` command. Each sub-command lives in ``litchi_torch/commands/<name>.py``.

A command module defines ``add_arguments(parser)`` and ``run(args) -> int``; its one-line help is in
:data:`COMMANDS`, so that listing the commands imports none of them.
Only the chosen command's module is imported, so the torch-free commands (``detect`` and ``locate``
on an exported bundle) start without torch. A user mistake (:class:`~litchi_torch.errors.LitchiError`)
is printed as one line and exits with code 2.
"""

from __future__ import annotations

import argparse
import importlib
import importlib.metadata
import signal
import sys
import threading
import warnings
from collections.abc import Callable

from litchi_torch.errors import LitchiError, LitchiWarning

# name -> one-line help. The order is the order of the pipeline.
COMMANDS: dict[str, str] = {
    "demo": "the packaged model on stereo pairs it renders itself: Table 1, Table 2, depth, time (no data needed)",
    "synth": "render synthetic stereo orchard scenes and calibration boards with exact truth",
    "composite": "paste cut-out fruit onto on-tree photographs: new annotated training images",
    "train": "build patches, fit the four classifiers and the fusion, write a model bundle",
    "fit-judge": "fit the bundle's learned judge of candidate circles on images with per-fruit truth",
    "fit-detector": "fit the bundle's fruit detector on a pretrained backbone, on images with per-fruit truth",
    "export": "export a model bundle's graph to ONNX for the torch-free runtime",
    "detect": "recognise fruit and clusters in images",
    "calibrate": "calibrate a stereo rig from chessboard pairs",
    "locate": "the whole pipeline on a stereo pair: clusters with 3-D positions in mm",
    "eval": "the paper's Table 1 (recognition) and Table 2 (matching) on a dataset",
    "bench": "time the pipeline's stages in torch and onnxruntime",
}
#: Commands under the names of earlier versions (old: new), refused with the current name.
RENAMED_COMMANDS = {"fit-scorer": "fit-judge"}


class _Terminated(KeyboardInterrupt):
    """SIGTERM (``kill``, ``timeout``, a service manager), raised like Ctrl-C so that the same
    clean-up runs: temporary files go and earlier outputs stay."""


def _terminate(signum: int, frame: object) -> None:
    raise _Terminated


class _Parser(argparse.ArgumentParser):
    """An argument parser whose usage errors are one line, like every other user mistake."""

    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def version_line() -> str:
    """``litchi_torch X.Y.Z``: the installed distribution's version, else (a source tree on the path,
    not installed) the package's ``__version__``."""
    try:
        version = importlib.metadata.version("litchi_torch")
    except importlib.metadata.PackageNotFoundError:
        from litchi_torch import __version__ as version
    return f"litchi_torch {version}"


def _top_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="litchi",
        description="Recognition and stereo matching of clustered litchi fruit.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="commands:\n" + "\n".join(f"  {k:<12} {v}" for k, v in COMMANDS.items()),
    )
    parser.add_argument("command", choices=list(COMMANDS), metavar="COMMAND", help="one of the commands below")
    parser.add_argument("--version", action="version", version=version_line())
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    top = _top_parser()
    if not argv or argv[0] in ("-h", "--help"):
        top.print_help()
        return 0 if argv else 2
    if argv[0] == "--version":
        print(version_line())
        return 0
    name = argv[0]
    if name in RENAMED_COMMANDS:
        new = RENAMED_COMMANDS[name]
        print(f"litchi: error: '{name}' is now called '{new}' (see litchi {new} --help)", file=sys.stderr)
        return 2
    if name not in COMMANDS:
        top.error(f"unknown command '{name}' (choose from {', '.join(COMMANDS)})")
    module = importlib.import_module(f"litchi_torch.commands.{name.replace('-', '_')}")
    parser = _Parser(prog=f"litchi {name}", description=COMMANDS[name])
    module.add_arguments(parser)
    try:
        args = parser.parse_args(argv[1:])
    except SystemExit as exc:  # --help (0) or a usage error (2), already printed
        return int(exc.code or 0)
    main_thread = threading.current_thread() is threading.main_thread()  # signals go to the main thread only
    previous = signal.signal(signal.SIGTERM, _terminate) if main_thread else None
    with warnings.catch_warnings():  # restores the hook after the command
        warnings.showwarning = _one_line_warnings(name, warnings.showwarning)
        try:
            return int(module.run(args) or 0)
        except LitchiError as exc:
            print(f"litchi {name}: error: {exc}", file=sys.stderr)
            return 2
        except _Terminated:
            print(f"litchi {name}: terminated", file=sys.stderr)
            return 143
        except KeyboardInterrupt:
            print(f"litchi {name}: interrupted", file=sys.stderr)
            return 130
        finally:
            if main_thread:
                signal.signal(signal.SIGTERM, previous)


def _one_line_warnings(name: str, show: Callable[..., None]) -> Callable[..., None]:
    """The warnings hook of a command: a warning about the user's data (:class:`LitchiWarning`) in
    one line like the errors, without the source line Python adds; any other as ``show`` does."""

    def hook(message, category, filename, lineno, file=None, line=None) -> None:  # noqa: ANN001
        if issubclass(category, LitchiWarning):
            print(f"litchi {name}: warning: {message}", file=sys.stderr if file is None else file)
        else:
            show(message, category, filename, lineno, file, line)

    return hook


if __name__ == "__main__":
    sys.exit(main())
