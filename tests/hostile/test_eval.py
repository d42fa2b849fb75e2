"""Hostile inputs to ``rover-harness eval``: rule files with formulas no parser should recurse
into, and names that would drive the terminal; traces whose metadata nests without end."""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.hostile.conftest import hostile_rules

ROOT = Path(__file__).resolve().parents[2]
TRACE = ROOT / "examples" / "traces" / "turtlebot3" / "discrete-581.csv"

FORMULAS = {
    "5000 negations": "!" * 5000 + "(goal_dist > 0)",
    "3000 parentheses": "(" * 3000 + "goal_dist > 0" + ")" * 3000,
    "400 nested G[0:1]": "G[0:1] " * 400 + "(goal_dist > 0)",
}


def _rules(folder: Path, formula: str) -> Path:
    path = hostile_rules(folder)
    text = path.read_text().replace("F[0:20] (goal_dist <= 5)", f"'{formula}'")
    path.write_text(text)
    return path


@pytest.mark.hostile("traceback")
@pytest.mark.parametrize("what", sorted(FORMULAS))
def test_a_formula_nested_past_the_limit_is_refused_with_its_place(
    tmp_path, cli, what: str
) -> None:
    result = cli("eval", _rules(tmp_path, FORMULAS[what]), TRACE)
    result.clear_error(2)
    assert "rules.yaml:11:" in result.err
    assert "rules[0].formula: the formula nests more than 100 levels deep here" in result.err


@pytest.mark.hostile("traceback")
def test_a_flat_chain_of_20000_terms_still_parses(tmp_path, cli) -> None:
    chain = " & ".join(["goal_dist > 0"] * 20_000)
    result = cli("eval", _rules(tmp_path, chain), TRACE, "--json")
    assert result.code == 0, result.err
    assert '"near_goal"' in result.out


@pytest.mark.hostile("silent")
def test_a_rule_name_with_a_terminal_escape_is_printed_escaped(tmp_path, cli) -> None:
    result = cli("eval", hostile_rules(tmp_path), TRACE)
    assert result.code == 0, result.err
    assert "Goal\\x1b[31m RED" in result.out
    assert "\x1b" not in result.out + result.err


@pytest.mark.hostile("traceback")
def test_trace_metadata_nested_past_the_limit_is_a_clear_error(tmp_path, cli) -> None:
    import pyarrow as pa
    import pyarrow.parquet as pq

    from harness.traces import PARQUET_METADATA_KEY

    table = pa.table({"t": [0.0, 1.0], "goal_dist": [1.0, 2.0]})
    deep = b"[" * 100_000 + b"]" * 100_000
    trace = tmp_path / "deep.parquet"
    pq.write_table(table.replace_schema_metadata({PARQUET_METADATA_KEY: deep}), trace)
    result = cli("eval", hostile_rules(tmp_path), trace)
    result.clear_error(2)
    said = "deep.parquet: rover.trace metadata is not valid JSON: nested more than 200 levels"
    assert said in result.err


@pytest.mark.hostile("traceback")
def test_a_rule_file_of_100000_brackets_is_refused_at_the_line(tmp_path, cli) -> None:
    rules = tmp_path / "deep.yaml"
    rules.write_text("rules: " + "[" * 100_000 + "\n")
    result = cli("eval", rules, TRACE)
    result.clear_error(2)
    assert "deep.yaml:1" in result.err
    assert "nest more than 100 levels deep" in result.err
