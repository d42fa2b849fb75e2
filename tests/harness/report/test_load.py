"""What the report keeps of a trace (``harness.report._load``): one evaluation per rule gives
the robustness, Boolean value and violation mask that three separate evaluations give."""

from __future__ import annotations

import random
from pathlib import Path

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from harness.report._load import _verdicts, body_formula, violation_mask
from harness.rules import Rule, load_rules
from harness.stl import parse
from harness.traces import Trace
from tests.harness.stl import stl_random

ROOT = Path(__file__).resolve().parents[3]
BASE = load_rules(ROOT / "specs" / "turtlebot3.yaml").rules[0]


def _rule(text: str) -> Rule:
    return BASE.model_copy(update={"id": "r", "formula": parse(text)})


def _separately(rule: Rule, trace: Trace) -> tuple[float, bool, np.ndarray]:
    """The three evaluations the report made before (robustness, Boolean, the body's mask)."""
    f = rule.formula
    rho = f.robustness(trace.signals, trace_id=trace.trace_id)
    sat = f.satisfied(trace.signals, trace_id=trace.trace_id)
    return rho, sat, violation_mask(body_formula(rule), trace)


@settings(max_examples=400, deadline=None, database=None)
@given(st.integers(0, 10**9), st.integers(1, 30), st.booleans())
def test_one_evaluation_gives_what_three_did_bit_for_bit(seed: int, n: int, always: bool) -> None:
    rng = random.Random(seed)
    text = stl_random.formula(rng, rng.randrange(1, 4)).ours  # iff included
    if always:
        text = f"G ({text})"  # a body of its own: the rule's robustness is the body's minimum
    rule = _rule(text)
    trace = Trace("t", {k: np.array(v) for k, v in stl_random.trace(rng, n).items()})
    rho, sat, mask = _verdicts(rule, body_formula(rule), trace)
    want_rho, want_sat, want_mask = _separately(rule, trace)
    assert np.float64(rho).tobytes() == np.float64(want_rho).tobytes()  # the sign of 0 too
    assert sat == want_sat
    assert np.array_equal(mask, want_mask)


def test_a_zero_robustness_and_an_iff_take_the_boolean_semantics() -> None:
    trace = Trace("t", {"x": np.array([1.0, 2.0, 1.0]), "y": np.array([0.0, 0.0, 1.0])})
    for text, sat in [
        ("G (x >= 1)", True),  # robustness exactly 0, satisfied
        ("G (x > 1)", False),  # robustness exactly 0, violated
        ("(x > 1) <-> (y > 0)", True),  # iff: robustness -0.0 here, satisfied
    ]:
        rule = _rule(text)
        rho, got, _ = _verdicts(rule, body_formula(rule), trace)
        assert rho == 0.0
        assert got is sat
        assert np.float64(rho).tobytes() == np.float64(_separately(rule, trace)[0]).tobytes()
