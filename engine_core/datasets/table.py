"""The dataset table and its checks: one increasing, gap-free time grid, finite channels."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from engine_core.errors import DatasetError

#: A sample interval longer than this multiple of the median interval is a gap.
GAP_FACTOR = 1.5
#: Relative spread of the sample intervals accepted as one uniform grid.
UNIFORM_RTOL = 1e-3


@dataclass(frozen=True)
class Table:
    """Named channels on one uniform time grid.

    Attributes
    ----------
    time_s : ndarray, shape (n_samples,)
        Increasing sample times, s.
    channels : dict of str to ndarray, shape (n_samples,)
        Every other numeric column (float64), in file order.
    units : dict of str to str
        Unit of each channel (and of ``time_s``); ``"-"`` when unknown.
    notes : tuple of str
        What the reader did that the user should know (resampling, dropped columns).
    """

    time_s: np.ndarray
    channels: dict[str, np.ndarray]
    units: dict[str, str]
    notes: tuple[str, ...] = field(default=())

    @property
    def n_samples(self) -> int:
        """Number of rows."""
        return int(self.time_s.shape[0])

    @property
    def dt_s(self) -> float:
        """Sample time, s (the median interval; the grid is checked uniform)."""
        return float(np.median(np.diff(self.time_s))) if self.n_samples > 1 else 0.0


def _first_bad(mask: np.ndarray) -> int:
    return int(np.flatnonzero(mask)[0])


def check_table(time_s: np.ndarray, channels: dict[str, np.ndarray], *, time_name: str = "time_s") -> float:
    """Check a table and return its sample time.

    Raises
    ------
    DatasetError
        No channel besides time; fewer than 2 samples; NaN/inf in any column (naming the
        column, the row and the time); a time column that is not increasing (naming the
        row); a gap or an irregular grid (naming where).
    """
    if not channels:
        raise DatasetError("file", "no numeric columns besides the time column: nothing to identify")
    n = int(time_s.shape[0])
    if n < 2:
        raise DatasetError("file", f"at least 2 rows of data are needed, got {n}")
    bad_t = ~np.isfinite(time_s)
    if bad_t.any():
        k = _first_bad(bad_t)
        raise DatasetError(time_name, f"{int(bad_t.sum())} missing or non-finite value(s) (NaN), first at row {k}")
    for name, values in channels.items():
        bad = ~np.isfinite(values)
        if bad.any():
            k = _first_bad(bad)
            raise DatasetError(
                name, f"{int(bad.sum())} missing or non-finite value(s) (NaN), first at row {k} (t = {time_s[k]:.6g} s)"
            )
    dt = np.diff(time_s)
    if (dt <= 0).any():
        k = _first_bad(dt <= 0)
        raise DatasetError(
            time_name,
            f"time must increase: row {k + 1} (t = {time_s[k + 1]:.6g} s) does not come after row {k} (t = {time_s[k]:.6g} s)",
        )
    med = float(np.median(dt))
    gaps = dt > GAP_FACTOR * med
    if gaps.any():
        k = _first_bad(gaps)
        raise DatasetError(
            time_name,
            f"{int(gaps.sum())} gap(s) in the time grid (sample time {med:.6g} s); the first is {dt[k]:.6g} s long, "
            f"from t = {time_s[k]:.6g} s (row {k}) to t = {time_s[k + 1]:.6g} s",
        )
    irregular = np.abs(dt - med) > max(UNIFORM_RTOL * med, 1e-12)
    if irregular.any():
        k = _first_bad(irregular)
        raise DatasetError(
            time_name, f"the sample interval is not uniform: {dt[k]:.6g} s at row {k} (t = {time_s[k]:.6g} s) against {med:.6g} s"
        )
    return med
