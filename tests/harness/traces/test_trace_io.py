"""Tests for harness/traces/_io.py: reading CSV / Parquet / NPZ, writing Parquet atomically."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from harness.errors import TraceError, TraceFileError
from harness.traces import (
    MAX_STEPS,
    PARQUET_METADATA_KEY,
    Trace,
    max_samples,
    read_parquet,
    read_traces,
    write_csv,
    write_parquet,
)


def _write(path: Path, text: str) -> Path:
    path.write_text(text, encoding="utf-8")
    return path


def test_csv_one_trace_per_file_with_uniform_time(tmp_path: Path) -> None:
    p = _write(tmp_path / "run-03.csv", "t,x,collided\n0.0,1.5,False\n0.1,2.5,True\n0.2,3,false\n")
    (tr,) = read_traces([p])
    assert tr.trace_id == "run-03"
    assert tr.dt == pytest.approx(0.1)
    assert tr.signals["x"].tolist() == [1.5, 2.5, 3.0]
    assert tr.signals["collided"].tolist() == [0.0, 1.0, 0.0]
    assert tr.signals["t"].tolist() == [0.0, 0.1, 0.2]
    assert tr.meta["source"] == "run-03.csv"


def test_csv_non_uniform_time_gives_no_dt_and_says_why(tmp_path: Path) -> None:
    p = _write(tmp_path / "a.csv", "t,x\n0,1\n0.1,1\n0.5,1\n")
    (tr,) = read_traces([p])
    assert tr.dt is None
    assert "not uniformly spaced" in str(tr.meta["dt_note"])


def test_csv_table_split_by_trace_id_keeps_first_appearance_order(tmp_path: Path) -> None:
    p = _write(
        tmp_path / "all.csv",
        "trace_id,t,x\nb,0,1\na,0,10\nb,1,2\na,1,20\nb,2,3\n",
    )
    traces = read_traces([p])
    assert [t.trace_id for t in traces] == ["b", "a"]
    assert traces[0].signals["x"].tolist() == [1.0, 2.0, 3.0]
    assert traces[1].signals["x"].tolist() == [10.0, 20.0]
    assert traces[0].dt == 1.0
    assert "trace_id" not in traces[0].signals


def test_csv_bad_cell_names_file_line_and_column(tmp_path: Path) -> None:
    p = _write(tmp_path / "bad.csv", "t,x,y\n0,1,2\n1,oops,3\n")
    with pytest.raises(TraceFileError, match=r"bad\.csv:3: column 'x' \(column 2\).*'oops'"):
        read_traces([p])


def test_csv_ragged_row_and_empty_file(tmp_path: Path) -> None:
    with pytest.raises(TraceFileError, match=r"r\.csv:3: expected 2 columns.*found 3"):
        read_traces([_write(tmp_path / "r.csv", "t,x\n0,1\n1,2,3\n")])
    with pytest.raises(TraceFileError, match="empty CSV"):
        read_traces([_write(tmp_path / "e.csv", "")])
    with pytest.raises(TraceFileError, match="no data rows"):
        read_traces([_write(tmp_path / "h.csv", "t,x\n")])
    with pytest.raises(TraceFileError, match="duplicated: x"):
        read_traces([_write(tmp_path / "d.csv", "x,x\n1,2\n")])


def test_missing_file_unknown_suffix_and_duplicate_ids(tmp_path: Path) -> None:
    with pytest.raises(TraceFileError, match="no such trace file"):
        read_traces([tmp_path / "nope.csv"])
    with pytest.raises(TraceFileError, match=r"unsupported trace file type '\.txt'"):
        read_traces([_write(tmp_path / "x.txt", "t\n0\n")])
    a = _write(tmp_path / "one.csv", "trace_id,x\nk,1\n")
    b = _write(tmp_path / "two.csv", "trace_id,x\nk,2\n")
    with pytest.raises(TraceFileError, match=r"trace id 'k' was already read from .*one\.csv"):
        read_traces([a, b])


def test_npz_with_dt_and_booleans(tmp_path: Path) -> None:
    p = tmp_path / "n.npz"
    np.savez(p, x=np.arange(4.0), hit=np.array([0, 1, 1, 0], dtype=bool), dt=np.float64(0.05))
    (tr,) = read_traces([p])
    assert tr.trace_id == "n"
    assert tr.dt == 0.05
    assert tr.signals["hit"].tolist() == [0.0, 1.0, 1.0, 0.0]


def test_npz_non_numeric_column_is_named(tmp_path: Path) -> None:
    p = tmp_path / "s.npz"
    np.savez(p, x=np.arange(2.0), label=np.array(["a", "b"]))
    with pytest.raises(TraceFileError, match=r"column 'label' must be numeric"):
        read_traces([p])


def test_parquet_round_trip_keeps_everything(tmp_path: Path) -> None:
    tr = Trace(
        "rollout-000007",
        {"t": [0.0, 0.1, 0.2], "speed": [1.0, np.nan, 3.0]},
        dt=0.1,
        units={"speed": "m/s", "t": "s"},
        meta={"seed": 7, "backend": "pybullet/turtlebot3-nav", "ok": True, "note": None},
    )
    out = tmp_path / "sub" / "r.parquet"
    write_parquet(tr, out)
    back = read_parquet(out)
    assert back.trace_id == "rollout-000007"
    assert back.digest() == tr.digest()
    assert dict(back.units) == {"speed": "m/s", "t": "s"}
    assert dict(back.meta) == dict(tr.meta)
    assert [p.name for p in out.parent.iterdir()] == ["r.parquet"]  # no temp file left
    (via_reader,) = read_traces([out])
    assert via_reader.digest() == tr.digest()
    schema = pq.read_schema(out)
    doc = json.loads(schema.metadata[PARQUET_METADATA_KEY])
    assert doc["version"] == 3
    # the time column first, each column's unit as its field metadata
    assert schema.names == ["t", "speed"]
    assert schema.field("speed").metadata == {b"unit": b"m/s"}
    assert schema.field("t").metadata == {b"unit": b"s"}


def test_parquet_version_1_files_still_read(tmp_path: Path) -> None:
    doc = json.dumps({"version": 1, "trace_id": "old", "dt": 0.5, "units": {"x": "m"}})
    table = pa.table({"x": [1.0, 2.0]}).replace_schema_metadata({PARQUET_METADATA_KEY: doc})
    pq.write_table(table, tmp_path / "v1.parquet")
    back = read_parquet(tmp_path / "v1.parquet")
    assert (back.trace_id, back.dt, dict(back.units)) == ("old", 0.5, {"x": "m"})


def test_parquet_unknown_version_is_rejected(tmp_path: Path) -> None:
    doc = json.dumps({"version": 4, "trace_id": "x", "dt": None})
    table = pa.table({"x": [1.0]}).replace_schema_metadata({PARQUET_METADATA_KEY: doc})
    pq.write_table(table, tmp_path / "v4.parquet")
    with pytest.raises(
        TraceFileError, match=r"format version 4 is not supported.*versions 1, 2, 3"
    ):
        read_parquet(tmp_path / "v4.parquet")


def test_scenario_parameters_are_structured_metadata(tmp_path: Path) -> None:
    """Version 3 keeps the parameters as a JSON object of their own, lists as lists."""
    params = {"goal": (1.5, -0.25), "obstacles": 3, "map": "maze", "mirror": True}
    tr = Trace("rollout-00001", {"t": [0.0, 0.1], "x": [1.0, 2.0]}, dt=0.1, params=params)
    write_parquet(tr, tmp_path / "r.parquet")
    doc = json.loads(pq.read_schema(tmp_path / "r.parquet").metadata[PARQUET_METADATA_KEY])
    assert doc["params"] == {"goal": [1.5, -0.25], "obstacles": 3, "map": "maze", "mirror": True}
    assert "params" not in doc["meta"]
    back = read_parquet(tmp_path / "r.parquet")
    assert dict(back.params) == params
    assert back == tr
    assert Trace("a", {"x": [0.0]}, params={"goal": [1, 2]}).params["goal"] == (1, 2)
    with pytest.raises(TraceError, match=r"params\['bad'\] must be .* found dict"):
        Trace("a", {"x": [0.0]}, params={"bad": {"nested": 1}})


@pytest.mark.parametrize("version", [1, 2])
def test_older_traces_keep_their_parameters_as_json_text_in_meta(
    tmp_path: Path, version: int
) -> None:
    """Versions 1 and 2 wrote ``meta["params"]`` as JSON text: read into ``params``."""
    meta = {"seed": 7, "params": json.dumps({"goal": [1.5, -0.25], "obstacles": 3})}
    doc = json.dumps({"version": version, "trace_id": "old", "dt": 0.1, "meta": meta})
    table = pa.table({"x": [1.0, 2.0]}).replace_schema_metadata({PARQUET_METADATA_KEY: doc})
    pq.write_table(table, tmp_path / "old.parquet")
    back = read_parquet(tmp_path / "old.parquet")
    assert dict(back.params) == {"goal": (1.5, -0.25), "obstacles": 3}
    assert dict(back.meta) == {"seed": 7}
    meta["params"] = "[1, 2]"
    doc = json.dumps({"version": version, "trace_id": "old", "dt": 0.1, "meta": meta})
    table = table.replace_schema_metadata({PARQUET_METADATA_KEY: doc})
    pq.write_table(table, tmp_path / "bad.parquet")
    with pytest.raises(
        TraceFileError, match=r"bad.parquet: meta\['params'\] must be a JSON object"
    ):
        read_parquet(tmp_path / "bad.parquet")


def test_a_csv_with_a_byte_order_mark_reads_its_first_column(tmp_path: Path) -> None:
    path = tmp_path / "bom.csv"
    path.write_bytes("\ufefft,x\n0.0,1\n0.1,2\n".encode())
    (tr,) = read_traces([path])
    assert sorted(tr.signals) == ["t", "x"]
    assert tr.dt == 0.1


@pytest.mark.parametrize(
    ("times", "fragment"),
    [
        ("0.0 0.1 0.05", "sample 2 (0.05) follows sample 1 (0.1)"),
        ("0.0 0.1 0.1", "sample 2 (0.1) follows sample 1 (0.1)"),
        ("0.0 nan 0.2", "not finite at sample 1"),
    ],
)
def test_a_time_column_that_does_not_increase_is_refused(
    tmp_path: Path, times: str, fragment: str
) -> None:
    path = tmp_path / "back.csv"
    path.write_text("t,x\n" + "".join(f"{t},1\n" for t in times.split()))
    with pytest.raises(TraceFileError, match=r"must increase strictly|not finite") as err:
        read_traces([path])
    assert fragment in str(err.value)
    assert "back.csv" in str(err.value)


def test_an_unknown_time_column_names_the_columns(tmp_path: Path) -> None:
    path = tmp_path / "c.csv"
    path.write_text("time,x\n0.0,1\n0.1,2\n")
    with pytest.raises(TraceFileError, match=r"no time column 'stamp'; the columns are time, x"):
        read_traces([path], time_column="stamp")
    (tr,) = read_traces([path], time_column="time")
    assert tr.dt == 0.1
    (untimed,) = read_traces([path])  # no "t": no dt, no error
    assert untimed.dt is None


def test_plain_parquet_table_and_bad_columns(tmp_path: Path) -> None:
    pq.write_table(
        pa.table({"trace_id": ["a", "a", "b"], "t": [0.0, 0.5, 0.0], "ok": [True, False, True]}),
        tmp_path / "plain.parquet",
    )
    a, b = read_traces([tmp_path / "plain.parquet"])
    assert (a.trace_id, a.dt, a.signals["ok"].tolist()) == ("a", 0.5, [1.0, 0.0])
    assert (b.trace_id, len(b)) == ("b", 1)
    with pytest.raises(TraceFileError, match="not a rover trace"):
        read_parquet(tmp_path / "plain.parquet")
    pq.write_table(pa.table({"x": ["u", "v"]}), tmp_path / "str.parquet")
    with pytest.raises(TraceFileError, match=r"column 'x' must be numeric.*string"):
        read_traces([tmp_path / "str.parquet"])
    (tmp_path / "junk.parquet").write_bytes(b"not parquet")
    with pytest.raises(TraceFileError, match=r"junk\.parquet: cannot read Parquet"):
        read_traces([tmp_path / "junk.parquet"])


def test_write_csv_round_trips_exactly(tmp_path: Path) -> None:
    tr = Trace("c", {"t": [0.0, 0.1, 0.2], "x": [1 / 3, -2.5e-9, 7.0]}, dt=0.1)
    write_csv(tr, tmp_path / "c.csv", columns=["t"])
    assert (tmp_path / "c.csv").read_text().splitlines()[0] == "t,x"
    (back,) = read_traces([tmp_path / "c.csv"])
    assert back.digest() == tr.digest()


def _trace(samples: int, signals: int = 2) -> Trace:
    t = np.arange(samples) * 0.1
    columns = {"t": t, **{f"s{i}": np.zeros(samples) for i in range(signals)}}
    return Trace("rollout-00000", columns, dt=0.1)


def test_a_trace_with_more_rows_than_its_campaign_records_is_refused_before_decoding(
    tmp_path: Path,
) -> None:
    path = tmp_path / "rollout-00000.parquet"
    write_parquet(_trace(801), path)
    assert len(read_parquet(path, samples=801)) == 801  # max_steps 800, + the reset sample
    with pytest.raises(TraceFileError, match=r"declares 801 rows, more than the 800 samples"):
        read_parquet(path, samples=800)
    with pytest.raises(TraceFileError, match=r"declares 801 rows, more than the 800 samples"):
        read_parquet(path, path.read_bytes(), samples=800)  # bytes read by the caller


def test_max_samples_is_the_campaigns_max_steps_plus_one_else_the_harness_ceiling() -> None:
    assert max_samples({"max_steps": 800}) == 801
    for params in ({}, {"max_steps": 10**13}, {"max_steps": True}, {"max_steps": "800"}):
        assert max_samples(params) == MAX_STEPS + 1


def test_a_trace_whose_columns_decode_past_the_cap_is_refused(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import harness.traces._io as trace_io

    path = tmp_path / "rollout-00000.parquet"
    write_parquet(_trace(1000, signals=9), path)  # 10 float64 columns: 80,000 bytes decoded
    decoded = sum(
        pq.ParquetFile(path).metadata.row_group(0).column(c).total_uncompressed_size
        for c in range(10)
    )
    monkeypatch.setattr(trace_io, "MAX_DECODED_TRACE_BYTES", decoded - 1)
    with pytest.raises(TraceFileError, match=rf"decode to {decoded} bytes, more than the"):
        read_parquet(path)
    monkeypatch.setattr(trace_io, "MAX_DECODED_TRACE_BYTES", decoded)
    assert len(read_parquet(path)) == 1000


def test_a_plain_parquet_table_is_read_within_the_harness_ceiling(tmp_path: Path) -> None:
    path = tmp_path / "big.parquet"
    pq.write_table(pa.table({"t": pa.array(np.zeros(MAX_STEPS + 2))}), path, compression="zstd")
    with pytest.raises(TraceFileError, match=rf"declares {MAX_STEPS + 2} rows"):
        read_traces([path])
