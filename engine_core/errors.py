"""Typed error hierarchy of :mod:`engine_core`.

Every class also subclasses the matching built-in, so callers may catch either
``EngineCoreError`` or the plain ``ValueError`` / ``RuntimeError``.  The server maps
these classes to HTTP status codes in one place.
"""

from __future__ import annotations


class EngineCoreError(Exception):
    """Base class of all errors raised by :mod:`engine_core`."""


class ConfigError(EngineCoreError, ValueError):
    """A run configuration or parameter set is invalid.

    Parameters
    ----------
    field
        Dotted path of the offending field, e.g. ``"throttle.amplitude_deg"``.
    message
        Human-readable reason, including the allowed range where there is one.
    """

    def __init__(self, field: str, message: str) -> None:
        super().__init__(f"{field}: {message}")
        self.field = field
        self.message = message


class SignalShapeError(EngineCoreError, ValueError):
    """Input arrays have wrong shapes, lengths or non-finite values."""


class DataError(EngineCoreError, ValueError):
    """Data unsuitable for an estimator: not exciting, too short, or rank-deficient."""


class NonMinimumPhaseError(EngineCoreError, ValueError):
    """A model with a zero outside the stable region was given where minimum phase is required."""


class SimulationError(EngineCoreError, RuntimeError):
    """A simulation could not be carried out (e.g. non-finite state)."""
