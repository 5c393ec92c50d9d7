"""The model bundle: a folder with the ONNX graph, the fitted torch state and a manifest (torch-free).

Layout::

    BUNDLE/
      manifest.json   format, version, config, feature names, window, stride, classifiers, fusion,
                      thresholds, graph inputs/outputs, training data summary, package versions,
                      and the SHA-256 of model.onnx and state.pt ("files")
      model.onnx      RGB (1, 3, H, W) in [0, 1] -> "probs" (1, 4, h, w) (bayes, knn, bp, svm)
                      and "fused" (1, 1, h, w) (the learned fusion)
      state.pt        the torch state (extractor buffers, classifiers, fusion) for research and
                      fine-tuning; the runtime never reads it
      training_report.json  the training report (the manifest's ``training``) as a file of its own
      judge.json      optional: the learned judge of candidate circles (`litchi fit-judge`), with
                      judge.onnx and centres.onnx for a CNN judge (:mod:`~litchi_torch.recognition.judge.files`)

The runtime refuses a bundle whose manifest does not fit this version of the code, and a graph
or state that is not the one its manifest was written with (a file copied from another bundle).
"""

from __future__ import annotations

import platform
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path
from typing import Any

from litchi_torch.config import Config, config_from_dict, config_to_dict, upgrade_config_dict
from litchi_torch.errors import BundleError, ConfigError, DataError
from litchi_torch.io import read_json, write_json
from litchi_torch.numeric import file_sha256
from litchi_torch.outputs import OutputKind

__all__ = [
    "BUNDLE_FORMAT",
    "BUNDLE_KIND",
    "DEFAULT_BUNDLE",
    "BUNDLE_VERSION",
    "CLASSIFIER_ORDER",
    "Manifest",
    "check_file",
    "is_bundle",
    "read_manifest",
    "write_manifest",
    "package_versions",
]

BUNDLE_FORMAT = "litchi_torch.bundle"
BUNDLE_VERSION = 1
#: Channel order of the graph's "probs" output.
CLASSIFIER_ORDER = ("bayes", "knn", "bp", "svm")
MANIFEST = "manifest.json"
GRAPH = "model.onnx"
STATE = "state.pt"
REPORT = "training_report.json"
#: The bundle shipped inside the package (``docs/model_card.md``; rebuilt by
#: ``train/default_model.py``): what the commands and :class:`~litchi_torch.runtime.Recognizer`
#: use when no bundle is named.
DEFAULT_BUNDLE = Path(__file__).resolve().parent.parent / "models" / "default"
#: The files whose digests the manifest records.
DIGESTED = (GRAPH, STATE)


def is_bundle(folder: Path) -> bool:
    """Whether ``folder`` holds a model bundle (its manifest), which a new one may replace."""
    return (folder / MANIFEST).is_file()


BUNDLE_KIND = OutputKind("a model bundle", is_bundle, folder=True)


def package_versions() -> dict[str, str]:
    """Versions of the packages that shaped a bundle (absent ones are left out)."""
    out = {"python": platform.python_version()}
    for name in ("litchi_torch", "torch", "kornia", "onnx", "onnxruntime", "opencv-python-headless", "numpy"):
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            pass
    return out


@dataclass
class Manifest:
    """What a bundle holds. ``config`` is the full configuration it was trained with."""

    config: Config
    feature_names: list[str]
    classifiers: list[str] = field(default_factory=lambda: list(CLASSIFIER_ORDER))
    training: dict[str, Any] = field(default_factory=dict)
    versions: dict[str, str] = field(default_factory=package_versions)
    #: file name -> SHA-256 of :data:`DIGESTED`, as :func:`write_manifest` found them.
    files: dict[str, str] = field(default_factory=dict)

    @property
    def window(self) -> int:
        return self.config.features.window

    @property
    def stride(self) -> int:
        return self.config.features.stride

    def to_dict(self) -> dict[str, Any]:
        return {
            "format": BUNDLE_FORMAT,
            "version": BUNDLE_VERSION,
            "feature_names": list(self.feature_names),
            "window": self.window,
            "stride": self.stride,
            "classifiers": list(self.classifiers),
            "fusion": self.config.classifiers.fusion,
            "probability_threshold": self.config.classifiers.probability_threshold,
            "graph": {"file": GRAPH, "input": "rgb", "outputs": ["probs", "fused"]},
            "config": config_to_dict(self.config),
            "training": self.training,
            "versions": self.versions,
            "files": self.files,
        }


def write_manifest(bundle: str | Path, manifest: Manifest) -> None:
    """Write ``BUNDLE/manifest.json`` atomically, with the digests of the bundle's graph and state
    as they are now (write them first)."""
    bundle = Path(bundle)
    manifest.files = {name: file_sha256(bundle / name) for name in DIGESTED if (bundle / name).is_file()}
    write_json(bundle / MANIFEST, manifest.to_dict())


def check_file(bundle: str | Path, manifest: Manifest, name: str) -> Path:
    """``BUNDLE/name``, once it is sure to be the file the manifest was written with.

    Raises:
        BundleError: the file is missing, or its SHA-256 is not the manifest's (a file of another
            bundle, or a damaged one).
    """
    path = Path(bundle) / name
    if not path.is_file():
        raise BundleError(f"{bundle}: {name} is missing; restore it or retrain the bundle")
    if file_sha256(path) != manifest.files.get(name):
        raise BundleError(
            f"{path} is not the file this bundle's manifest was written with (its SHA-256 differs: "
            f"copied from another bundle, or damaged); restore it or run `litchi export --model {bundle}`"
        )
    return path


def _field(data: dict, key: str, kind: type, path: Path) -> Any:
    """A manifest's list or mapping ``key`` (empty when absent).

    Raises:
        BundleError: it is there and is not a ``kind``.
    """
    value = data.get(key)
    if value is None:
        return kind()
    if not isinstance(value, kind):
        raise BundleError(f"{path}: '{key}' must be a {'list' if kind is list else 'mapping'}, got {value!r}")
    return kind(value)


def read_manifest(
    bundle: str | Path, feature_names: tuple[str, ...] | list[str] | None = None, check_graph: bool = True
) -> Manifest:
    """Read and check a bundle's manifest.

    Args:
        bundle: the bundle folder.
        feature_names: the feature order this code computes; a bundle with another one is refused.
        check_graph: whether ``model.onnx`` must be the graph the manifest records (``litchi
            export``, which writes a new one, reads without).

    Raises:
        BundleError: the folder or a file is missing, the manifest is of another format or version,
            its configuration does not validate, its features differ from ``feature_names``, its
            classifiers are not :data:`CLASSIFIER_ORDER`, it records no digests, or the graph is
            not the one it records (:func:`check_file`).
    """
    bundle = Path(bundle)
    path = bundle / MANIFEST
    if bundle.is_file():
        raise BundleError(f"{bundle} is a file; a model bundle is the folder that `litchi train --out` writes")
    if not bundle.is_dir():
        raise BundleError(f"model bundle not found: {bundle} (train one with `litchi train ... --out {bundle}`)")
    if not path.is_file():
        raise BundleError(f"{bundle} is not a model bundle: {MANIFEST} is missing")
    try:
        data = read_json(path)
    except DataError as exc:  # with file:line
        raise BundleError(str(exc)) from None
    if not isinstance(data, dict) or data.get("format") != BUNDLE_FORMAT:
        raise BundleError(
            f"{path}: not a litchi_torch bundle manifest "
            f"(format is {data.get('format') if isinstance(data, dict) else None!r})"
        )
    if data.get("version") != BUNDLE_VERSION:
        raise BundleError(
            f"{path}: bundle version {data.get('version')} but this litchi_torch reads version {BUNDLE_VERSION}; "
            "retrain it"
        )
    try:
        # Bundles written before the configuration's sub-sections store the older layout.
        cfg = config_from_dict(upgrade_config_dict(data.get("config")), where=f"{path} (config)")
    except ConfigError as exc:
        raise BundleError(f"{exc}; the bundle was made by another litchi_torch version, retrain it") from None
    names = _field(data, "feature_names", list, path)
    if feature_names is not None and names != list(feature_names):
        raise BundleError(
            f"{path}: the bundle's features {names} differ from this code's {list(feature_names)}; retrain it"
        )
    listed = data.get("classifiers", list(CLASSIFIER_ORDER))
    if listed != list(CLASSIFIER_ORDER):
        # The graph's maps come in this order: another list would put one classifier's name on another's map.
        raise BundleError(
            f"{path}: 'classifiers' must be {list(CLASSIFIER_ORDER)}, in this order (the graph's maps are), "
            f"got {listed!r}; restore the manifest or retrain the bundle"
        )
    files = data.get("files")
    if not (isinstance(files, dict) and all(isinstance(v, str) for v in files.values())):
        files = {}
    manifest = Manifest(
        config=cfg,
        feature_names=names,
        classifiers=list(CLASSIFIER_ORDER),
        training=_field(data, "training", dict, path),
        versions=_field(data, "versions", dict, path),
        files=files,
    )
    if check_graph:
        if not (bundle / GRAPH).is_file():
            raise BundleError(f"{bundle}: {GRAPH} is missing; run `litchi export --model {bundle}`")
        if GRAPH not in files:
            raise BundleError(
                f"{path} records no digest of {GRAPH} (a bundle of an earlier litchi_torch); "
                f"run `litchi export --model {bundle}` to record it"
            )
        check_file(bundle, manifest, GRAPH)
    return manifest
