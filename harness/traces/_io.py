"""Read traces from CSV, Parquet and NPZ files; write them to Parquet and CSV atomically.

Supported inputs (see ``docs/trace-formats.md``):

* **CSV** with a header row: one file per trace (trace id = file stem) or one table with a
  trace-id column (split by it, in order of first appearance).
* **Parquet**: files written by :func:`write_parquet` (``rover.trace`` schema metadata, a
  version in ``READABLE_VERSIONS``; others are rejected), or a plain table laid out like the CSV.
* **NPZ** (``numpy.savez``): one 1-D array per signal, an optional 0-d ``dt``, an optional
  string array in the trace-id column.

The sampling period ``dt`` is inferred from the time column when its steps are uniform (else it
is ``None``); the time column stays a signal, so formulas may use it.
"""

from __future__ import annotations

import csv
import json
import math
import os
from collections.abc import Callable, Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from harness._files import MAX_TRACE_BYTES, atomic_write, check_regular, load_json, read_regular
from harness.errors import TraceError, TraceFileError
from harness.traces._trace import MetaValue, Trace

__all__ = [
    "MAX_DECODED_TRACE_BYTES",
    "MAX_STEPS",
    "PARQUET_FORMAT_VERSION",
    "PARQUET_METADATA_KEY",
    "READABLE_VERSIONS",
    "TIME_COLUMN",
    "UNIT_FIELD_KEY",
    "column_order",
    "infer_dt",
    "max_samples",
    "parquet_bytes",
    "read_parquet",
    "read_traces",
    "write_csv",
    "write_parquet",
]

#: Most steps a rollout may take, whatever its backend (a campaign's ``scenario.params.max_steps``
#: is refused above it): a trace holds at most ``MAX_STEPS + 1`` samples (the reset's, then one a
#: step). 10^6 steps are 28 hours at 0.1 s.
MAX_STEPS = 1_000_000
#: Most bytes the columns of one Parquet trace may decode to, as its footer declares them (10^6
#: samples of 64 float64 signals).
MAX_DECODED_TRACE_BYTES = 512 << 20

#: Key of the JSON document in the Parquet schema metadata that makes a file a rover trace.
PARQUET_METADATA_KEY = b"rover.trace"
#: Version of that document written now; readers accept the versions in READABLE_VERSIONS.
#: Version 2: the time column comes first and every column carries its unit as field metadata.
#: Version 3: the scenario parameters are a JSON object of their own (``params``), no longer a
#: JSON string inside ``meta["params"]``; versions 1 and 2 are read into the same ``params``.
PARQUET_FORMAT_VERSION = 3
READABLE_VERSIONS = (1, 2, 3)
#: Field-metadata key of a column's unit (Parquet format version 2).
UNIT_FIELD_KEY = b"unit"
#: The time column's name when a reader or writer is not told otherwise.
TIME_COLUMN = "t"

_TRUE = frozenset({"true", "True", "TRUE"})
_FALSE = frozenset({"false", "False", "FALSE"})

Columns = dict[str, npt.NDArray[np.float64]]


def infer_dt(t: npt.NDArray[np.float64], *, rel_tol: float = 1e-6) -> float | None:
    """The sampling period of time stamps ``t`` when the steps are uniform, else ``None``.

    >>> infer_dt(np.array([0.0, 0.1, 0.2, 0.3]))
    0.1
    >>> infer_dt(np.array([0.0, 0.1, 0.3])) is None
    True
    """
    if t.shape[0] < 2 or not np.all(np.isfinite(t)):
        return None
    steps = np.diff(t)
    step = float((t[-1] - t[0]) / (t.shape[0] - 1))
    if step <= 0.0 or np.any(steps <= 0.0):
        return None
    if float(np.max(np.abs(steps - step))) > rel_tol * step:
        return None
    return float(round(step, 12))


def read_traces(
    paths: Iterable[str | os.PathLike[str]],
    *,
    id_column: str = "trace_id",
    time_column: str | None = None,
) -> list[Trace]:
    """Read every trace in ``paths`` (CSV, Parquet or NPZ, by file extension).

    Args:
        paths: trace files; each holds one trace, or several split by ``id_column``.
        id_column: name of the column holding trace ids in multi-trace tables.
        time_column: the time column, used to infer ``dt`` and checked to increase strictly;
            ``None`` means ``t`` when a file has it. A name given explicitly must exist.

    Returns:
        The traces, file by file, each file's traces in order of first appearance.

    Raises:
        TraceFileError: a file is missing, unreadable, malformed, or two traces share an id.
    """
    traces: list[Trace] = []
    seen: dict[str, Path] = {}
    for raw in paths:
        path = Path(raw)
        for trace in _read_one(path, id_column=id_column, time_column=time_column):
            if time_column is not None and time_column not in trace.signals:
                raise TraceFileError(
                    f"{path}: no time column {time_column!r}; the columns are "
                    + ", ".join(sorted(trace.signals))
                )
            if trace.trace_id in seen:
                raise TraceFileError(
                    f"{path}: trace id {trace.trace_id!r} was already read from "
                    f"{seen[trace.trace_id]}; trace ids must be unique"
                )
            seen[trace.trace_id] = path
            traces.append(trace)
    return traces


def _read_one(path: Path, *, id_column: str, time_column: str | None) -> list[Trace]:
    readers: dict[str, Callable[[Path, str, str], list[Trace]]] = {
        ".csv": _read_csv,
        ".parquet": _read_parquet_any,
        ".pq": _read_parquet_any,
        ".npz": _read_npz,
    }
    reader = readers.get(path.suffix.lower())
    if reader is None:
        raise TraceFileError(
            f"{path}: unsupported trace file type {path.suffix!r}; expected one of "
            + ", ".join(sorted(readers))
        )
    _check_trace_file(path)
    try:
        return reader(path, id_column, time_column or TIME_COLUMN)
    except TraceFileError:
        raise
    except TraceError as err:
        raise TraceFileError(f"{path}: {err}") from err


def _check_trace_file(path: Path) -> None:
    """Refuse a missing trace file, a non-regular one (a FIFO, ``/dev/zero``) or a huge one."""
    try:
        check_regular(path, max_bytes=MAX_TRACE_BYTES, what="a trace file")
    except FileNotFoundError as err:
        raise TraceFileError(f"{path}: no such trace file") from err
    except OSError as err:
        raise TraceFileError(f"{path}: {err.strerror or err}") from err


# --- CSV ---------------------------------------------------------------------------------------


def _parse_cell(cell: str) -> float:
    text = cell.strip()
    if text in _TRUE:
        return 1.0
    if text in _FALSE:
        return 0.0
    return float(text)


def _read_csv(path: Path, id_column: str, time_column: str) -> list[Trace]:
    try:
        with path.open(newline="", encoding="utf-8-sig") as fh:  # a BOM is not a column name
            rows = list(csv.reader(fh))
    except (OSError, UnicodeDecodeError, csv.Error) as err:
        raise TraceFileError(f"{path}: cannot read CSV: {err}") from err
    if not rows or not any(c.strip() for c in rows[0]):
        raise TraceFileError(f"{path}: empty CSV file; expected a header row of signal names")
    header = [c.strip() for c in rows[0]]
    dupes = sorted({h for h in header if header.count(h) > 1})
    if dupes or "" in header:
        raise TraceFileError(
            f"{path}:1: header must name every column once; "
            + (f"duplicated: {', '.join(dupes)}" if dupes else "found an empty column name")
        )
    body = [(n, r) for n, r in enumerate(rows[1:], start=2) if any(c.strip() for c in r)]
    if not body:
        raise TraceFileError(f"{path}: no data rows after the header")
    id_idx = header.index(id_column) if id_column in header else None
    ids: list[str] = []
    data = np.empty((len(body), len(header)), dtype=np.float64)
    for r, (line, row) in enumerate(body):
        if len(row) != len(header):
            raise TraceFileError(
                f"{path}:{line}: expected {len(header)} columns as in the header, found {len(row)}"
            )
        for c, cell in enumerate(row):
            if c == id_idx:
                ids.append(cell.strip())
                data[r, c] = 0.0
                continue
            try:
                data[r, c] = _parse_cell(cell)
            except ValueError as err:
                raise TraceFileError(
                    f"{path}:{line}: column {header[c]!r} (column {c + 1}) must be a number or "
                    f"True/False, found {cell!r}"
                ) from err
    columns = {h: data[:, c] for c, h in enumerate(header) if c != id_idx}
    return _build(path, columns, ids if id_idx is not None else None, time_column)


# --- tables -> traces --------------------------------------------------------------------------


def _build(
    path: Path,
    columns: Columns,
    ids: Sequence[str] | None,
    time_column: str,
    *,
    dt: float | None = None,
) -> list[Trace]:
    if not columns:
        raise TraceFileError(f"{path}: no signal columns")
    if ids is None:
        return [_make(path, path.stem, columns, time_column, dt)]
    order: dict[str, list[int]] = {}
    for i, tid in enumerate(ids):
        if not tid:
            raise TraceFileError(f"{path}: row {i + 1} of the data has an empty trace id")
        order.setdefault(tid, []).append(i)
    return [
        _make(path, tid, {k: v[idx] for k, v in columns.items()}, time_column, dt)
        for tid, idx in ((t, np.asarray(rows)) for t, rows in order.items())
    ]


def _check_time(path: Path, trace_id: str, t: npt.NDArray[np.float64], name: str) -> None:
    """Time must be finite and strictly increasing: a sample's place in the trace is its time."""
    bad = np.flatnonzero(~np.isfinite(t))
    if bad.size:
        raise TraceFileError(
            f"{path}: trace {trace_id!r}: time column {name!r} is not finite at sample "
            f"{int(bad[0])} ({float(t[bad[0]])!r})"
        )
    back = np.flatnonzero(np.diff(t) <= 0.0)
    if back.size:
        i = int(back[0]) + 1
        raise TraceFileError(
            f"{path}: trace {trace_id!r}: time column {name!r} must increase strictly, but "
            f"sample {i} ({float(t[i])!r}) follows sample {i - 1} ({float(t[i - 1])!r})"
        )


def _make(path: Path, trace_id: str, columns: Columns, time_column: str, dt: float | None) -> Trace:
    meta: dict[str, MetaValue] = {"source": path.name}
    if time_column in columns:
        _check_time(path, trace_id, columns[time_column], time_column)
        if dt is None:
            dt = infer_dt(columns[time_column])
        if dt is None:
            meta["dt_note"] = f"time column {time_column!r} is not uniformly spaced; dt unknown"
    return Trace(trace_id, columns, dt=dt, meta=meta)


# --- NPZ ---------------------------------------------------------------------------------------


def _read_npz(path: Path, id_column: str, time_column: str) -> list[Trace]:
    try:
        with np.load(path, allow_pickle=False) as npz:
            arrays = {k: npz[k] for k in npz.files}
    except (OSError, ValueError, EOFError) as err:
        raise TraceFileError(f"{path}: cannot read NPZ: {err}") from err
    dt: float | None = None
    ids: list[str] | None = None
    columns: Columns = {}
    for name, arr in arrays.items():
        if name == "dt" and arr.ndim == 0:
            dt = float(arr)
        elif name == id_column:
            ids = [str(x) for x in arr.tolist()]
        elif arr.ndim != 1:
            raise TraceFileError(f"{path}: array {name!r} must be 1-D, found shape {arr.shape}")
        elif arr.dtype.kind in "biuf":
            columns[name] = arr.astype(np.float64)
        else:
            raise TraceFileError(
                f"{path}: column {name!r} must be numeric or boolean, found dtype {arr.dtype}"
            )
    return _build(path, columns, ids, time_column, dt=dt)


# --- Parquet -----------------------------------------------------------------------------------


def _pyarrow() -> tuple[Any, Any]:
    import pyarrow as pa
    import pyarrow.parquet as pq

    return pa, pq


def max_samples(params: Mapping[str, object]) -> int:
    """The most samples a trace of a rollout with scenario parameters ``params`` holds: its
    ``max_steps`` + 1 when it states one (an integer in ``1..MAX_STEPS``), else ``MAX_STEPS`` + 1.

    >>> max_samples({"max_steps": 800}), max_samples({}) == MAX_STEPS + 1
    (801, True)
    """
    steps = params.get("max_steps")
    if isinstance(steps, int) and not isinstance(steps, bool) and 1 <= steps <= MAX_STEPS:
        return steps + 1
    return MAX_STEPS + 1


def _check_footer(path: Path, footer: Any, *, samples: int) -> None:
    """Refuse a Parquet file whose footer (``ParquetFile.metadata``, read without decoding any
    column) declares more than ``samples`` rows, or columns that decode to more than
    :data:`MAX_DECODED_TRACE_BYTES`.

    Raises:
        TraceFileError: naming ``path``, the limit and what the footer declares.
    """
    if footer.num_rows > samples:
        raise TraceFileError(
            f"{path}: the file declares {footer.num_rows} rows, more than the {samples} samples "
            f"a rollout of its campaign can record (max_steps + 1); it is not read"
        )
    decoded = 0
    for g in range(footer.num_row_groups):
        group = footer.row_group(g)
        if group.num_rows > samples:
            raise TraceFileError(
                f"{path}: row group {g} declares {group.num_rows} rows, more than the {samples} "
                "samples a rollout of its campaign can record; it is not read"
            )
        decoded += sum(group.column(c).total_uncompressed_size for c in range(group.num_columns))
    if decoded > MAX_DECODED_TRACE_BYTES:
        raise TraceFileError(
            f"{path}: its columns decode to {decoded} bytes, more than the "
            f"{MAX_DECODED_TRACE_BYTES} a trace may take; it is not read"
        )


def _parquet_table(path: Path, data: bytes | None = None, *, samples: int) -> Any:
    """The table of a Parquet file (or of its bytes ``data``, read already by the caller),
    decoded only once its footer is within ``samples`` rows (:func:`_check_footer`).

    Read from memory on this thread: ``ParquetFile.read`` skips the dataset layer of
    ``read_table``, and Arrow's reader threads on an in-memory buffer can abort the
    interpreter at exit.
    """
    pa, pq = _pyarrow()
    try:
        if data is None:
            data = read_regular(path, max_bytes=MAX_TRACE_BYTES)
        parquet = pq.ParquetFile(pa.BufferReader(data))
        _check_footer(path, parquet.metadata, samples=samples)
        return parquet.read(use_threads=False)
    except (OSError, pa.ArrowException) as err:
        raise TraceFileError(f"{path}: cannot read Parquet: {err}") from err


def _read_parquet_any(path: Path, id_column: str, time_column: str) -> list[Trace]:
    table = _parquet_table(path, samples=MAX_STEPS + 1)
    metadata = table.schema.metadata or {}
    if PARQUET_METADATA_KEY in metadata:
        return [_rover_trace(path, table, metadata[PARQUET_METADATA_KEY])]
    ids: list[str] | None = None
    columns: Columns = {}
    for name, col in zip(table.column_names, table.columns, strict=True):
        if name == id_column:
            ids = [str(x) for x in col.to_pylist()]
        else:
            columns[name] = _numeric_column(path, name, col)
    return _build(path, columns, ids, time_column)


def _numeric_column(path: Path, name: str, col: Any) -> npt.NDArray[np.float64]:
    pa, _ = _pyarrow()
    typ = col.type
    if not (pa.types.is_integer(typ) or pa.types.is_floating(typ) or pa.types.is_boolean(typ)):
        raise TraceFileError(
            f"{path}: column {name!r} must be numeric or boolean, found Arrow type {typ}"
        )
    if col.null_count:
        raise TraceFileError(f"{path}: column {name!r} has {col.null_count} null value(s)")
    return np.asarray(col.to_numpy(), dtype=np.float64)


def _rover_trace(path: Path, table: Any, raw: bytes) -> Trace:
    try:
        doc = load_json(raw)
    except (ValueError, UnicodeDecodeError) as err:
        raise TraceFileError(f"{path}: rover.trace metadata is not valid JSON: {err}") from err
    if not isinstance(doc, dict):
        raise TraceFileError(f"{path}: rover.trace metadata must be a JSON object")
    version = doc.get("version")
    if version not in READABLE_VERSIONS or isinstance(version, bool):
        raise TraceFileError(
            f"{path}: rover.trace format version {version!r} is not supported; this reader "
            f"supports versions {', '.join(map(str, READABLE_VERSIONS))}"
        )
    try:
        trace_id = str(doc["trace_id"])
        dt = None if doc.get("dt") is None else float(doc["dt"])
        units = {str(k): str(v) for k, v in dict(doc.get("units") or {}).items()}
        meta = dict(doc.get("meta") or {})
        params = dict(doc.get("params") or {}) if version >= 3 else _params_in_meta(path, meta)
    except (KeyError, TypeError, ValueError) as err:
        raise TraceFileError(f"{path}: malformed rover.trace metadata: {err!r}") from err
    columns = {
        name: _numeric_column(path, name, col)
        for name, col in zip(table.column_names, table.columns, strict=True)
    }
    return Trace(trace_id, columns, dt=dt, units=units, meta=meta, params=params)


def _params_in_meta(path: Path, meta: dict[str, Any]) -> dict[str, Any]:
    """Versions 1 and 2 kept the scenario parameters as a JSON string in ``meta["params"]``:
    taken out of ``meta`` into the trace's ``params``."""
    raw = meta.pop("params", None)
    if raw is None:
        return {}
    try:
        params = load_json(raw) if isinstance(raw, str) else None
    except ValueError:
        params = None
    if not isinstance(params, dict):
        raise TraceFileError(
            f"{path}: meta['params'] must be a JSON object as a string (format version 1 or "
            f"2), found {raw!r:.60}"
        )
    return params


def read_parquet(
    path: str | os.PathLike[str], data: bytes | None = None, *, samples: int = MAX_STEPS + 1
) -> Trace:
    """Read one trace written by :func:`write_parquet` (a version in ``READABLE_VERSIONS``).

    ``data``: the file's bytes when the caller already read them (to hash exactly what it
    parses); ``path`` then only names them in messages. ``samples``: the most rows the trace
    may hold (:func:`max_samples` of its campaign's scenario); the file's size
    (``MAX_TRACE_BYTES``), its rows and its decoded size are checked before a column is decoded.

    Raises:
        TraceFileError: the file is unreadable, too large, is not a rover trace, or has another
            version.
    """
    p = Path(path)
    if data is None:
        _check_trace_file(p)
    elif len(data) > MAX_TRACE_BYTES:
        raise TraceFileError(f"{p}: {len(data)} bytes, more than the {MAX_TRACE_BYTES} of a trace")
    table = _parquet_table(p, data, samples=samples)
    metadata = table.schema.metadata or {}
    if PARQUET_METADATA_KEY not in metadata:
        raise TraceFileError(
            f"{p}: not a rover trace (no {PARQUET_METADATA_KEY.decode()!r} schema metadata); "
            "use read_traces() for plain tables"
        )
    try:
        return _rover_trace(p, table, metadata[PARQUET_METADATA_KEY])
    except TraceFileError:
        raise
    except TraceError as err:
        raise TraceFileError(f"{p}: {err}") from err


def _atomic_write(path: Path, write: Callable[[Path], None]) -> None:
    """:func:`harness._files.atomic_write`, creating the folder first."""
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write(path, write)


def _metadata_doc(trace: Trace) -> dict[str, object]:
    meta: dict[str, MetaValue] = {}
    for k, v in trace.meta.items():
        meta[k] = None if isinstance(v, float) and not math.isfinite(v) else v
    return {
        "version": PARQUET_FORMAT_VERSION,
        "trace_id": trace.trace_id,
        "dt": trace.dt,
        "units": dict(trace.units),
        "meta": meta,
        "params": {k: list(v) if isinstance(v, tuple) else v for k, v in trace.params.items()},
    }


def column_order(names: Iterable[str], time_column: str = TIME_COLUMN) -> list[str]:
    """The time column first, then the other signals in sorted order.

    >>> column_order(["y", "t", "x"])
    ['t', 'x', 'y']
    """
    rest = sorted(n for n in names if n != time_column)
    return [time_column, *rest] if time_column in names else rest


def write_parquet(trace: Trace, path: str | os.PathLike[str]) -> None:
    """Write ``trace`` to ``path`` as Parquet, atomically (no partial file is ever visible).

    One float64 column per signal, the time column ``t`` first and the others in sorted order,
    each with its unit as field metadata; id, dt, units and meta go into the schema metadata
    under ``rover.trace`` (``PARQUET_FORMAT_VERSION``, see ``docs/trace-formats.md``).
    """
    _, pq = _pyarrow()
    table = _table(trace)
    _atomic_write(Path(path), lambda tmp: pq.write_table(table, tmp))


def parquet_bytes(trace: Trace) -> bytes:
    """The bytes :func:`write_parquet` writes for ``trace`` (for a writer that places them
    itself, such as a run folder's)."""
    pa, pq = _pyarrow()
    sink = pa.BufferOutputStream()
    pq.write_table(_table(trace), sink)
    return bytes(sink.getvalue().to_pybytes())


def _table(trace: Trace) -> Any:
    pa, _ = _pyarrow()
    names = column_order(list(trace.signals))
    doc = json.dumps(_metadata_doc(trace), sort_keys=True, allow_nan=False).encode("utf-8")
    fields = [
        pa.field(
            n,
            pa.float64(),
            nullable=False,
            metadata={UNIT_FIELD_KEY: trace.units[n].encode()} if n in trace.units else None,
        )
        for n in names
    ]
    schema = pa.schema(fields, metadata={PARQUET_METADATA_KEY: doc})
    return pa.table([pa.array(trace.signals[n], type=pa.float64()) for n in names], schema=schema)


def write_csv(trace: Trace, path: str | os.PathLike[str], *, columns: Sequence[str] = ()) -> None:
    """Write ``trace`` as a one-trace CSV (header + rows), atomically.

    Args:
        trace: the trace to write.
        path: destination; the trace id is *not* stored (it is the file stem when read back).
        columns: column order; signals not listed follow (the time column first, then sorted).
    """
    order = [c for c in columns if c in trace.signals]
    order += [c for c in column_order(list(trace.signals)) if c not in order]
    data = np.column_stack([trace.signals[c] for c in order])

    def write(tmp: Path) -> None:
        with tmp.open("w", newline="", encoding="utf-8") as fh:
            out = csv.writer(fh, lineterminator="\n")
            out.writerow(order)
            out.writerows([[repr(float(x)) for x in row] for row in data])

    _atomic_write(Path(path), write)
