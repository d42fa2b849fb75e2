"""Online monitor: outputs, concatenated, equal the offline robustness trace; exact delays."""

from __future__ import annotations

import math
import random

import numpy as np
import pytest
import stl_random
from hypothesis import given, settings
from hypothesis import strategies as st

from harness.errors import MissingSignalError, NonFiniteSignalError, SpecError, TraceError
from harness.stl import OnlineMonitor, parse


def _bounded_formula(seed: int, depth: int = 4) -> str:
    rng = random.Random(seed)
    while True:
        text = stl_random.formula(rng, rng.randrange(1, depth + 1)).ours
        if math.isfinite(parse(text).horizon):
            return text


def _feed(monitor: OnlineMonitor, signals: dict[str, list[float]]) -> list[float | None]:
    n = len(next(iter(signals.values())))
    return [monitor.update({k: v[t] for k, v in signals.items()}) for t in range(n)]


@settings(max_examples=150, deadline=None, database=None)
@given(st.integers(0, 10**9), st.integers(1, 70), st.sampled_from([1, 4, 64]))
def test_concatenated_outputs_equal_offline(seed: int, n: int, block: int) -> None:
    formula = parse(_bounded_formula(seed))
    signals = stl_random.trace(random.Random(seed + 1), n)
    monitor = OnlineMonitor(formula, block=block)
    answers = _feed(monitor, signals)
    got = [v for v in answers if v is not None] + monitor.finish()
    assert np.array_equal(np.array(got), formula.robustness_trace(signals))
    if block == 1:  # the update for sample t answers rho(t - horizon), None before
        assert [v is None for v in answers] == [t < formula.horizon for t in range(n)]


@settings(max_examples=300, deadline=None, database=None)
@given(st.integers(0, 10**9), st.integers(1, 90), st.booleans())
def test_exact_delay_values_equal_offline(seed: int, n: int, standard_until: bool) -> None:
    """block=1 (the incremental evaluator): update(t) is rho(t - horizon), finish() the rest."""
    formula = parse(_bounded_formula(seed, 5), until="standard" if standard_until else "rtamt")
    signals = stl_random.trace(random.Random(seed + 7), n)
    ref = formula.robustness_trace(signals)
    monitor = OnlineMonitor(formula)
    answers = _feed(monitor, signals)
    horizon = int(formula.horizon)
    for t, value in enumerate(answers):
        assert (value is None) == (t < horizon)
        if value is not None:
            assert value == ref[t - horizon], (t, formula.text)
    tail = monitor.finish()
    assert len(tail) == min(n, horizon)
    got = np.array([v for v in answers if v is not None] + tail)
    assert np.array_equal(np.isposinf(got), np.isposinf(ref))
    assert np.array_equal(np.isneginf(got), np.isneginf(ref))
    assert np.allclose(got, ref, rtol=0.0, atol=1e-12)


@pytest.mark.parametrize(
    "text",
    [
        "(abs(yaw_rate) > 0.2) -> F[0:50] G[0:5] (abs(yaw_rate) <= 0.2)",
        "F[0:80] (goal_dist <= 0.2) and H[0:10] (yaw_rate < 1)",
        "(F[0:3] (yaw_rate > 0)) U[2:25] (goal_dist < 1) or X Y (goal_dist > 2)",
        "(yaw_rate > -1) S[3:40] (F[0:7] (goal_dist < 1)) and once (yaw_rate > 1.5)",
        "(yaw_rate < 0.5) U[0:30] (goal_dist >= 2) <-> historically[2:inf] (goal_dist < 4)",
    ],
)
def test_long_stream_at_exact_delay(text: str) -> None:
    rng = np.random.default_rng(11)
    n = 3000
    sig = {
        "yaw_rate": np.round(rng.normal(0.0, 0.6, n), 2),
        "goal_dist": np.abs(np.cumsum(rng.normal(0.0, 0.2, n)) % 5.0),
    }
    f = parse(text)
    m = OnlineMonitor(f)
    answers = _feed(m, {k: v.tolist() for k, v in sig.items()})
    got = [v for v in answers if v is not None] + m.finish()
    assert answers.count(None) == min(n, int(f.horizon))
    assert np.array_equal(np.array(got), f.robustness_trace(sig))


def test_update_and_update_block_mix() -> None:
    f = parse("(a > 0) U[1:4] (b > 0) and Y (a < 1)")
    rng = random.Random(5)
    sig = stl_random.trace(rng, 40, ("a", "b"))
    ref = f.robustness_trace(sig)
    first_update = OnlineMonitor(f)
    head = [v for v in _feed(first_update, {k: v[:10] for k, v in sig.items()}) if v is not None]
    rest = first_update.update_block({k: v[10:] for k, v in sig.items()}).tolist()
    assert np.array_equal(np.array(head + rest + first_update.finish()), ref)
    first_block = OnlineMonitor(f)
    head = first_block.update_block({k: v[:10] for k, v in sig.items()}).tolist()
    rest = [v for v in _feed(first_block, {k: v[10:] for k, v in sig.items()}) if v is not None]
    assert np.array_equal(np.array(head + rest + first_block.finish()), ref)


def test_expression_failure_names_the_sample_and_closes() -> None:
    m = OnlineMonitor(parse("G[0:2] (a / b > 0)"))
    m.update({"a": 1.0, "b": 2.0})
    m.update({"a": 1.0, "b": 4.0})
    with pytest.raises(NonFiniteSignalError, match=r"'\(a / b\)' is not finite at sample 2"):
        m.update({"a": 1.0, "b": 0.0})
    with pytest.raises(TraceError, match="reset"):
        m.update({"a": 1.0, "b": 1.0})
    m.reset()
    with pytest.raises(TraceError, match="sample 0 is not a number"):
        m.update({"a": "x", "b": 1.0})  # type: ignore[dict-item]


def test_delay_is_the_horizon() -> None:
    f = parse("F[0:2] x > 0")
    m = OnlineMonitor(f)
    assert m.horizon == 2
    assert _feed(m, {"x": [1.0, -1.0, 5.0, 0.0]}) == [None, None, 5.0, 5.0]
    assert m.finish() == [5.0, 0.0]
    m.reset()
    assert _feed(m, {"x": [-1.0]}) == [None]
    assert m.finish() == [-1.0]


def test_past_formulas_answer_immediately() -> None:
    m = OnlineMonitor(parse("(x > 0) S[1:3] (y > 0) and H x > -5 and Y y > 0"))
    assert m.horizon == 0
    sig = {"x": [1.0, 2.0, 3.0, -1.0, 2.0, 4.0], "y": [5.0, -1.0, -1.0, 2.0, -3.0, -3.0]}
    answers = _feed(m, sig)
    assert all(v is not None for v in answers)
    assert m.finish() == []
    assert (
        answers
        == parse("(x > 0) S[1:3] (y > 0) and H x > -5 and Y y > 0").robustness_trace(sig).tolist()
    )


def test_update_block_and_long_stream() -> None:
    rng = np.random.default_rng(3)
    n = 5000
    sig = {"a": rng.normal(size=n), "b": rng.normal(size=n), "c": rng.normal(size=n)}
    f = parse("(a > 0) -> (b > 0) U[0:20] (c > 0) and O[0:30] (a < -1)")
    m = OnlineMonitor(f)
    parts = [m.update_block({k: v[i : i + 700] for k, v in sig.items()}) for i in range(0, n, 700)]
    got = np.concatenate([*parts, np.array(m.finish())])
    assert np.array_equal(got, f.robustness_trace(sig))


def test_unbounded_future_is_rejected_with_a_reason() -> None:
    for text in (
        "F G (speed < 90)",
        "G ((x > 0) U (y > 0))",
        "G[1:inf] (x > 0)",
        "(x > 0) U (y > 0)",
    ):
        with pytest.raises(SpecError, match="cannot be monitored online"):
            OnlineMonitor(parse(text))
    with pytest.raises(SpecError, match="in_samples"):
        OnlineMonitor(parse("F[0:1] x > 0", time_unit="seconds"))
    OnlineMonitor(parse("H (speed < 90)"))  # unbounded past is fine


@settings(max_examples=100, deadline=None, database=None)
@given(st.integers(0, 10**9), st.integers(1, 60), st.sampled_from([1, 1, 5]))
def test_outer_always_reports_the_running_minimum(seed: int, n: int, block: int) -> None:
    body = parse(_bounded_formula(seed, 3))
    rule = parse(f"always ({body.text})")
    signals = stl_random.trace(random.Random(seed + 3), n)
    monitor = OnlineMonitor(rule, block=block)
    assert monitor.running_min
    assert monitor.horizon == body.horizon
    answers = _feed(monitor, signals)
    got = [v for v in answers if v is not None] + monitor.finish()
    expected = np.minimum.accumulate(body.robustness_trace(signals))
    assert np.array_equal(np.array(got), expected)
    assert got[-1] == rule.robustness(signals)
    if block == 1:
        for t, value in enumerate(answers):
            assert (value is None) == (t < monitor.horizon)


def test_outer_always_speed_rule() -> None:
    m = OnlineMonitor(parse("G (speed < 90)"))
    assert _feed(m, {"speed": [80.0, 85.0, 70.0, 95.0, 60.0]}) == [10.0, 5.0, 5.0, -5.0, -5.0]
    assert m.finish() == []
    m = OnlineMonitor(parse("G ((x > 1) -> F[0:2] (x < 0))"))
    assert not OnlineMonitor(parse("F[0:2] (x < 0)")).running_min
    assert _feed(m, {"x": [2.0, 0.5, -1.0, 3.0]}) == [None, None, 1.0, 1.0]
    assert m.finish() == [1.0, -2.0]  # body values 1, 1, 2, -2


def test_bad_samples() -> None:
    m = OnlineMonitor(parse("x > 0 and y > 0"))
    m.update({"x": 1.0, "y": 2.0})
    with pytest.raises(MissingSignalError, match="sample 1 lacks signal 'y'"):
        m.update({"x": 1.0})
    m.reset()
    with pytest.raises(NonFiniteSignalError, match="sample 0"):
        m.update({"x": math.nan, "y": 1.0})
    m.reset()
    m.update({"x": 1.0, "y": 2.0})
    assert m.finish() == []
    with pytest.raises(TraceError, match="reset"):
        m.update({"x": 1.0, "y": 2.0})


def test_update_block_returns_what_updates_would() -> None:
    f = parse("F[0:3] (x > 0) and Y (x < 1)")
    sig = {"x": [0.5, -1.0, 2.0, 0.0, 3.0, -2.0, 1.0, 0.25]}
    one = OnlineMonitor(f)
    singles = [v for v in _feed(one, sig) if v is not None]
    blocks = OnlineMonitor(f)
    got = [*blocks.update_block({"x": sig["x"][:2]}), *blocks.update_block({"x": sig["x"][2:]})]
    assert got == singles
    assert blocks.finish() == one.finish()


BAD = [
    ({"x": 1.0}, MissingSignalError, "sample 1 lacks signal 'y' which the formula needs"),
    ({"x": math.nan, "y": 1.0}, NonFiniteSignalError, "signal 'x' holds nan at sample 1"),
    ({"x": math.inf, "y": 1.0}, NonFiniteSignalError, "signal 'x' holds inf at sample 1"),
    ({"x": "oops", "y": 1.0}, TraceError, "signal 'x' at sample 1 is not a number: 'oops'"),
    ({"x": None, "y": 1.0}, TraceError, "signal 'x' at sample 1 is not a number: None"),
]


@pytest.mark.parametrize(("sample", "error", "message"), BAD)
@pytest.mark.parametrize("block", [1, 4])
def test_both_engines_refuse_a_bad_sample_with_one_error(
    sample: dict[str, object], error: type[Exception], message: str, block: int
) -> None:
    """The step engine (block=1) and the block engine (block=4) read samples one way."""
    m = OnlineMonitor(parse("F[0:2] (x > 0 and y > 0)"), block=block)
    m.update({"x": 1.0, "y": 2.0})
    with pytest.raises(error) as err:
        m.update(sample)  # type: ignore[arg-type]
    assert str(err.value) == message or str(err.value).startswith(message)
    assert type(err.value) is error
