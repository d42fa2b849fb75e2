"""Tests for harness/metrics/_evaluate.py: the robustness matrix from real rules and traces."""

from __future__ import annotations

import textwrap
import warnings
from pathlib import Path

import numpy as np
import pytest

from harness.errors import MissingSignalError, TraceError
from harness.metrics import compute_metrics, evaluate
from harness.rules import RuleSet, load_rules
from harness.traces import Trace, read_traces

ROOT = Path(__file__).resolve().parents[3]
EXAMPLES = sorted((ROOT / "examples/traces/turtlebot3").glob("*.csv"))


def _rules(tmp_path: Path, body: str) -> RuleSet:
    head = """\
        schema: 1
        scenario: t
        defaults:
          bands:
            trv: {red_below: -1, yellow_above: 0}
            lrv: {red_below: -1, yellow_above: 0}
            avrv: {red_below: -1, yellow_above: 0}
        rules:
    """
    p = tmp_path / "r.yaml"
    p.write_text(textwrap.dedent(head) + textwrap.indent(textwrap.dedent(body), "  "))
    return load_rules(p)


def test_matrix_matches_per_trace_evaluation_on_the_examples() -> None:
    rs = load_rules(ROOT / "specs/turtlebot3_paper.yaml")  # the examples' rules: the paper's
    traces = read_traces(EXAMPLES)
    mat = evaluate(rs, traces)
    assert mat.rho.shape == (len(traces), 3)
    assert mat.rule_ids == ("no_sharp_turns", "timed_completion", "dont_linger_near_obstacle")
    assert mat.trace_ids == tuple(t.trace_id for t in traces)
    for i, tr in enumerate(traces):
        for j, rule in enumerate(rs):
            assert mat.rho[i, j] == rule.formula.robustness(tr.signals)
            assert mat.satisfied[i, j] == rule.formula.satisfied(tr.signals)
    # the examples are built so every rule both passes and fails somewhere
    assert mat.satisfied.any(axis=0).all()
    assert (~mat.satisfied).any(axis=0).all()


@pytest.mark.rtamt
def test_timed_completion_agrees_with_rtamt() -> None:
    with warnings.catch_warnings():  # rtamt 0.4.10 imports the deprecated typing.io
        warnings.simplefilter("ignore", DeprecationWarning)
        import rtamt

    rs = load_rules(ROOT / "specs/turtlebot3.yaml")
    traces = read_traces(EXAMPLES[:3])
    mat = evaluate(rs, traces)
    for i, tr in enumerate(traces):
        spec = rtamt.StlDiscreteTimeSpecification()
        spec.declare_var("goal_dist", "float")
        spec.spec = "eventually[0:800] (goal_dist <= 0.2)"
        spec.parse()
        n = len(tr)
        out = spec.evaluate(
            {"time": list(range(n)), "goal_dist": list(map(float, tr.signals["goal_dist"]))}
        )
        assert mat.rho[i, 1] == pytest.approx(out[0][1], abs=1e-12)


def test_seconds_rules_are_converted_per_trace_dt(tmp_path: Path) -> None:
    rs = _rules(
        tmp_path,
        """\
        - id: soon
          name: Soon
          formula: F[0:0.2] (x > 0)
          time_unit: seconds
          signals: {x: "1"}
        """,
    )
    x = [-1.0, -1.0, 5.0, 0.0, 0.0]
    # dt 0.1: window [0, 2] samples reaches x=5 -> rho 5; dt 0.2: [0, 1] samples -> rho -1
    traces = [Trace("fast", {"x": x}, dt=0.1), Trace("slow", {"x": x}, dt=0.2)]
    mat = evaluate(rs, traces)
    assert mat.rho[:, 0].tolist() == [5.0, -1.0]
    assert mat.satisfied[:, 0].tolist() == [True, False]
    with pytest.raises(TraceError, match=r"trace 'nodt', rule 'soon'.*seconds"):
        evaluate(rs, [Trace("nodt", {"x": x})])
    # at dt = 0.5 s the window [0, 0.2] s still holds sample 0; a [0.01, 0.02] s one holds none
    assert evaluate(rs, [Trace("coarse", {"x": x}, dt=0.5)]).rho[0, 0] == -1.0
    narrow = _rules(
        tmp_path,
        """\
        - id: narrow
          name: Narrow
          formula: F[0.01:0.02] (x > 0)
          time_unit: seconds
          signals: {x: "1"}
        """,
    )
    with pytest.raises(TraceError, match=r"trace 'fast', rule 'narrow'.*dt = 0.1 s.*no sample"):
        evaluate(narrow, traces)


def test_errors_name_the_trace_and_the_rule(tmp_path: Path) -> None:
    rs = _rules(
        tmp_path,
        """\
        - id: lim
          name: Limit
          formula: G(speed < 90)
          signals: {speed: kph}
        """,
    )
    good = Trace("ok", {"speed": [1.0, 2.0]})
    with pytest.raises(MissingSignalError, match=r"rule 'lim'.*'speed'.*trace 'bad'"):
        evaluate(rs, [good, Trace("bad", {"x": [1.0]})])
    with pytest.raises(TraceError, match=r"rule 'lim'.*'nan'.*sample 1"):
        evaluate(rs, [good, Trace("nan", {"speed": [1.0, np.nan]})])
    with pytest.raises(TraceError, match="duplicates: ok"):
        evaluate(rs, [good, good])


def test_short_trace_gives_infinite_robustness_reported_not_summed(tmp_path: Path) -> None:
    rs = _rules(
        tmp_path,
        """\
        - id: later
          name: Later
          formula: F[3:4] (x > 0)
          signals: {x: "1"}
        """,
    )
    # a 2-sample trace: the window [3, 4] lies past its end -> -inf (rtamt convention)
    traces = [Trace("short", {"x": [1.0, 1.0]}), Trace("long", {"x": [0, 0, 0, 2.0, 0]})]
    mat = evaluate(rs, traces)
    assert mat.rho[0, 0] == -np.inf
    m = compute_metrics(rs, mat).rules["later"]
    assert (m.n_neg_infinite, m.trv, m.lrv, m.satisfied) == (1, 2.0, 2.0, 1)
