"""Exception types. Each is a user mistake that the command line reports in one line with exit code 2."""

from __future__ import annotations

__all__ = [
    "LitchiError",
    "InputError",
    "ConfigError",
    "DataError",
    "BundleError",
    "CalibrationError",
    "OutputError",
    "LitchiWarning",
]


class LitchiError(Exception):
    """Base class: a problem with what the user gave us, with a message that says what to do."""


class InputError(LitchiError, ValueError):
    """An array, image or argument has the wrong shape, dtype, range or value."""


class ConfigError(LitchiError, ValueError):
    """A configuration file has an unknown key, a wrong type or an out-of-range value."""


class DataError(LitchiError, ValueError):
    """A dataset, annotation file or image on disk is missing, malformed or unusable."""


class BundleError(LitchiError, ValueError):
    """A model bundle is missing, incomplete, or was made for another configuration."""


class CalibrationError(LitchiError, ValueError):
    """A calibration could not be computed, or does not fit the images it is applied to."""


class OutputError(LitchiError, OSError):
    """A result cannot be written where asked: no such place, no permission, no room."""


class LitchiWarning(UserWarning):
    """Base class of the warnings about a user's data (something skipped, fewer than asked for):
    the command line prints each as one line."""
