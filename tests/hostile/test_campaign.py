"""Hostile campaign files and resumed run folders given to ``rover-harness run``."""

from __future__ import annotations

import shutil

import pytest


@pytest.mark.hostile("traceback")
def test_a_campaign_of_100000_brackets_is_refused_at_the_line(tmp_path, cli) -> None:
    campaign = tmp_path / "deep.yaml"
    campaign.write_text("schema: " + "[" * 100_000 + "\n")
    result = cli("run", campaign, "--executor", "inprocess", "--out", tmp_path / "out")
    result.clear_error(2)
    assert "deep.yaml:1: <top level>: mappings and sequences nest more than 100 levels" in (
        result.err
    )
    assert not (tmp_path / "out").exists()


@pytest.mark.hostile("traceback")
def test_resuming_a_folder_whose_campaign_json_nests_without_end_is_a_short_clear_error(
    signed_run, tmp_path, cli
) -> None:
    run = tmp_path / "run"
    shutil.copytree(signed_run.folder, run)
    (run / "campaign.json").write_bytes(b"[" * 100_000 + b"]" * 100_000)
    result = cli("run", signed_run.campaign, "--executor", "inprocess", "--resume", "--out", run)
    result.clear_error(2)
    assert f"cannot resume {run}: {run / 'campaign.json'} is not a rover-harness/run/v1" in (
        result.err
    )
    assert len(result.err) < 1000  # the document is not echoed back
