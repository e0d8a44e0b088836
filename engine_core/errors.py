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


class ModelQualityError(ConfigError):
    """An identified model is not fit to design a controller on.

    Its fit is low, it is unstable, or it has a pole on the stability boundary; ``field``
    names where the model came from.
    """


class DatasetError(EngineCoreError, ValueError):
    """A measurement file or a channel mapping cannot be used as a dataset.

    Parameters
    ----------
    field
        What is wrong: ``"file"`` for the file as a whole, a column name, or a mapping
        field such as ``"mapping.output"``.
    message
        Human-readable reason, naming the row or time where there is one.
    """

    def __init__(self, field: str, message: str) -> None:
        super().__init__(f"{field}: {message}")
        self.field = field
        self.message = message


class DatasetTooLarge(DatasetError):
    """A measurement file decodes to more samples than the reader may hold.

    Raised from the file's own metadata (Parquet footer, MDF4 channel groups, CSV line count)
    before its data is decoded, so a small compressed file cannot fill the memory.

    Parameters
    ----------
    decoded_samples
        Samples (rows x columns) the file would decode to.
    max_samples
        The limit it exceeds.
    what
        How the count was found, e.g. ``"1000000 rows x 30 columns"``.
    """

    def __init__(self, decoded_samples: int, max_samples: int, what: str) -> None:
        super().__init__(
            "file",
            f"the file decodes to {decoded_samples} samples ({what}), more than the limit of {max_samples} samples "
            "(dataset_max_samples); split it or keep fewer channels",
        )
        self.decoded_samples = decoded_samples
        self.max_samples = max_samples
