"""Tests for harness/cli/_eval.py: ``rover-harness eval`` run in-process."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from harness.cli import main
from harness.metrics import read_metrics
from harness.rules import load_rules
from harness.traces import read_traces

ROOT = Path(__file__).resolve().parents[3]
SPEC = ROOT / "specs/turtlebot3.yaml"
EXAMPLES = sorted((ROOT / "examples/traces/turtlebot3").glob("*.csv"))


def _run(capsys: pytest.CaptureFixture[str], *argv: str | Path) -> tuple[int, str, str]:
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def test_eval_prints_the_table_and_writes_metrics(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    code, out, _ = _run(capsys, "eval", SPEC, *EXAMPLES, "--out", tmp_path)
    assert code == 0
    doc = json.loads((tmp_path / "metrics.json").read_text())
    assert (doc["format"], doc["version"], doc["n_traces"]) == ("rover.metrics", 1, 10)
    # independent check: count satisfying traces per rule with the formulas directly
    rules, traces = load_rules(SPEC), read_traces(EXAMPLES)
    for rule in rules:
        k = sum(rule.formula.satisfied(t.signals) for t in traces)
        rho = [rule.formula.robustness(t.signals) for t in traces]
        got = doc["rules"][rule.id]
        assert got["satisfied"] == k
        assert got["trv"] == pytest.approx(sum(rho))
        assert got["lrv"] == min(rho)
        assert got["lrv_trace"] == traces[rho.index(min(rho))].trace_id
        assert f"{k}/10 ({10 * k:.1f}%)" in out
        assert rule.name in out
        assert f"({got['lrv_trace']})" in out
    assert "Safety score" in out
    assert doc["rules"]["no_sharp_turns"]["recommendation"] == "policy_improvement"
    assert "policy_improvement" in out
    assert f"wrote {tmp_path / 'metrics.json'}" in out
    assert read_metrics(doc).model_dump(mode="json") == doc


def test_weights_change_the_safety_score(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    base = tmp_path / "base"
    heavy = tmp_path / "heavy"
    assert _run(capsys, "eval", SPEC, *EXAMPLES, "--out", base, "--json-only")[0] == 0
    code, out, _ = _run(
        capsys, "eval", SPEC, *EXAMPLES, "--out", heavy, "--json-only",
        "--weight", "timed_completion=3", "--weight", "no_sharp_turns=0.5",
    )  # fmt: skip
    assert code == 0
    doc = json.loads(out)  # --json-only prints the document and nothing else
    assert out.encode() == (heavy / "metrics.json").read_bytes()  # the bytes --out writes
    b = json.loads((base / "metrics.json").read_text())
    assert doc["weight_overrides"] == {"timed_completion": 3.0, "no_sharp_turns": 0.5}
    sat = {rid: r["satisfaction"] for rid, r in b["rules"].items()}
    expected = (
        0.5 * sat["no_sharp_turns"]
        + 3 * sat["timed_completion"]
        + sat["dont_linger_near_obstacle"]
        + sat["no_collision"]
    ) / 5.5
    assert doc["safety_score"]["scalar"] == pytest.approx(expected)
    assert b["safety_score"]["scalar"] == pytest.approx(sum(sat.values()) / 4)


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--weights", "timed=2"], "unknown rule id 'timed'"),
        (["--weights", "timed_completion"], "expected RULE_ID=WEIGHT"),
        (["--weights", "timed_completion=-1"], "must be a positive number"),
        (["--confidence", "1.5"], "--confidence must be in (0, 1)"),
    ],
)
def test_bad_options_exit_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], args: list[str], message: str
) -> None:
    code, _out, err = _run(capsys, "eval", SPEC, EXAMPLES[0], "--out", tmp_path, *args)
    assert code == 2
    assert message in err
    assert not (tmp_path / "metrics.json").exists()


def test_bad_files_exit_2_naming_the_file(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    code, _, err = _run(capsys, "eval", SPEC, tmp_path / "missing.csv", "--out", tmp_path)
    assert code == 2
    assert "missing.csv: no such trace file" in err
    bad = tmp_path / "bad.csv"
    bad.write_text("t,goal_dist\n0,1\n0.1,far\n")
    code, _, err = _run(capsys, "eval", SPEC, bad, "--out", tmp_path)
    assert code == 2
    assert "bad.csv:3: column 'goal_dist'" in err
    rules = tmp_path / "r.yaml"
    rules.write_text(SPEC.read_text().replace("    formula: F[0:800]", "    formla: F[0:800]"))
    code, _, err = _run(capsys, "eval", rules, EXAMPLES[0], "--out", tmp_path)
    assert code == 2
    assert "r.yaml:41:5: rules[1].formla: unknown key 'formla'; expected one of " in err
    assert "did you mean 'formula'?" in err
    partial = tmp_path / "partial.csv"
    partial.write_text("t,yaw_rate\n0,0.1\n0.1,0.1\n")
    code, _, err = _run(capsys, "eval", SPEC, partial, "--out", tmp_path)
    assert code == 2
    assert "rule 'timed_completion'" in err
    assert "'partial'" in err


def test_eval_writes_nothing_unless_asked(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)
    code, out, _ = _run(capsys, "eval", SPEC, *EXAMPLES[:2])
    assert code == 0
    assert "timed_completion" in out
    assert list(tmp_path.iterdir()) == []


def test_a_weight_option_never_swallows_the_trace_arguments(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """``--weight`` takes one value, so traces after it are still traces (nargs=+ ate them)."""
    code, out, _ = _run(
        capsys, "eval", "--weight", "timed_completion=2", SPEC, *EXAMPLES[:2], "--json"
    )
    assert code == 0
    doc = json.loads(out)
    assert doc["n_traces"] == 2
    assert doc["weight_overrides"] == {"timed_completion": 2.0}


def test_names_with_escape_sequences_reach_the_terminal_escaped(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    import numpy as np

    from harness.traces import Trace, write_parquet

    rules = tmp_path / "rules.yaml"
    rules.write_text(
        "schema: 1\n"
        'scenario: "demo\\e[2J"\n'
        "defaults:\n"
        "  bands:\n"
        "    trv: {red_below: -0.2, yellow_above: -0.01}\n"
        "    lrv: {red_below: -0.5, yellow_above: -0.1}\n"
        "    avrv: {red_below: -0.5, yellow_above: -0.1}\n"
        "rules:\n"
        "  - id: speed\n"
        '    name: "Speed\\e[31m RED\\e]0;pwned\\a\\u202e"\n'
        '    formula: "G (x > 0)"\n'
        "    signals: {x: m}\n",
        encoding="utf-8",
    )
    trace = tmp_path / "t.parquet"
    write_parquet(
        Trace("t1\x1b[31m", {"t": np.array([0.0, 1.0]), "x": np.array([1.0, -1.0])}), trace
    )
    code, out, err = _run(capsys, "eval", rules, trace)
    assert code == 0
    assert "\x1b" not in out + err
    assert "\x07" not in out + err
    assert "\u202e" not in out + err
    assert r"Speed\x1b[31m RED\x1b]0;pwned\x07\u202e" in out
    assert r"demo\x1b[2J" in out
    assert r"(t1\x1b[31m)" in out
    # a file name in an error is escaped the same way
    code, _, err = _run(capsys, "eval", rules, tmp_path / "no\x1b[2Jsuch.parquet")
    assert code == 2
    assert "\x1b" not in err
    assert r"no\x1b[2Jsuch.parquet" in err
