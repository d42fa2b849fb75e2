"""Hostile inputs to ``rover-harness verify``: a run folder whose signed parts are malformed."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

#: JSON nested far deeper than any reader accepts (Python's parser overflows near 1000).
DEEP = b"[" * 100_000 + b"]" * 100_000


def _copy(signed_run, tmp_path: Path) -> Path:
    run = tmp_path / "run"
    shutil.copytree(signed_run.folder, run)
    return run


@pytest.mark.hostile("exit_code")
def test_a_deeply_nested_manifest_is_invalid_not_unusable(signed_run, tmp_path, cli) -> None:
    run = _copy(signed_run, tmp_path)
    (run / "manifest.json").write_bytes(DEEP)
    result = cli("verify", run, "--key", signed_run.public_key)
    result.clear_error(1)
    assert "INVALID" in result.out
    assert "manifest.json: invalid JSON at line 1 column 201: nested more than 200" in result.out


@pytest.mark.hostile("traceback")
@pytest.mark.parametrize("name", ["verdict.json", "metrics.json"])
def test_a_deeply_nested_signed_file_is_invalid(signed_run, tmp_path, cli, name: str) -> None:
    run = _copy(signed_run, tmp_path)
    (run / name).write_bytes(DEEP)
    result = cli("verify", run, "--key", signed_run.public_key)
    result.clear_error(1)
    assert f"INVALID {run}" in result.out
    assert f"{name}:" in result.out


@pytest.mark.hostile("traceback")
def test_a_deeply_nested_payload_inside_a_well_formed_envelope_is_invalid(
    signed_run, tmp_path, cli
) -> None:
    import base64
    import json

    run = _copy(signed_run, tmp_path)
    envelope = json.loads((run / "verdict.json").read_bytes())
    envelope["payload"] = base64.b64encode(DEEP).decode()
    (run / "verdict.json").write_text(json.dumps(envelope))
    result = cli("verify", run / "verdict.json", "--key", signed_run.public_key)
    result.clear_error(1)
    assert "INVALID" in result.out


@pytest.mark.hostile("silent")
def test_a_file_name_with_a_terminal_escape_is_printed_escaped(signed_run, tmp_path, cli) -> None:
    run = _copy(signed_run, tmp_path)
    (run / "notes\x1b[31m.txt").write_text("planted")
    result = cli("verify", run, "--key", signed_run.public_key)
    assert result.code == 0, result.out + result.err
    assert "WARNING " in result.out
    assert "notes\\x1b[31m.txt: not a file of the run" in result.out
    assert "\x1b" not in result.out + result.err
