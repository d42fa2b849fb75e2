"""Hostile ``--record`` targets given to ``rover-harness replay``."""

from __future__ import annotations

import os

import pytest


@pytest.mark.hostile("silent")
def test_a_record_that_is_not_parquet_is_refused(signed_run, tmp_path, cli, outside) -> None:
    around = outside()
    result = cli("replay", signed_run.folder, "0", "--record", tmp_path / "x.csv")
    result.clear_error(2)
    assert "x.csv: the replayed trace is written as Parquet; expected a path ending in" in (
        result.err
    )
    around.unchanged()


@pytest.mark.hostile("outside_write")
def test_a_device_is_never_recorded_over(signed_run, cli) -> None:
    before = os.stat("/dev/full")
    result = cli("replay", signed_run.folder, "0", "--record", "/dev/full")
    result.clear_error(2)
    assert "--record /dev/full" in result.err
    assert os.stat("/dev/full").st_rdev == before.st_rdev


@pytest.mark.hostile("outside_write")
@pytest.mark.parametrize("kind", ["link to /dev/full", "fifo"])
def test_a_special_file_named_like_parquet_is_left_as_it_was(
    signed_run, tmp_path, cli, outside, kind: str
) -> None:
    target = tmp_path / "trace.parquet"
    if kind == "fifo":
        os.mkfifo(target)
    else:
        target.symlink_to("/dev/full")
    around = outside()
    result = cli(
        "replay", signed_run.folder, "0", "--record", target, "--trust-policy-code",
        "--key", signed_run.public_key,
    )  # fmt: skip
    result.clear_error(2)
    assert f"--record {target}: expected a new or regular file to write, found a" in result.err
    assert "nothing was replayed" in result.err
    around.unchanged()
