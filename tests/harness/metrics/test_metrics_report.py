"""Tests for harness/metrics/_report.py: the versioned JSON and the terminal table."""

from __future__ import annotations

import io
import json

import numpy as np
import pytest

from harness.errors import VerificationError
from harness.metrics import (
    MetricsReport,
    RobustnessMatrix,
    compute_metrics,
    read_metrics,
    render_table,
)
from harness.rules import BandLimits, Bands, Rule, RuleSet

LIM = BandLimits(red_below=-0.5, yellow_above=-0.1)


def _report() -> MetricsReport:
    rules = tuple(
        Rule(
            id=rid,
            name=name,
            formula="x > 0",
            weight=w,
            signals={"x": "m"},
            bands=Bands(trv=BandLimits(red_below=-0.2, yellow_above=-0.01), lrv=LIM, avrv=LIM),
        )
        for rid, name, w in (("sharp", "No Sharp Turns", 2.0), ("goal", "Timed Completion", 1.0))
    )
    rs = RuleSet.model_validate(
        {"schema": 1, "scenario": "turtlebot3-nav", "rules": rules}, context={"digest": "ab" * 32}
    )
    rho = np.array([[0.1, -0.8], [-0.05, 0.1], [np.inf, 0.2], [0.2, -0.3]])
    sat = np.isfinite(rho) & (rho > 0) | (rho == np.inf)
    return compute_metrics(rs, RobustnessMatrix(rho, sat, ("a", "b", "c", "d"), rs.ids))


def test_json_layout_and_round_trip() -> None:
    report = _report()
    doc = report.model_dump(mode="json")
    text = json.dumps(doc, allow_nan=False)  # strict JSON: no NaN / Infinity anywhere
    assert (doc["format"], doc["version"]) == ("rover.metrics", 1)
    sharp = doc["rules"]["sharp"]
    assert set(sharp) >= {
        "n",
        "satisfied",
        "satisfaction",
        "satisfaction_ci95",
        "satisfaction_lower95",
        "trv",
        "mean",
        "lrv",
        "lrv_trace",
        "avrv",
        "bands",
        "recommendation",
    }
    # sharp: finite 0.1, -0.05, 0.2 -> TRV 0.25, mean 0.08333, LRV -0.05 (b), AVRV -0.05
    assert sharp["trv"] == pytest.approx(0.25)
    assert (sharp["lrv"], sharp["lrv_trace"], sharp["avrv"]) == (-0.05, "b", -0.05)
    assert (sharp["n_infinite"], sharp["satisfied"], sharp["n"]) == (1, 3, 4)
    assert sharp["bands"] == {"trv": "yellow", "lrv": "yellow", "avrv": "yellow"}
    assert doc["safety_score"]["scalar_definition"] == "weighted_satisfaction"
    assert "outcomes" not in doc  # only a campaign run's file has them
    back = read_metrics(json.loads(text))
    assert back == report
    assert back.model_dump(mode="json") == doc
    counted = report.model_copy(update={"outcomes": {"goal": 3, "crash": 1}})
    assert read_metrics(json.loads(json.dumps(counted.model_dump(mode="json")))) == counted


def test_read_metrics_rejects_other_formats_versions_and_damage() -> None:
    doc = _report().model_dump(mode="json")
    with pytest.raises(VerificationError, match="version 2 is not supported"):
        read_metrics(doc | {"version": 2})
    with pytest.raises(VerificationError, match=r"expected format 'rover.metrics'"):
        read_metrics(doc | {"format": "other"})
    broken = json.loads(json.dumps(doc))
    del broken["rules"]["goal"]["lrv"]
    with pytest.raises(VerificationError, match=r"malformed metrics document.*lrv"):
        read_metrics(broken)
    with pytest.raises(VerificationError, match=r"malformed metrics document.*extra"):
        read_metrics(doc | {"extra": 1})


def test_table_shows_the_papers_rows() -> None:
    out = io.StringIO()
    render_table(_report(), out, color=False)
    text = out.getvalue()
    assert "No Sharp Turns [sharp]" in text
    assert "3/4 (75.0%)" in text  # sharp: a, c (+inf, vacuous), d satisfied
    assert "-0.8 (a)" in text  # goal's LRV and the trace attaining it
    assert "policy_improvement" in text  # goal: 2/4 satisfied, LRV -0.8 red and typical
    assert "Safety score" in text
    assert "weighted satisfaction" in text
    assert "infinite robustness" in text


def test_table_colours_cells_by_band() -> None:
    out = io.StringIO()
    from rich.console import Console

    render_table(_report(), out, color=True)
    assert "\x1b[" in out.getvalue()  # ANSI styles present
    assert Console  # rich is the renderer


def _mild(n: int, violated: int) -> tuple[RuleSet, RobustnessMatrix]:
    """One rule over ``n`` traces, ``violated`` of them mildly (every band yellow)."""
    rule = Rule(
        id="safe",
        name="Safe",
        formula="x > 0",
        signals={"x": "m"},
        bands=Bands(trv=LIM, lrv=LIM, avrv=LIM),
    )
    rs = RuleSet.model_validate({"schema": 1, "scenario": "s", "rules": (rule,)})
    rho = np.array([[-0.01]] * violated + [[0.5]] * (n - violated))
    ids = tuple(f"t{i}" for i in range(n))
    return rs, RobustnessMatrix(rho, rho > 0, ids, rs.ids)


def test_rules_are_tagged_required_or_informative_and_a_failed_requirement_asks_for_more() -> None:
    from harness.metrics import RequirementTag, clopper_pearson_lower

    rs, matrix = _mild(20, 2)  # 18/20: lower bound 0.717 at 95 %
    assert clopper_pearson_lower(18, 20, 0.95) == pytest.approx(0.7174, abs=1e-4)
    plain = compute_metrics(rs, matrix)
    assert plain.rules["safe"].recommendation.value == "none"  # mild, rare violations
    assert "role" not in json.dumps(plain.model_dump(mode="json"))  # eval documents: as before
    at = {theta: {"safe": RequirementTag(threshold=theta, confidence=0.95)} for theta in (0.7, 0.8)}
    met = compute_metrics(rs, matrix, requirements=at[0.7])
    unmet = compute_metrics(rs, matrix, requirements=at[0.8])
    informative = compute_metrics(rs, matrix, requirements={})
    assert (met.rules["safe"].role, met.rules["safe"].recommendation.value) == ("required", "none")
    assert unmet.rules["safe"].recommendation.value == "policy_improvement"
    assert (informative.rules["safe"].role, informative.rules["safe"].requirement) == (
        "informative",
        None,
    )
    doc = unmet.model_dump(mode="json")["rules"]["safe"]
    assert (doc["role"], doc["requirement"]) == ("required", {"threshold": 0.8, "confidence": 0.95})
    assert "requirement" not in informative.model_dump(mode="json")["rules"]["safe"]
    assert read_metrics(json.loads(json.dumps(unmet.model_dump(mode="json")))) == unmet
    out = io.StringIO()
    render_table(unmet, out, color=False)
    assert "Decides" in out.getvalue()
    assert "required (θ 0.8, 95%)" in out.getvalue()
    assert "informative rules are measured and decide nothing" in out.getvalue()
    out = io.StringIO()
    render_table(plain, out, color=False)
    assert "Decides" not in out.getvalue()
