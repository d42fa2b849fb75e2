"""RecordSignals: info["signals"] of a real env -> a Trace."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import pytest

from harness.errors import BackendConfigError, BackendError
from harness.recording import RecordSignals
from harness.traces import Trace


class Scripted(gym.Env[int, int]):
    """A tiny env whose signals are given per step (to exercise the contract checks)."""

    observation_space = gym.spaces.Discrete(100)
    action_space = gym.spaces.Discrete(2)
    dt = 0.25
    signal_units = {"a": "m", "b": "s", "unused": "kg"}  # noqa: RUF012

    def __init__(self, samples: list[Any], length: int | None = None) -> None:
        self.samples = samples
        self.length = length or len(samples) - 1
        self.i = 0

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[int, dict[str, Any]]:
        super().reset(seed=seed)
        self.i = 0
        return 0, {"signals": self.samples[0], "outcome": "running"}

    def step(self, action: int) -> tuple[int, float, bool, bool, dict[str, Any]]:
        self.i += 1
        done = self.i >= self.length
        info = {"signals": self.samples[self.i], "outcome": "goal" if done else "running"}
        return self.i, 1.0, done, False, info


def test_collects_reset_and_step_samples_into_a_trace() -> None:
    samples = [{"a": float(i), "b": 10.0 * i} for i in range(4)]
    rec = RecordSignals(Scripted(samples), meta={"campaign": "c1"})
    rec.reset(seed=11)
    assert len(rec.trace()) == 1  # the reset sample
    while not rec.step(0)[2]:
        pass
    tr = rec.trace()
    assert isinstance(tr, Trace)
    assert len(tr) == 4
    np.testing.assert_array_equal(tr.signals["a"], [0, 1, 2, 3])
    np.testing.assert_array_equal(tr.signals["b"], [0, 10, 20, 30])
    assert tr.signals["a"].dtype == np.float64
    assert tr.dt == 0.25
    assert dict(tr.units) == {"a": "m", "b": "s"}
    assert tr.trace_id == "Scripted-seed11-ep1"
    assert tr.meta["campaign"] == "c1"
    assert (tr.meta["seed"], tr.meta["steps"], tr.meta["outcome"]) == (11, 3, "goal")
    assert tr.meta["terminated"] is True


def test_a_new_reset_starts_a_new_recording() -> None:
    samples = [{"a": float(i)} for i in range(3)]
    rec = RecordSignals(Scripted(samples))
    rec.reset(seed=1)
    rec.step(0)
    first = rec.trace("first", meta={"extra": 1})
    rec.reset(seed=2)
    second = rec.trace()
    assert len(first) == 2
    assert first.meta["extra"] == 1
    assert len(second) == 1
    assert second.trace_id.endswith("seed2-ep2")


@pytest.mark.parametrize(
    ("samples", "match"),
    [
        ([{"a": 0.0}, {"b": 1.0}], r"signals changed at step 1: missing \['a'\], new \['b'\]"),
        ([{"a": 0.0}, {"a": "fast"}], r"step 1: signal 'a' must be a number, found 'fast'"),
        ([{}, {}], r"reset returned no info\['signals'\]"),
        ([{"a": 0.0}, None], r"step 1 returned no info\['signals'\]"),
    ],
)
def test_contract_violations_name_the_step(samples: list[Any], match: str) -> None:
    rec = RecordSignals(Scripted(samples, length=5))

    def run() -> None:
        rec.reset(seed=0)
        rec.step(0)

    with pytest.raises(BackendError, match=match):
        run()


def test_refuses_non_envs_and_early_use() -> None:
    with pytest.raises(BackendConfigError, match=r"wraps a gymnasium\.Env, found dict"):
        RecordSignals({})  # type: ignore[arg-type]
    rec = RecordSignals(Scripted([{"a": 0.0}, {"a": 1.0}]))
    with pytest.raises(BackendError, match="before reset"):
        rec.step(0)
    with pytest.raises(BackendError, match="before any reset"):
        rec.trace()


@pytest.mark.pybullet
def test_records_the_turtlebot_env_through_the_registry() -> None:
    from harness.registry import make_env

    env = RecordSignals(make_env("pybullet/turtlebot3-nav", {"max_steps": 20}))
    try:
        env.reset(seed=5)
        done = False
        while not done:
            _, _, term, trunc, _ = env.step(1)
            done = term or trunc
        tr = env.trace()
        assert len(tr) == 21
        assert tr.dt == 0.1
        assert tr.units["yaw_rate"] == "rad/s"
        np.testing.assert_allclose(tr.signals["t"], np.arange(21) * 0.1)
        assert tr.meta["outcome"] == "timeout"
        assert tr.meta["env"] == "TurtleBot3NavEnv"
        assert {"x", "y", "obstacle_dist", "goal_dist", "yaw_rate"} <= set(tr.signals)
    finally:
        env.close()


def test_a_non_finite_sample_is_refused_naming_the_step_and_signal() -> None:
    rec = RecordSignals(Scripted([{"a": 0.0}, {"a": 1.0}, {"a": float("inf")}]))
    rec.reset(seed=1)
    rec.step(0)
    with pytest.raises(BackendError, match=r"step 2: signal 'a' is inf \(not finite\)"):
        rec.step(0)


@pytest.mark.pybullet
def test_the_batch_recorder_keeps_a_vec_envs_signal_table_as_its_traces() -> None:
    from harness.recording import BatchRecorder, SignalTable
    from harness.registry import make_vec_env

    env = make_vec_env("pybullet/turtlebot3-nav", 3, {"max_steps": 15})
    rec = BatchRecorder(3)
    _, info = env.reset(seeds=[1, 2, 3], options=[{}] * 3)
    assert isinstance(info["signals"], SignalTable)
    columns = [{n: np.array(v) for n, v in info["signals"].items()}]
    assert rec.record(info["signals"], np.ones(3, dtype=bool)) == {}
    done = np.zeros(3, dtype=bool)
    while not done.all():
        _, _, term, trunc, info = env.step(np.full(3, 2))
        assert rec.record(info["signals"], info["active"]) == {}
        columns.append({n: np.array(v) for n, v in info["signals"].items()})
        done = term | trunc
    env.close()
    trace = rec.trace(1, "r1", dt=env.dt, units=env.signal_units, meta={})
    assert len(trace) == rec.samples(1) == 16  # the reset sample and 15 steps
    for name in trace.signals:
        np.testing.assert_array_equal(trace.signals[name], [c[name][1] for c in columns])
