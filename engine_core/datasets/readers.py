"""Readers: CSV, Parquet and ASAM MDF4 files to a checked :class:`~.table.Table`.

Each reader reads the file once: pyarrow parses CSV and Parquet into columnar buffers, and
each column is copied into its float64 array and released from the Arrow table before the
next one is converted, so the data is held once (plus one column), not twice; asammdf
reads each MDF4 channel group once.  Units come from the header (``name [unit]``, as the
project's own CSV export writes them), from Parquet field metadata (``unit``), from the
MDF4 channel units, or from the ``units`` given at upload (which win).

With ``max_samples`` the decoded size (rows x columns) is bounded before the data is decoded,
from what the file says of itself: the Parquet footer's row count and schema, the MDF4 channel
groups' cycle counts, a CSV's line count and header.  A small compressed file that would decode
into hundreds of millions of samples is refused (:class:`~engine_core.errors.DatasetTooLarge`)
having cost a metadata read, not the memory.  Parquet text columns, which are skipped anyway,
are not decoded at all.
"""

from __future__ import annotations

import re
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any

import numpy as np

from engine_core.datasets.table import Table, check_table
from engine_core.errors import DatasetError, DatasetTooLarge
from engine_core.text import single_line_text

#: File name endings accepted, and the reader of each.
SUPPORTED_EXTENSIONS = (".csv", ".parquet", ".mf4")
#: Names taken as the time column when none is named.
TIME_NAMES = ("time_s", "time", "t", "timestamp_s")
_HEADER = re.compile(r"^\s*(?P<name>.*?)\s*\[(?P<unit>[^\]]*)\]\s*$")


def split_header(header: str) -> tuple[str, str | None]:
    """``"engine_torque_nm [Nm]"`` -> ``("engine_torque_nm", "Nm")``; no brackets -> unit None."""
    m = _HEADER.match(header)
    return (m["name"], m["unit"].strip() or None) if m else (header.strip(), None)


def check_names(columns: dict[str, np.ndarray], units: dict[str, str]) -> None:
    """Refuse a channel name or unit with a control, bidi or zero-width character (see :mod:`engine_core.text`).

    Raises
    ------
    DatasetError
        Field ``channels`` (or ``units``), naming the column by position and its escaped name.
    """
    for k, name in enumerate(columns):
        try:
            single_line_text(name)
        except ValueError as exc:
            raise DatasetError("channels", f"the name of column {k + 1} ({name!r}): {exc}") from None
    for name, unit in units.items():
        try:
            single_line_text(unit)
        except ValueError as exc:
            raise DatasetError("units", f"the unit of column {name!r} ({unit!r}): {exc}") from None


def extension_of(file_name: str) -> str:
    """The lower-case ending, checked against :data:`SUPPORTED_EXTENSIONS`."""
    ext = Path(file_name).suffix.lower()
    if ext not in SUPPORTED_EXTENSIONS:
        raise DatasetError(
            "file", f"unknown file type {ext or '(none)'!r} of {file_name!r}; allowed: {', '.join(SUPPORTED_EXTENSIONS)}"
        )
    return ext


def read_table(
    path: Path,
    file_name: str,
    *,
    time_column: str | None = None,
    sample_time_s: float | None = None,
    units: dict[str, str] | None = None,
    max_samples: int | None = None,
) -> Table:
    """Read and check one measurement file.

    Parameters
    ----------
    path
        The file on disk.
    file_name
        Its original name; the ending selects the reader.
    time_column
        Name of the time column [s]; default the first of :data:`TIME_NAMES` present.
    sample_time_s
        For a file without a time column: the sample time of its rows, s.
    units
        Column -> unit, overriding what the file says.
    max_samples
        Most samples (rows x columns, time included) the file may decode to; ``None``: no bound.

    Raises
    ------
    DatasetTooLarge
        The file's metadata says it decodes to more than ``max_samples`` (nothing was decoded).
    DatasetError
        Unknown ending, not a table, no numeric columns, no time column, non-increasing time,
        NaN or gaps (see :func:`~.table.check_table`).
    """
    ext = extension_of(file_name)
    if ext == ".mf4":
        columns, file_units, notes = _read_mf4(path, max_samples)
    else:
        columns, file_units, notes = _read_arrow(path, ext, max_samples)
    file_units.update(units or {})
    check_names(columns, file_units)
    if time_column is None:
        time_column = next((n for n in TIME_NAMES if n in columns), None)
    if time_column is None:
        if sample_time_s is None:
            raise DatasetError(
                "mapping.time", f"no time column (looked for {', '.join(TIME_NAMES)}); name it, or give sample_time_s"
            )
        if not (np.isfinite(sample_time_s) and sample_time_s > 0):
            raise DatasetError("sample_time_s", f"must be positive, got {sample_time_s!r}")
        n = len(next(iter(columns.values()))) if columns else 0
        time_s = np.arange(n) * float(sample_time_s)
        notes.append(f"no time column: a uniform grid of {sample_time_s:g} s was used")
    elif time_column not in columns:
        raise DatasetError("mapping.time", f"no column {time_column!r}; the file has: {', '.join(columns)}")
    else:
        time_s = columns.pop(time_column)
    check_table(time_s, columns, time_name=time_column or "time_s")
    unit_of = {n: file_units.get(n) or "-" for n in columns}
    return Table(time_s=time_s, channels=columns, units={"time_s": "s", **unit_of}, notes=tuple(notes))


def _check_size(rows: int, n_columns: int, max_samples: int | None) -> None:
    if max_samples is not None and rows * n_columns > max_samples:
        raise DatasetTooLarge(rows * n_columns, max_samples, f"{rows} rows x {n_columns} columns")


def _csv_rows(path: Path) -> int:
    """Upper bound of a CSV file's data rows: its line count (pyarrow allows no newline inside a value).

    pyarrow ends a row at LF, CR LF or a lone CR, so the count is the larger of the LF and CR counts
    (a CR-only file counted by LF alone would pass any bound as one line).
    """
    lf = cr = 0
    last = b"\n"
    with path.open("rb") as fh:
        while chunk := fh.read(1 << 20):
            lf += chunk.count(b"\n")
            cr += chunk.count(b"\r")
            last = chunk[-1:]
    return max(lf, cr) + (last not in (b"\n", b"\r")) - 1  # an unterminated last line counts; the header does not


def _read_arrow(path: Path, ext: str, max_samples: int | None = None) -> tuple[dict[str, np.ndarray], dict[str, str], list[str]]:
    import pyarrow as pa
    import pyarrow.csv as pacsv
    import pyarrow.parquet as pq

    skipped: list[str] = []
    try:
        if ext == ".csv":
            if max_samples is not None:
                # the header (first block) gives the columns, the line count the rows: both before parsing
                with pacsv.open_csv(path) as reader:
                    n_columns = len(reader.schema)
                _check_size(max(_csv_rows(path), 0), n_columns, max_samples)
            table = pacsv.read_csv(path, convert_options=pacsv.ConvertOptions(strings_can_be_null=True))
        else:
            pf = pq.ParquetFile(path)
            numeric = [f.name for f in pf.schema_arrow if _is_numeric(pa, f.type)]
            skipped = [split_header(f.name)[0] for f in pf.schema_arrow if not _is_numeric(pa, f.type)]
            _check_size(pf.metadata.num_rows, len(numeric), max_samples)
            table = pf.read(columns=numeric)  # text columns are skipped, so never decoded
    except DatasetTooLarge:
        raise
    except (pa.ArrowException, OSError, ValueError) as exc:  # ArrowException: every pyarrow parse error
        kind = "CSV" if ext == ".csv" else "Parquet"
        raise DatasetError("file", f"not a {kind} table: {exc}") from exc
    if table.num_columns == 0 and skipped:
        raise DatasetError("file", f"no numeric columns (found only text columns: {', '.join(skipped)})")
    if table.num_columns == 0 or table.num_rows == 0:
        raise DatasetError("file", "not a table: no columns or no rows")
    columns: dict[str, np.ndarray] = {}
    units: dict[str, str] = {}
    schema = table.schema
    for field in schema:
        # Take the first column out of the table before converting it: its chunks are freed as
        # soon as its float64 copy exists, so the file's data is in memory once, plus one column.
        chunked = table.column(0)
        table = table.remove_column(0)
        name, unit = split_header(field.name)
        meta = field.metadata or {}
        if b"unit" in meta:
            unit = meta[b"unit"].decode()
        if not _is_numeric(pa, field.type):
            if ext == ".csv" and (pa.types.is_string(field.type) or pa.types.is_large_string(field.type)):
                _refuse_bad_cell(name, chunked)
            skipped.append(name)
            continue
        if name in columns:
            raise DatasetError(name, "the column name appears twice in the header")
        out = np.empty(len(chunked), dtype=np.float64)
        pos = 0
        for chunk in chunked.chunks:  # copied chunk by chunk: no combined Arrow buffer besides the result
            if chunk.null_count:
                chunk = chunk.cast(pa.float64()).fill_null(float("nan"))
            out[pos : pos + len(chunk)] = chunk.to_numpy(zero_copy_only=False)
            pos += len(chunk)
        del chunked
        columns[name] = out
        if unit:
            units[name] = unit
    if not columns:
        raise DatasetError("file", f"no numeric columns (found only text columns: {', '.join(skipped)})")
    notes = [f"text column(s) skipped: {', '.join(skipped)}"] if skipped else []
    return columns, units, notes


#: A number as a CSV cell may spell it (what pyarrow reads as a float, surrounding blanks allowed).
_NUMBER = r"(?i)^\s*[+-]?(?:\d+\.?\d*(?:e[+-]?\d+)?|\.\d+(?:e[+-]?\d+)?|inf|infinity|nan)\s*$"


def _refuse_bad_cell(name: str, column: Any) -> None:
    """Refuse a CSV text column that is a numeric column with bad cells, naming the first one.

    pyarrow reads a column with a single non-numeric cell as text; dropping it as a text
    column would lose a whole channel over one typo.  A column most of whose non-empty
    cells are numbers is numeric: its first cell that is not a number is refused with its
    row as in the file (the header is row 1, the first data row is row 2).  A column of
    mostly text (a comment, a gear name) stays a text column, skipped with a note.

    Raises
    ------
    DatasetError
        Named after the column, quoting the row and the value.
    """
    import pyarrow.compute as pc

    is_number = pc.match_substring_regex(column, _NUMBER)
    n_cells = len(column) - column.null_count
    n_numbers = int(pc.sum(is_number).as_py() or 0)
    if n_cells == 0 or 2 * n_numbers <= n_cells:
        return
    k = int(pc.index(is_number, False).as_py())
    if k < 0:  # every cell is a number pyarrow did not take as one (e.g. blanks around it): say so
        raise DatasetError(name, "the column's numbers could not be read as numbers; write them without padding")
    value = column[k].as_py()
    raise DatasetError(
        name,
        f"non-numeric value {value!r} in row {k + 2} of the file (the header is row 1); "
        "a numeric column must hold numbers in every row: correct the cell, or remove the column",
    )


def _is_numeric(pa: Any, typ: Any) -> bool:
    return bool(pa.types.is_floating(typ) or pa.types.is_integer(typ) or pa.types.is_boolean(typ) or pa.types.is_null(typ))


def _read_mf4(path: Path, max_samples: int | None = None) -> tuple[dict[str, np.ndarray], dict[str, str], list[str]]:
    from asammdf import MDF

    try:
        mdf = MDF(path)
    except Exception as exc:  # asammdf raises assorted types for a file that is not MDF
        raise DatasetError("file", f"not an MDF4 file: {exc}") from exc
    try:
        if max_samples is not None:
            # each channel group's cycle count and channels (its master included), from the block headers
            sizes = [(int(g.channel_group.cycles_nr), len(g.channels)) for g in mdf.groups]
            total = sum(rows * cols for rows, cols in sizes)
            if total > max_samples:
                what = " + ".join(f"{rows} x {cols}" for rows, cols in sizes) + " (cycles x channels per group)"
                raise DatasetTooLarge(total, max_samples, what)
            # an array channel is one channel of many values per cycle: its record bytes bound it (a
            # 13 kB file of a 10 x 1000 x 1000 array holds 10 MB of records), at 8 bytes per decoded sample
            record_bytes = 0
            for g in mdf.groups:
                group = g.channel_group
                per_cycle = int(group.samples_byte_nr) + int(getattr(group, "invalidation_bytes_nr", 0))
                record_bytes += int(group.cycles_nr) * per_cycle
            if record_bytes > 8 * max_samples:
                what = f"{record_bytes} bytes of channel records (array channels included) at 8 bytes per sample"
                raise DatasetTooLarge(record_bytes // 8, max_samples, what)
        signals = [s for s in mdf.iter_channels() if s.samples.dtype.kind in "fiub" and s.samples.ndim == 1]
    finally:
        mdf.close()
    if not signals:
        raise DatasetError("file", "no numeric channels in the MDF4 file")
    names = [s.name for s in signals]
    dup = next((n for n in names if names.count(n) > 1), None)
    if dup is not None:
        raise DatasetError(dup, "the channel name appears in more than one group")
    units = {s.name: s.unit for s in signals if s.unit}
    notes: list[str] = []
    base = signals[0].timestamps
    if all(s.timestamps.shape == base.shape and np.array_equal(s.timestamps, base) for s in signals):
        columns: dict[str, np.ndarray] = {"time_s": np.asarray(base, dtype=np.float64)}
        columns.update({s.name: np.asarray(s.samples, dtype=np.float64) for s in signals})
        return columns, units, notes
    # Channels at different rates: one grid at the finest rate over the span all channels cover.
    for s in signals:
        if s.timestamps.size < 2 or np.any(np.diff(s.timestamps) <= 0):
            raise DatasetError(s.name, "its time stamps do not increase")
    dts = {s.name: float(np.median(np.diff(s.timestamps))) for s in signals}
    dt = min(dts.values())
    t0 = max(float(s.timestamps[0]) for s in signals)
    t1 = min(float(s.timestamps[-1]) for s in signals)
    if t1 <= t0:
        raise DatasetError("file", "the channels' time spans do not overlap")
    n_grid = int(np.floor((t1 - t0) / dt + 1e-9)) + 1
    if max_samples is not None:
        # the common grid may be far longer than any channel (one fast burst sets the rate of all)
        _check_size(n_grid, len(signals) + 1, max_samples)
    grid = t0 + np.arange(n_grid) * dt
    columns = {"time_s": grid}
    for s in signals:
        columns[s.name] = np.interp(grid, s.timestamps, np.asarray(s.samples, dtype=np.float64))
    rates = ", ".join(f"{n} {1.0 / d:.6g} Hz" for n, d in dts.items())
    notes.append(
        f"channels of different rates ({rates}) were resampled by linear interpolation onto one grid of "
        f"{dt:.6g} s ({1.0 / dt:.6g} Hz) from {t0:.6g} s to {grid[-1]:.6g} s"
    )
    return columns, units, notes


def mf4_metadata(path: Path) -> str:
    """The text of an MDF4 file's header comment (where the exporter puts its JSON metadata)."""
    from asammdf import MDF

    mdf = MDF(path)
    try:
        comment = str(mdf.header.comment or "")
    finally:
        mdf.close()
    if comment.lstrip().startswith("<"):
        tx = ET.fromstring(comment).find("TX")
        return tx.text or "" if tx is not None else ""
    return comment
