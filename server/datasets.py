"""Dataset service: upload, run-to-dataset, mapping, listing, export, and run-document resolution.

An upload is copied to a temporary file under ``datasets_dir`` in chunks while its size is
counted and its sha256 computed, then parsed once from that file; only a checked table is
stored (an uncompressed float64 ``.npz`` written atomically, plus a row), so a bad file
leaves nothing behind.  Dataset files are float64: an uploaded measurement keeps its digits.
A parser's message never names the temporary file (it is rewritten to the uploaded file's
name), so an error does not tell a client where the server keeps its files.

A dataset records who made it (``created_by``; the permission layer lets an engineer change
only their own).  Deleting one is a soft delete, as for runs: it disappears from every
dataset endpoint (404) but keeps its row and file until :class:`~server.retention.Retention`
purges it after the retention period; an admin can restore it before that.
"""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
import threading
import uuid
from collections import OrderedDict
from collections.abc import Iterator
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np
from pydantic import ValidationError
from sqlalchemy import ColumnElement, func, tuple_
from sqlmodel import col, select

from engine_core import (
    ChannelMapping,
    DatasetError,
    DatasetTooLarge,
    Preprocessing,
    Table,
    check_ranges,
    extension_of,
    read_table,
    single_line_text,
)
from server import audit
from server import dataset_schemas as D
from server.cursor import decode_cursor, encode_cursor
from server.db import Database, DatasetRow, utcnow
from server.errors import NotFound, Unprocessable
from server.principal import current_principal
from server.query_params import split_channels
from server.quotas import admit_stored_bytes
from server.schemas import ChannelInfo
from server.services import RunService
from server.settings import Settings
from server.storage import channel_units

#: Copy chunk of an upload [bytes].
CHUNK_BYTES = 1 << 20
#: Dataset views decoded at once, and views kept (a view is at most signals_max_points per channel).
DECODE_SLOTS = 2
VIEW_CACHE = 16
#: The datasets' one order, as a cursor sort key of :mod:`server.cursor` (the run list's, as the models' list).
_SORT = "-created_at"


class DatasetService:
    """Datasets next to the run history (same database, own directory)."""

    def __init__(self, settings: Settings, db: Database, runs: RunService) -> None:
        self.settings = settings
        self.db = db
        self.runs = runs
        self.directory = settings.datasets_dir
        self.directory.mkdir(parents=True, exist_ok=True)
        # a dataset's decimated view is decoded from the whole table: at most DECODE_SLOTS at once (eight
        # parallel views of a 22 M-sample dataset took 3.3 GB), and a view once made is kept (datasets never change)
        self._decode_slots = threading.BoundedSemaphore(DECODE_SLOTS)
        self._views: OrderedDict[tuple[str, int], D.DatasetSignals] = OrderedDict()
        self._views_lock = threading.Lock()

    # --- create ---------------------------------------------------------------------------
    def upload(
        self,
        stream: BinaryIO,
        file_name: str,
        *,
        name: str = "",
        notes: str = "",
        time_column: str | None = None,
        sample_time_s: float | None = None,
        units: dict[str, str] | None = None,
        mapping: ChannelMapping | None = None,
    ) -> D.DatasetPublic:
        """Store an uploaded file as a dataset, or raise :class:`DatasetError` and store nothing."""
        try:
            single_line_text(file_name)
        except ValueError as exc:
            raise DatasetError("file_name", f"{file_name!r}: {exc}") from None
        ext = extension_of(file_name)
        limit = self.settings.max_dataset_bytes
        digest = hashlib.sha256()
        size = 0
        fd, tmp = tempfile.mkstemp(dir=self.directory, prefix=".upload.", suffix=ext)
        try:
            with os.fdopen(fd, "wb") as fh:
                while chunk := stream.read(CHUNK_BYTES):
                    size += len(chunk)
                    if size > limit:
                        raise DatasetError("file", f"{file_name!r} is larger than the size limit of {limit} bytes")
                    digest.update(chunk)
                    fh.write(chunk)
            if size == 0:
                raise DatasetError("file", f"{file_name!r} is empty")
            if time_column is None and mapping is not None and mapping.time not in (None, "time_s"):
                time_column = mapping.time  # the mapping's time column is the file's time column
            table = read_table(
                Path(tmp),
                file_name,
                time_column=time_column,
                sample_time_s=sample_time_s,
                units=units,
                max_samples=self.settings.dataset_max_samples,
            )
        except DatasetTooLarge:
            raise  # its message names the limit and the decoded size, never the temporary path
        except DatasetError as exc:
            raise DatasetError(exc.field, _without_path(exc.message, Path(tmp), file_name)) from None
        finally:
            Path(tmp).unlink(missing_ok=True)
        provenance = {"file_name": file_name, "file_format": ext.lstrip("."), "size_bytes": size, "sha256": digest.hexdigest()}
        return self._store(table, name or Path(file_name).stem, notes, mapping, provenance)

    def from_run(self, req: D.DatasetFromRun) -> D.DatasetPublic:
        """A finished run's stored signals as a dataset (default mapping: throttle command -> engine torque).

        Channels that are not finite throughout (an identification run's model simulations cover only
        its validation records) are left out, and the dataset's notes name them.  A validation run's
        signals are its three torque sequences one after another, with gaps between: not one record.
        """
        try:
            row, data = self.runs.signals.finished_signals(req.run_id)
        except NotFound as exc:  # the body's field, not a path's id
            raise NotFound(exc.message, field="run_id") from None
        if row.kind == "validation":
            raise Unprocessable(
                f"run {row.id} is a validation run: its signals are its torque sequences one after another with gaps "
                "between them, not one uniformly sampled record; make a dataset from a bench, identification, "
                "sequence or cruise run",
                field="run_id",
            )
        channels = {k: np.asarray(v, dtype=np.float64) for k, v in data.items()}
        time_s = channels.pop("time_s")
        partial = sorted(k for k, v in channels.items() if not np.isfinite(v).all())
        channels = {k: v for k, v in channels.items() if k not in partial}
        from engine_core import check_table

        check_table(time_s, channels)
        units = {"time_s": "s", **channel_units(list(channels))}
        notes = [f"signals of {row.kind} run {row.id}"]
        if partial:
            notes.append(f"left out, not finite throughout (they cover part of the record): {', '.join(partial)}")
        table = Table(time_s=time_s, channels=channels, units=units, notes=tuple(notes))
        mapping = req.mapping
        if mapping is None and "throttle_command_deg" in channels:
            out = next(n for n in ("torque_reconstructed_nm", "engine_torque_nm", "torque_flange_nm") if n in channels)
            mapping = ChannelMapping(time="time_s", input="throttle_command_deg", output=out)
        provenance = {"file_name": f"run {row.id}", "file_format": "run", "size_bytes": 0, "sha256": "", "source_run_id": row.id}
        return self._store(table, req.name or f"{row.kind} run {row.label or row.id[:8]}", "", mapping, provenance)

    def _store(
        self, table: Table, name: str, notes: str, mapping: ChannelMapping | None, provenance: dict[str, Any]
    ) -> D.DatasetPublic:
        if mapping is not None:
            mapping.check_against(["time_s", *table.channels, *([mapping.time] if mapping.time else [])])
            mapping = mapping.model_copy(update={"time": "time_s"})  # stored on the dataset's own time base
        dataset_id = uuid.uuid4().hex
        data_file = f"{dataset_id}.npz"
        arrays: dict[str, Any] = {"time_s": table.time_s, **table.channels, "__units__": np.array(json.dumps(table.units))}
        fd, tmp = tempfile.mkstemp(dir=self.directory, prefix=f".{dataset_id}.", suffix=".tmp")
        try:
            with os.fdopen(fd, "wb") as fh:
                np.savez(fh, **arrays)
            os.replace(tmp, self.directory / data_file)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise
        row = DatasetRow(
            id=dataset_id,
            name=name[:200],
            notes=notes,
            file_name=provenance["file_name"],
            file_format=provenance["file_format"],
            size_bytes=provenance["size_bytes"],
            sha256=provenance["sha256"],
            source_run_id=provenance.get("source_run_id"),
            n_samples=table.n_samples,
            dt_s=table.dt_s,
            channels=[{"name": n, "unit": table.units.get(n, "-")} for n in ["time_s", *table.channels]],
            mapping=None if mapping is None else mapping.model_dump(mode="json"),
            import_notes=list(table.notes),
            data_file=data_file,
            stored_bytes=(self.directory / data_file).stat().st_size,
            created_by=current_principal().username,
        )
        audit.created(dataset_id)
        quota_user = row.created_by if self.settings.auth_enabled else None

        def _insert(s: Any) -> None:
            if quota_user is not None:  # the quota's sum and this insert in one locked transaction
                admit_stored_bytes(s, self.settings, quota_user)
            s.add(row)

        try:
            self.db.write(_insert)
        except BaseException:
            (self.directory / data_file).unlink(missing_ok=True)
            raise
        return self.get(dataset_id)

    # --- read / update --------------------------------------------------------------------
    def _row(self, dataset_id: str) -> DatasetRow:
        with self.db.read() as session:
            row = session.get(DatasetRow, dataset_id)
        if row is None or row.deleted_at is not None:
            raise NotFound(f"no dataset with id {dataset_id!r}", field="id")
        return row

    def _public(self, row: DatasetRow) -> D.DatasetPublic:
        return D.DatasetPublic(
            **D.dataset_fields(row),
            notes=row.notes,
            channels=[ChannelInfo(**c) for c in row.channels],
            mapping=None if row.mapping is None else ChannelMapping.model_validate(row.mapping),
            import_notes=list(row.import_notes),
            url=f"/api/datasets/{row.id}",
        )

    def get(self, dataset_id: str) -> D.DatasetPublic:
        return self._public(self._row(dataset_id))

    def list(self, *, limit: int, offset: int = 0, cursor: str | None = None) -> D.DatasetList:
        """Newest first (ties by id, descending), by ``offset`` or after a keyset ``cursor`` (:mod:`server.cursor`), not both."""
        if cursor is not None and offset:
            raise Unprocessable("give either offset or cursor, not both", field="cursor")
        created, key = col(DatasetRow.created_at), col(DatasetRow.id)
        kept: list[ColumnElement[bool]] = [col(DatasetRow.deleted_at).is_(None)]
        page = list(kept)
        if cursor is not None:
            after_created, after_id = decode_cursor(cursor, _SORT)
            page.append(tuple_(created, key) < tuple_(after_created, after_id))
        with self.db.read() as session:
            total = session.exec(select(func.count()).select_from(DatasetRow).where(*kept)).one()
            rows = session.exec(
                select(DatasetRow).where(*page).order_by(created.desc(), key.desc()).offset(offset).limit(limit + 1)
            ).all()
        has_more = len(rows) > limit
        rows = rows[:limit]
        next_cursor = encode_cursor(_SORT, rows[-1].created_at, rows[-1].id) if has_more else None
        return D.DatasetList(
            items=[D.DatasetSummary(**D.dataset_fields(r)) for r in rows],
            total=int(total),
            has_more=has_more,
            next_cursor=next_cursor,
            limit=limit,
            offset=offset,
        )

    def update(self, dataset_id: str, update: D.DatasetUpdate) -> D.DatasetPublic:
        row = self._row(dataset_id)
        if update.mapping is not None:
            update.mapping.check_against([c["name"] for c in row.channels])

        def _do(session: Any) -> None:
            r = session.get(DatasetRow, dataset_id)
            if r is None or r.deleted_at is not None:
                raise NotFound(f"no dataset with id {dataset_id!r}", field="id")
            if update.name is not None:
                r.name = update.name
            if update.notes is not None:
                r.notes = update.notes
            if update.mapping is not None:
                r.mapping = update.mapping.model_dump(mode="json")
            session.add(r)

        self.db.write(_do)
        return self.get(dataset_id)

    def delete(self, dataset_id: str) -> None:
        """Soft delete: stamp ``deleted_at`` (the file stays until the retention purge)."""

        def _do(session: Any) -> None:
            r = session.get(DatasetRow, dataset_id)
            if r is None or r.deleted_at is not None:
                raise NotFound(f"no dataset with id {dataset_id!r}", field="id")
            r.deleted_at, r.deleted_by = utcnow(), current_principal().username
            session.add(r)

        self.db.write(_do)

    def load(self, dataset_id: str) -> tuple[DatasetRow, dict[str, np.ndarray], dict[str, str]]:
        """Row, channels (``time_s`` first) and units of one dataset."""
        from engine_core import load_dataset_file

        row = self._row(dataset_id)
        time_s, channels, units = load_dataset_file(self.directory / row.data_file)
        return row, {"time_s": time_s, **channels}, units

    def signals(self, dataset_id: str, *, channels: str | None = None, max_points: int | None) -> D.DatasetSignals:
        """The chosen channels (``channels``: comma-separated names; default all), decimated to at most
        ``signals_max_points`` points whatever is asked, as a run's signals."""
        limit = min(max_points or self.settings.signals_default_max_points, self.settings.signals_max_points)
        row = self._row(dataset_id)  # 404 for a missing or deleted dataset, before any cache
        wanted = _parse_channels(channels, [c["name"] for c in row.channels if c["name"] != "time_s"])
        view = self._view(dataset_id, limit)
        if wanted is None:
            return view
        units = {n: u for n, u in view.units.items() if n == "time_s" or n in wanted}
        return view.model_copy(update={"channels": {n: view.channels[n] for n in wanted}, "units": units})

    def _view(self, dataset_id: str, limit: int) -> D.DatasetSignals:
        """Every channel of a dataset decimated to ``limit`` points (made once, then kept)."""
        from server.decimate import minmax_decimate

        key = (dataset_id, limit)
        with self._decode_slots:
            with self._views_lock:
                if key in self._views:
                    self._views.move_to_end(key)
                    return self._views[key]
            _, channels, units = self.load(dataset_id)
            t = channels.pop("time_s")
            td, cd = minmax_decimate(t, channels, limit)
            view = D.DatasetSignals(
                n_samples=int(t.size),
                decimated=len(td) < len(t),
                max_points=limit,
                t=td.tolist(),
                channels={k: v.tolist() for k, v in cd.items()},
                units=units,
            )
        with self._views_lock:
            self._views[key] = view
            while len(self._views) > VIEW_CACHE:
                self._views.popitem(last=False)
        return view

    # --- runs -----------------------------------------------------------------------------
    def resolve_run_document(self, doc: Any) -> Any:
        """A ``dataset_identification`` document with its dataset's file (and stored mapping) filled in."""
        if not (isinstance(doc, dict) and doc.get("kind") == "dataset_identification"):
            return doc
        if doc.get("dataset_file") is not None:
            raise Unprocessable("dataset_file is filled in by the server from dataset_id; do not send it", field="dataset_file")
        dataset_id = doc.get("dataset_id")
        if not isinstance(dataset_id, str):
            return doc  # the schema names the missing/invalid field
        try:
            row = self._row(dataset_id)
        except NotFound as exc:
            raise Unprocessable(f"no stored dataset with id {dataset_id!r}", field="dataset_id") from exc
        mapping_doc = doc.get("mapping") or row.mapping
        if mapping_doc is None:
            raise Unprocessable("dataset has no channel mapping: send mapping or PATCH the dataset's mapping", field="mapping")
        try:
            mapping = ChannelMapping.model_validate(mapping_doc)
        except ValidationError:
            return doc  # the run schema reports the field
        mapping.check_against([c["name"] for c in row.channels])
        mapping = mapping.model_copy(update={"time": "time_s"}) if mapping.time is None else mapping
        self._check_ranges(row, doc.get("preprocessing"))
        return {
            **doc,
            "mapping": mapping.model_dump(mode="json"),
            "dataset_file": str((self.directory / row.data_file).resolve()),
        }

    def _check_ranges(self, row: DatasetRow, preprocessing_doc: Any) -> None:
        """A range outside the record is a 422 now (naming the field and the record's span), not a clipped fit."""
        try:
            pre = Preprocessing.model_validate(preprocessing_doc or {})
        except ValidationError:
            return  # the run schema reports the field
        if pre.estimation_range is None and pre.validation_range is None:
            return
        with np.load(self.directory / row.data_file, allow_pickle=False) as npz:
            time_s = np.asarray(npz["time_s"])  # only this member is read from the file
        check_ranges(pre, time_s)

    # --- export ---------------------------------------------------------------------------
    def export(self, dataset_id: str, fmt: str) -> tuple[str, str, bytes | Iterator[bytes]]:
        """File name, media type and body of a dataset as ``csv``, ``parquet``, ``mf4`` or ``mat``."""
        row, channels, units = self.load(dataset_id)
        meta = json.dumps(
            {
                "dataset_id": row.id,
                "name": row.name,
                "source": row.file_name,
                "sha256": row.sha256,
                "mapping": row.mapping,
                "units": units,
            }
        )
        return export_channels(f"enginebench-dataset-{row.id}", channels, units, meta, fmt)


def _without_path(message: str, tmp: Path, file_name: str) -> str:
    """``message`` with every spelling of the temporary upload path replaced by the uploaded file's name."""
    for spelling in sorted({str(tmp), str(tmp.resolve()), tmp.name}, key=len, reverse=True):
        message = message.replace(spelling, file_name)
    return message


def export_channels(
    stem: str, channels: dict[str, np.ndarray], units: dict[str, str], meta: str, fmt: str
) -> tuple[str, str, bytes | Iterator[bytes]]:
    """Named channels (``time_s`` first) in one of the export formats."""
    import io

    from engine_core import spreadsheet_safe, table_mat_bytes, write_mf4

    if fmt == "csv":

        def gen() -> Iterator[bytes]:
            names = list(channels)
            yield (",".join(spreadsheet_safe(f"{n} [{units.get(n, '-')}]") for n in names) + "\n").encode()
            for lo in range(0, len(channels["time_s"]), 20_000):
                buf = io.StringIO()
                np.savetxt(buf, np.column_stack([channels[n][lo : lo + 20_000] for n in names]), delimiter=",", fmt="%.17g")
                yield buf.getvalue().encode()

        return f"{stem}.csv", "text/csv", gen()
    if fmt == "parquet":
        import pyarrow as pa
        import pyarrow.parquet as pq

        fields = [pa.field(n, pa.float64(), metadata={"unit": units.get(n, "-")}) for n in channels]
        table = pa.Table.from_arrays(
            [pa.array(v) for v in channels.values()], schema=pa.schema(fields, metadata={"enginebench.metadata": meta})
        )
        sink = io.BytesIO()
        pq.write_table(table, sink, compression="zstd")
        return f"{stem}.parquet", "application/vnd.apache.parquet", sink.getvalue()
    if fmt == "mf4":
        with tempfile.TemporaryDirectory() as d:
            path = Path(d) / "export.mf4"
            write_mf4(path, channels, units, meta)
            return f"{stem}.mf4", "application/octet-stream", path.read_bytes()
    if fmt == "mat":
        return f"{stem}.mat", "application/x-matlab-data", table_mat_bytes(channels, units, meta)
    raise Unprocessable(f"unknown export format {fmt!r}; allowed: csv, parquet, mf4, mat", field="format")


def _parse_channels(channels: str | None, available: list[str]) -> list[str] | None:
    """The requested channel names (``None``: all), checked against the dataset's; ``time_s`` is always sent."""
    if not channels:
        return None
    names = split_channels(channels)
    unknown = [n for n in names if n not in available and n != "time_s"]
    if unknown:
        raise Unprocessable(
            f"unknown channel(s) {', '.join(unknown)}; this dataset has: {', '.join(available)}", field="channels"
        )
    return list(dict.fromkeys(n for n in names if n != "time_s"))
