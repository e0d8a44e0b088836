"""A run's signals: the decimated window the plots read, and the exports (CSV, Parquet, stationary points).

Signals come from the running session, the stored file or the stream's history, in that order.
"""

from __future__ import annotations

import builtins
import csv
import io
import json
from collections.abc import Iterator
from typing import Any

import numpy as np

from engine_core import CHANNEL_UNITS, CHANNELS, __version__, rows_to_channels, spreadsheet_safe
from server import schemas as S
from server.db import ACTIVE_STATUSES, RunRow
from server.decimate import minmax_decimate, window
from server.errors import Conflict, NotFound, SignalsDamaged, Unprocessable, WrongKind
from server.query_params import split_channels
from server.run_context import RunContext
from server.storage import SignalsUnreadable, channel_units

#: Samples per Parquet row group, the unit the export streams in.
PARQUET_ROW_GROUP = 65_536


class RunSignals:
    """Signal windows and exports of one run."""

    def __init__(self, ctx: RunContext) -> None:
        self.ctx = ctx

    def _channels_of(self, row: RunRow) -> tuple[str, dict[str, np.ndarray]]:
        live_run = self.ctx.live.get(row.id)
        if live_run is not None:
            with live_run.lock:
                rows = live_run.session.rows()
            return "live", rows_to_channels(rows)
        if row.signals_file:
            try:
                return "stored", self.ctx.store.load(row.signals_file, row.signals_sha256)
            except SignalsUnreadable as exc:
                raise SignalsDamaged(
                    f"the signals of run {row.id} cannot be served: {exc.reason} "
                    f"({exc.file_name}); its detail, config and summary are intact",
                    field="signals_file",
                ) from exc
        hist = self.ctx.hub.history(row.id)
        if hist:
            return "stream", hist
        return "none", {}

    def window(
        self, run_id: str, *, channels: str | None, t0: float | None, t1: float | None, max_points: int | None
    ) -> S.SignalsPublic:
        """Chosen channels over a time window, min/max-decimated to at most ``max_points``."""
        if t0 is not None and t1 is not None and t1 < t0:
            raise Unprocessable(f"the window ends (t1 = {t1:g} s) before it starts (t0 = {t0:g} s)", field="t1")
        row = self.ctx.row(run_id)
        source, data = self._channels_of(row)
        wanted = _parse_channels(channels, data)
        # at most signals_max_points, whatever is asked: the response (and its memory) stays bounded;
        # ``decimated`` tells the client, which asks for a shorter window (t0, t1) for more detail
        limit = min(max_points or self.ctx.settings.signals_default_max_points, self.ctx.settings.signals_max_points)
        if not data:
            return S.SignalsPublic(
                run_id=run_id,
                source="none",
                n_samples=0,
                decimated=False,
                t=[],
                channels={n: [] for n in wanted},
                units=channel_units(wanted),
            )
        t_all = data["time_s"]
        sl = window(t_all, t0, t1)
        t = t_all[sl]
        chosen = {n: np.asarray(data[n][sl], dtype=np.float64) for n in wanted if n in data}
        td, cd = minmax_decimate(t, chosen, limit)
        return S.SignalsPublic(
            run_id=run_id,
            source=source,  # type: ignore[arg-type]
            n_samples=len(t),
            decimated=len(td) < len(t),
            t=_tolist(td),
            channels={n: _tolist(v) for n, v in cd.items()},
            units=channel_units(list(chosen)),
        )

    # --- export -------------------------------------------------------------------------
    def finished_signals(self, run_id: str) -> tuple[RunRow, dict[str, np.ndarray]]:
        row = self.ctx.row(run_id)
        if row.status in ACTIVE_STATUSES:
            raise Conflict(f"run {run_id} is {row.status}; export it when it has finished", field="status")
        if not row.signals_file:
            raise NotFound(f"run {run_id} has no stored signals", field="id")
        _, data = self._channels_of(row)
        return row, data

    def export_csv(self, run_id: str) -> tuple[str, Iterator[bytes]]:
        """Wide CSV (one row per sample, units in the header) as a byte-chunk iterator."""
        row, data = self.finished_signals(run_id)
        names = [n for n, _ in CHANNELS if n in data] + [n for n in data if n not in CHANNEL_UNITS]

        def gen() -> Iterator[bytes]:
            yield (",".join(spreadsheet_safe(f"{n} [{u}]") for n, u in channel_units(names).items()) + "\n").encode()
            n = len(data["time_s"])
            step = 20_000
            for lo in range(0, n, step):
                block = np.column_stack([np.asarray(data[c][lo : lo + step], dtype=np.float64) for c in names])
                buf = io.StringIO()
                np.savetxt(buf, block, delimiter=",", fmt="%.9g")
                yield buf.getvalue().encode()

        return f"enginebench-{row.kind}-{run_id}.csv", gen()

    def export_parquet(self, run_id: str) -> tuple[str, Iterator[bytes]]:
        """Parquet file with units as field metadata and config + versions in the schema metadata, produced one
        row group (:data:`PARQUET_ROW_GROUP` samples) at a time, so memory stays bounded whatever the run's length."""
        import pyarrow as pa
        import pyarrow.parquet as pq

        row, data = self.finished_signals(run_id)
        names = [n for n, _ in CHANNELS if n in data] + [n for n in data if n not in CHANNEL_UNITS]
        units = channel_units(names)
        fields = [pa.field(n, pa.from_numpy_dtype(data[n].dtype), metadata={"unit": units[n]}) for n in names]
        meta = {
            "enginebench.run_id": row.id,
            "enginebench.kind": row.kind,
            "enginebench.status": row.status,
            "enginebench.config": json.dumps(row.config),
            "enginebench.seed": str(row.seed),
            "enginebench.code_version": row.code_version,
            "enginebench.engine_core_version": __version__,
            "enginebench.units": json.dumps(units),
        }
        schema = pa.schema(fields, metadata=meta)
        n = len(data["time_s"])

        def gen() -> Iterator[bytes]:
            sink = _ChunkSink()
            with pq.ParquetWriter(sink, schema, compression="zstd") as writer:
                for lo in range(0, max(n, 1), PARQUET_ROW_GROUP):
                    block = [pa.array(data[c][lo : lo + PARQUET_ROW_GROUP]) for c in names]
                    writer.write_table(pa.Table.from_arrays(block, schema=schema))
                    yield sink.take()
            yield sink.take()

        return f"enginebench-{row.kind}-{run_id}.parquet", gen()

    # --- stationary points --------------------------------------------------------------
    def stationary_points(self, run_id: str) -> builtins.list[S.StationaryPointPublic]:
        """A finished sequence run's stationary-point table (live or batch), one row per recorded point."""
        row = self.ctx.row(run_id)
        if row.kind not in ("sequence", "live"):
            raise WrongKind(run_id, row.kind, "sequence and live")
        if row.status in ACTIVE_STATUSES:
            raise Conflict(f"run {run_id} is {row.status}; export it when it has finished", field="status")
        points = row.summary.get("stationary_points") if isinstance(row.summary, dict) else None
        if not points:
            raise NotFound(f"run {run_id} recorded no stationary points", field="id")
        return [S.StationaryPointPublic.model_validate(p) for p in points]

    def _points_columns(self, run_id: str) -> tuple[RunRow, dict[str, builtins.list[Any]], dict[str, str]]:
        """The point table as named columns (step, label, window, then each channel's mean and std) and units."""
        points = self.stationary_points(run_id)
        row = self.ctx.row(run_id)
        channels = [n for n, _ in CHANNELS if n in points[0].mean] + [n for n in points[0].mean if n not in CHANNEL_UNITS]
        units = {"step": "-", "label": "-", "t0_s": "s", "t1_s": "s"}
        cols: dict[str, builtins.list[Any]] = {
            "step": [p.step for p in points],
            "label": [p.label for p in points],
            "t0_s": [p.t0_s for p in points],
            "t1_s": [p.t1_s for p in points],
        }
        for name, unit in channel_units(channels).items():
            for stat in ("mean", "std"):
                cols[f"{name}_{stat}"] = [getattr(p, stat).get(name, float("nan")) for p in points]
                units[f"{name}_{stat}"] = unit
        return row, cols, units

    def export_points_csv(self, run_id: str) -> tuple[str, bytes]:
        """The stationary-point table as CSV, one row per point, units in the header."""
        row, cols, units = self._points_columns(run_id)
        buf = io.StringIO()
        writer = csv.writer(buf, lineterminator="\n")
        writer.writerow([n if units[n] == "-" else f"{n} [{units[n]}]" for n in cols])
        for values in zip(*cols.values(), strict=True):
            writer.writerow([v if isinstance(v, int | str) else f"{v:.9g}" for v in values])
        return f"enginebench-{row.kind}-{run_id}-points.csv", buf.getvalue().encode()

    def export_points_parquet(self, run_id: str) -> tuple[str, bytes]:
        """The stationary-point table as Parquet, units as field metadata, the run's id and config in the schema's."""
        import pyarrow as pa
        import pyarrow.parquet as pq

        row, cols, units = self._points_columns(run_id)
        table = pa.table(cols).replace_schema_metadata(
            {
                "enginebench.run_id": row.id,
                "enginebench.kind": row.kind,
                "enginebench.config": json.dumps(row.config),
                "enginebench.seed": str(row.seed),
                "enginebench.units": json.dumps(units),
            }
        )
        table = table.cast(
            pa.schema([f.with_metadata({"unit": units[f.name]}) for f in table.schema], metadata=table.schema.metadata)
        )
        sink = io.BytesIO()
        pq.write_table(table, sink, compression="zstd")
        return f"enginebench-{row.kind}-{run_id}-points.parquet", sink.getvalue()


class _ChunkSink(io.RawIOBase):
    """A write-only file that hands out what was written since the last :meth:`take`."""

    def __init__(self) -> None:
        self._chunks: builtins.list[bytes] = []
        self._pos = 0

    def writable(self) -> bool:
        return True

    def write(self, b: Any) -> int:
        data = bytes(b)
        self._chunks.append(data)
        self._pos += len(data)
        return len(data)

    def tell(self) -> int:
        return self._pos

    def take(self) -> bytes:
        out = b"".join(self._chunks)
        self._chunks.clear()
        return out


def _parse_channels(channels: str | None, data: dict[str, np.ndarray]) -> list[str]:
    """Requested channel names, checked against the run's own channels (or the bench's)."""
    available = [n for n in data if n != "time_s"] if data else [n for n, _ in CHANNELS]
    if not channels:
        return available
    names = split_channels(channels)
    known = set(available) if data else set(CHANNEL_UNITS)
    unknown = [n for n in names if n not in known and n != "time_s"]
    if unknown:
        raise Unprocessable(f"unknown channel(s) {', '.join(unknown)}; this run has: {', '.join(available)}", field="channels")
    if "time_s" in names:
        names.remove("time_s")
    return names


def _tolist(v: np.ndarray) -> list[float | None]:
    if np.all(np.isfinite(v)):
        return list(v.tolist())
    return [float(x) if np.isfinite(x) else None for x in v]
