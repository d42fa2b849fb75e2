"""Traces: the :class:`Trace` value and its file formats (CSV, Parquet, NPZ).

A trace is one rollout as named float64 signals on a common time base; ``digest()`` identifies
its data for provenance. See ``docs/trace-formats.md`` for the on-disk formats.
"""

from harness.traces._io import (
    MAX_DECODED_TRACE_BYTES,
    MAX_STEPS,
    PARQUET_FORMAT_VERSION,
    PARQUET_METADATA_KEY,
    READABLE_VERSIONS,
    TIME_COLUMN,
    UNIT_FIELD_KEY,
    column_order,
    infer_dt,
    max_samples,
    parquet_bytes,
    read_parquet,
    read_traces,
    write_csv,
    write_parquet,
)
from harness.traces._trace import DIGEST_DOMAIN, MetaValue, ParamValue, Trace

__all__ = [
    "DIGEST_DOMAIN",
    "MAX_DECODED_TRACE_BYTES",
    "MAX_STEPS",
    "PARQUET_FORMAT_VERSION",
    "PARQUET_METADATA_KEY",
    "READABLE_VERSIONS",
    "TIME_COLUMN",
    "UNIT_FIELD_KEY",
    "MetaValue",
    "ParamValue",
    "Trace",
    "column_order",
    "infer_dt",
    "max_samples",
    "parquet_bytes",
    "read_parquet",
    "read_traces",
    "write_csv",
    "write_parquet",
]
