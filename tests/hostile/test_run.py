"""Hostile options and names given to ``rover-harness run`` (and the commands that share its
executor options: falsify and nightly parse ``--address`` the same way)."""

from __future__ import annotations

import pytest


@pytest.mark.hostile("silent")
@pytest.mark.parametrize(
    ("address", "says"),
    [
        ("", "expected HOST:PORT"),
        ("localhost:99999", "the port must be 1 to 65535, found 99999"),
        ("localhost:0", "the port must be 1 to 65535, found 0"),
        ("http://localhost:6379", "expected HOST:PORT"),
    ],
)
def test_an_address_no_cluster_can_have_is_a_usage_error(
    signed_run, tmp_path, cli, address: str, says: str
) -> None:
    out = tmp_path / "out"
    result = cli("run", signed_run.campaign, "--address", address, "--out", out)
    result.clear_error(2)
    assert f"argument --address: {address!r}: " in result.err
    assert says in result.err
    assert not out.exists()


@pytest.mark.hostile("silent")
def test_an_address_with_the_in_process_executor_is_refused(signed_run, tmp_path, cli) -> None:
    out = tmp_path / "out"
    result = cli(
        "run", signed_run.campaign, "--executor", "inprocess", "--address", "10.0.0.5:6379",
        "--out", out,
    )  # fmt: skip
    result.clear_error(2)
    assert "--address 10.0.0.5:6379: the in-process executor runs every rollout here" in (
        result.err
    )
    assert not out.exists()


@pytest.mark.hostile("silent")
def test_run_prints_a_rule_name_with_a_terminal_escape_escaped(signed_run) -> None:
    assert "Goal\\x1b[31m RED" in signed_run.output  # the table may wrap the rule id below
    assert "\x1b" not in signed_run.output
