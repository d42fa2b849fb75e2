"""Hostile checkpoint folders and ledgers given to ``rover-harness nightly`` and ``ledger``."""

from __future__ import annotations

import os
from pathlib import Path

import pytest


def _night(signed_run, tmp_path: Path, *extra: str) -> list[str]:
    return [
        "nightly", str(signed_run.campaign), "--checkpoints", str(tmp_path / "checkpoints"),
        "--key", str(signed_run.private_key), "--out", str(tmp_path / "night"),
        "--ledger", str(tmp_path / "night" / "ledger.jsonl"), "--executor", "inprocess",
        "--dry-run", *extra,
    ]  # fmt: skip


@pytest.mark.hostile("exit_code")
@pytest.mark.parametrize("kind", ["fifo", "link to /dev/zero"])
def test_a_special_file_among_the_checkpoints_is_an_error_not_skipped(
    signed_run, tmp_path, rover, outside, kind: str
) -> None:
    folder = tmp_path / "checkpoints"
    folder.mkdir()
    (folder / "good.zip").write_bytes(b"a checkpoint")
    if kind == "fifo":
        os.mkfifo(folder / "odd.zip")
        said = "'odd.zip': ERROR: a FIFO, not a regular file; the night certifies only regular"
    else:
        (folder / "odd.zip").symlink_to("/dev/zero")
        said = "'odd.zip': ERROR: a symbolic link (odd.zip -> /dev/zero)"
    around = outside(tmp_path / "night")
    result = rover(*_night(signed_run, tmp_path), timeout=60)
    result.clear_error(2)
    assert "2 checkpoints in" in result.out
    assert said in result.out
    assert "'good.zip' (sha256 " in result.out
    around.unchanged()


@pytest.mark.hostile("traceback")
def test_an_empty_pattern_is_a_usage_error(signed_run, tmp_path, cli) -> None:
    (tmp_path / "checkpoints").mkdir()
    result = cli(*_night(signed_run, tmp_path, "--pattern", ""))
    result.clear_error(2)
    assert "--pattern '': expected a pattern of files inside the checkpoint folder" in result.err


@pytest.mark.hostile("traceback")
def test_a_ledger_line_nested_without_end_stops_the_night_with_its_line(
    signed_run, tmp_path, cli
) -> None:
    (tmp_path / "checkpoints").mkdir()
    ledger = tmp_path / "night" / "ledger.jsonl"
    ledger.parent.mkdir()
    ledger.write_bytes(b"[" * 100_000 + b"]" * 100_000 + b"\n")
    result = cli(*_night(signed_run, tmp_path))
    result.clear_error(2)
    assert f"{ledger}:1: " in result.err
    assert "nested more than 200 levels deep" in result.err


@pytest.mark.hostile("silent")
@pytest.mark.parametrize("runs", ["/dev/zero", "missing"])
def test_ledger_runs_that_is_no_folder_is_a_usage_error(
    signed_run, tmp_path, cli, runs: str
) -> None:
    ledger = tmp_path / "ledger.jsonl"
    ledger.write_bytes(b"")
    result = cli("ledger", "list", ledger, "--key", signed_run.public_key, "--runs", runs)
    result.clear_error(2)
    assert f"argument --runs: {runs}: expected a folder" in result.err
