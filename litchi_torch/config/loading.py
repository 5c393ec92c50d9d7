"""Loading and validating configurations: a YAML file or nested dicts over the packaged defaults.

Unknown keys, wrong types and out-of-range values are refused with a
:class:`~litchi_torch.errors.ConfigError` that names the key and where it came from; a key of an
older layout (:data:`~litchi_torch.config.migration.RENAMED_KEYS`) is named with its new path.
"""

from __future__ import annotations

import dataclasses
import typing
from pathlib import Path
from typing import Any

import yaml

from litchi_torch.config.migration import RENAMED_KEYS
from litchi_torch.config.schema import _DEFAULTS_WHERE, Config, _check_value, _join
from litchi_torch.errors import ConfigError

__all__ = ["config_from_dict", "config_to_dict", "load_config", "with_overrides"]


def _unknown_key(key: str, known: list[str], where: str) -> ConfigError:
    """The error for an unknown key: its new path if it was renamed, else the known keys there."""
    if key in RENAMED_KEYS:
        new = RENAMED_KEYS[key]
        now = f"it is now '{new}'" if new else "it was removed (nothing read it); delete it"
        return ConfigError(f"{where}: '{key}' is a key of an older layout: {now}")
    return ConfigError(f"{where}: unknown key '{key}'; known keys here: {', '.join(known)}")


def _build(cls: type, data: Any, prefix: str, where: str) -> Any:
    if not isinstance(data, dict):
        raise ConfigError(f"{where}: '{prefix or 'top level'}' must be a mapping, got {type(data).__name__}")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - set(fields))
    if unknown:
        raise _unknown_key(_join(prefix, unknown[0]), sorted(fields), where)
    kwargs: dict[str, Any] = {}
    for name, value in data.items():
        key = _join(prefix, name)
        tp = hints[name]
        if dataclasses.is_dataclass(tp):
            kwargs[name] = _build(tp, value, key, where)
        else:
            meta = fields[name].metadata
            kwargs[name] = _check_value(value, tp, key, meta.get("lo"), meta.get("hi"), where)
    try:
        return cls(**kwargs)
    except ConfigError as exc:
        raise ConfigError(f"{where}: {exc}") from None


def config_from_dict(data: dict[str, Any] | None, where: str = "<dict>") -> Config:
    """Build a validated :class:`Config` from a nested mapping (missing keys take the defaults)."""
    return _build(Config, data or {}, "", where)


def config_to_dict(cfg: Config) -> dict[str, Any]:
    """The configuration as plain nested dicts (for manifests and YAML)."""
    return dataclasses.asdict(cfg)


def with_overrides(cfg: Config, overrides: dict[str, Any], where: str = "overrides") -> Config:
    """``cfg`` with some values replaced, given as nested ``{section: {key: value}}`` (sub-sections
    nest further, ``{"recognition": {"judge": {"enabled": False}}}``) and validated as a file's
    values are (a bundle's configuration with command-line ``--set`` values)."""
    return config_from_dict(_merge(config_to_dict(cfg), overrides), where)


def load_config(path: str | Path | None = None, overrides: dict[str, Any] | None = None) -> Config:
    """Load and validate a YAML configuration.

    Args:
        path: a YAML file over the packaged defaults; ``None``: the packaged defaults alone.
        overrides: nested mapping merged over the file's values (for command-line options).

    Raises:
        ConfigError: the file is missing or not YAML, or a key is unknown, renamed, mistyped or out
            of range.
    """
    where = str(path) if path is not None else _DEFAULTS_WHERE
    data: Any = {}
    if path is not None:
        try:
            data = yaml.safe_load(Path(path).read_text(encoding="utf-8")) or {}
        except FileNotFoundError:
            raise ConfigError(f"config file not found: {where}") from None
        except OSError as exc:  # a folder, no permission
            raise ConfigError(f"cannot read the config file {where}: {exc.strerror or exc}; pass a YAML file") from None
        except (yaml.YAMLError, UnicodeDecodeError) as exc:
            raise ConfigError(f"{where}: not valid YAML ({str(exc).splitlines()[0]})") from None
    if overrides:
        data = _merge(data, overrides)
    return config_from_dict(data, where)


def _merge(base: Any, over: dict[str, Any]) -> dict[str, Any]:
    out = dict(base) if isinstance(base, dict) else {}
    for key, value in over.items():
        out[key] = _merge(out.get(key), value) if isinstance(value, dict) else value
    return out
