"""Hostile inputs to ``rover-harness report`` and ``compare``."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

DEEP = b"[" * 100_000 + b"]" * 100_000


def _copy(signed_run, tmp_path: Path) -> Path:
    run = tmp_path / "run"
    shutil.copytree(signed_run.folder, run)
    return run


@pytest.mark.hostile("exit_code")
@pytest.mark.parametrize("key", ["garbage", "/dev/zero"])
def test_a_key_that_is_no_key_is_an_error_and_no_page(
    signed_run, tmp_path, cli, outside, key: str
) -> None:
    run = _copy(signed_run, tmp_path)
    if key == "garbage":
        key = str(tmp_path / "garbage.pem")
        Path(key).write_bytes(b"\x00not a PEM key\xff" * 10)
    around = outside()
    result = cli("report", run, "--key", key)
    result.clear_error(2)
    assert key in result.err
    assert "key" in result.err
    around.unchanged()  # report.html (inside the snapshot) is not rewritten


@pytest.mark.hostile("exit_code")
def test_compare_with_a_key_that_is_no_key_is_an_error(signed_run, tmp_path, cli) -> None:
    garbage = tmp_path / "garbage.pem"
    garbage.write_bytes(b"-----BEGIN PUBLIC KEY-----\nnonsense\n-----END PUBLIC KEY-----\n")
    page = tmp_path / "compare.html"
    result = cli("compare", signed_run.folder, signed_run.folder, "--out", page, "--key", garbage)
    result.clear_error(2)
    assert "garbage.pem: expected a PEM public key" in result.err
    assert not page.exists()


@pytest.mark.hostile("traceback")
@pytest.mark.parametrize("name", ["verdict.json", "metrics.json"])
def test_a_deeply_nested_file_is_a_clear_error(signed_run, tmp_path, cli, name: str) -> None:
    run = _copy(signed_run, tmp_path)
    (run / name).write_bytes(DEEP)
    result = cli("report", run, "--key", signed_run.public_key)
    result.clear_error(2)
    assert f"{name}: invalid JSON at line 1 column 201: nested more than 200 levels" in result.err
