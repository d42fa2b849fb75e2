"""harness.stl.evaluate and thresholds: one evaluation, the values of the plain evaluators."""

from __future__ import annotations

import math
import random

import numpy as np
import pytest
import stl_random
from hypothesis import given, settings
from hypothesis import strategies as st

from harness.errors import SpecError
from harness.stl import Formula, evaluate, parse, thresholds
from harness.stl import _ast as A


def _same_as_plain(text: str, signals: dict[str, list[float]]) -> None:
    f = parse(text)
    e = evaluate(f, signals)
    rho = f.robustness(signals)
    assert e.robustness == rho or (math.isnan(rho) and math.isnan(e.robustness))
    assert math.copysign(1.0, e.robustness) == math.copysign(1.0, rho)  # the sign of a zero
    assert e.satisfied == f.satisfied(signals)
    node = f.node
    if isinstance(node, A.Always) and node.interval is None:  # G body: where the body breaks
        whole = Formula(text=f"body of {text}", node=node.arg)
    else:
        whole = f
    assert np.array_equal(e.violating, whole.robustness_trace(signals) < 0)


@settings(max_examples=300, deadline=None, database=None)
@given(st.integers(0, 10**9), st.integers(1, 30), st.booleans())
def test_random_formulas_give_the_plain_robustness_verdict_and_mask(
    seed: int, n: int, under_g: bool
) -> None:
    rng = random.Random(seed)
    text = stl_random.formula(rng, rng.randrange(1, 4)).ours  # iff included
    _same_as_plain(f"G({text})" if under_g else text, stl_random.trace(rng, n))


def test_iff_takes_the_boolean_semantics_not_the_sign() -> None:
    # rtamt's iff is -|a - b|: negative although both sides hold
    f = parse("(x > 0) <-> (y > 0)")
    e = evaluate(f, {"x": [1.0], "y": [3.0]})
    assert (e.robustness, e.satisfied) == (-2.0, True)
    assert e.satisfied == f.satisfied({"x": [1.0], "y": [3.0]})


def test_ties_at_exactly_zero() -> None:
    # x > 1 at x == 1: robustness 0, not satisfied; x >= 1: 0, satisfied
    for text, sat in (("G(x > 1)", False), ("G(x >= 1)", True), ("x > 1", False)):
        e = evaluate(parse(text), {"x": [2.0, 1.0, 3.0] if text[0] == "G" else [1.0]})
        assert (e.robustness, e.satisfied) == (0.0, sat)
    e = evaluate(parse("G(x == 1)"), {"x": [1.0, 1.0]})  # -0.0, as rtamt gives it
    assert math.copysign(1.0, e.robustness) == -1.0
    assert e.satisfied is True
    assert e.violating.tolist() == [False, False]


def test_the_mask_of_an_unbounded_g_is_its_body_else_the_formula() -> None:
    signals = {"x": [3.0, 0.5, 2.0, -1.0]}
    assert evaluate(parse("G(x > 1)"), signals).violating.tolist() == [False, True, False, True]
    # a bounded G: the formula's own robustness at every sample
    assert evaluate(parse("G[0:1](x > 1)"), signals).violating.tolist() == [True, True, True, True]
    assert evaluate(parse("F(x > 2.5)"), signals).violating.tolist() == [False, True, True, True]


def test_intervals_in_seconds_must_be_converted_first() -> None:
    f = parse("G[0:1](x > 1)", time_unit="seconds")
    with pytest.raises(SpecError, match="in_samples"):
        evaluate(f, {"x": [1.0]})
    assert evaluate(f.in_samples(0.5), {"x": [2.0, 2.0, 0.0]}).robustness == -1.0


def test_thresholds_lists_the_constants_each_signal_is_compared_with() -> None:
    f = parse("G((abs(yaw) < 0.2) and (0.5 <= d) and (x > y) and (x + 1 > 2))")
    assert thresholds(f) == {"d": [0.5], "yaw": [-0.2, 0.2]}
    assert thresholds(parse("x > y")) == {}
