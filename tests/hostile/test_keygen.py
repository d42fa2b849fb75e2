"""Hostile arguments to ``rover-harness keygen``."""

from __future__ import annotations

import pytest


@pytest.mark.hostile("silent")
def test_an_empty_folder_name_is_refused_and_nothing_is_written_here(
    tmp_path, cli, outside, monkeypatch
) -> None:
    monkeypatch.chdir(tmp_path)
    around = outside()
    result = cli("keygen", "")
    result.clear_error(2)
    assert "argument DIR: expected a path, found an empty string" in result.err
    around.unchanged()
    assert not (tmp_path / "rover.key").exists()


@pytest.mark.hostile("exit_code")
def test_a_folder_that_is_a_file_is_a_clear_error(tmp_path, cli, outside) -> None:
    (tmp_path / "keys").write_text("mine")
    around = outside()
    result = cli("keygen", tmp_path / "keys")
    result.clear_error(2)
    assert "keys" in result.err
    around.unchanged()
