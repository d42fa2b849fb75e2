"""Signals into traces: the one recorder, for K robots stepped together or a single env.

A backend puts one sample ``{name: float}`` into ``info["signals"]`` at ``reset`` and at every
``step`` (a batched env: ``{name: (K,) array}``, ideally a :class:`SignalTable`) and exposes
``signal_units`` and ``dt``. :class:`BatchRecorder` keeps each step's samples as one
``(K, signals)`` matrix and builds a robot's :class:`harness.traces.Trace` from the rows it took;
the rollout runner records every campaign through it. :class:`RecordSignals` is the same
recorder behind a gymnasium wrapper, for one env driven by hand.

Importing this module imports gymnasium (``RecordSignals`` subclasses ``gymnasium.Wrapper``);
``import harness`` does not import this module.
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Mapping
from typing import Any, SupportsFloat

import numpy as np

from harness.errors import BackendConfigError, BackendError, MissingExtraError
from harness.traces import MetaValue, Trace

try:
    import gymnasium
except ImportError as _err:  # pragma: no cover - exercised only without the extra
    raise MissingExtraError("harness.recording", "pybullet", module="gymnasium") from _err

__all__ = ["BatchRecorder", "RecordSignals", "SignalTable"]


class SignalTable(Mapping[str, np.ndarray]):
    """One sample of the same signals for K robots: a ``(K, len(names))`` float64 matrix.

    Reads as ``{name: (K,) column}`` (the columns are views of the matrix), which is what a
    batched env's ``info["signals"]`` is; :class:`BatchRecorder` keeps the matrix as it is.

    >>> table = SignalTable(("t", "x"), np.array([[0.0, 1.0], [0.0, 2.0]]))
    >>> table["x"].tolist(), list(table)
    ([1.0, 2.0], ['t', 'x'])
    """

    __slots__ = ("matrix", "names")

    def __init__(self, names: tuple[str, ...], matrix: np.ndarray) -> None:
        if matrix.ndim != 2 or matrix.shape[1] != len(names) or matrix.dtype != np.float64:
            raise BackendError(
                f"a signal table needs a (K, {len(names)}) float64 matrix for {list(names)}, "
                f"found {matrix.dtype} {matrix.shape}"
            )
        self.names = names
        self.matrix = matrix

    def __getitem__(self, name: str) -> np.ndarray:
        try:
            column: np.ndarray = self.matrix[:, self.names.index(name)]
        except ValueError:
            raise KeyError(name) from None
        return column

    def __iter__(self) -> Iterator[str]:
        return iter(self.names)

    def __len__(self) -> int:
        return len(self.names)


class BatchRecorder:
    """The samples of K robots over one batch of episodes; a robot's trace is the rows it took.

    :meth:`record` adds one step: the robots in ``take`` get that step's row as their next
    sample. A sample that cannot be recorded (no signals, a signal gone, a value that is not a
    finite number) is refused for that robot only, with the reason; the caller decides what the
    robot's episode becomes.

    >>> rec = BatchRecorder(2)
    >>> rec.record({"n": np.array([0.0, 5.0])}, np.array([True, True]))
    {}
    >>> rec.record({"n": np.array([1.0, np.nan])}, np.array([True, True]))
    {1: "signal 'n' is nan (not finite)"}
    >>> rec.trace(0, "r0", dt=0.5, units={"n": "1"}, meta={}).signals["n"].tolist()
    [0.0, 1.0]
    """

    def __init__(self, k: int) -> None:
        self.k = k
        self.start()

    def start(self) -> None:
        """Forget every sample: a new batch of episodes begins."""
        self.names: tuple[str, ...] = ()
        self._rows: list[np.ndarray] = []  # one (K, signals) matrix per recorded step
        self._taken: list[list[int]] = [[] for _ in range(self.k)]

    def samples(self, k: int) -> int:
        """How many samples robot ``k`` has."""
        return len(self._taken[k])

    def record(self, signals: object, take: np.ndarray) -> dict[int, str]:
        """Add one step's samples; returns ``{robot: why}`` for the robots in ``take`` refused."""
        wanted: list[int] = np.flatnonzero(take).tolist()
        if not isinstance(signals, Mapping) or not signals:
            return dict.fromkeys(wanted, "the backend's info has no 'signals' mapping")
        if not self.names:
            self.names = tuple(str(n) for n in signals)
        try:
            matrix = self._matrix(signals)
        except KeyError as err:
            return dict.fromkeys(wanted, f"the backend stopped reporting signal {err.args[0]!r}")
        except (TypeError, ValueError) as err:
            return dict.fromkeys(wanted, f"the signals are not numbers of one row per robot: {err}")
        row = len(self._rows)
        self._rows.append(matrix)
        taken = self._taken
        if math.isfinite(matrix.sum()):  # every value is finite (NaN and infinities propagate)
            for k in wanted:
                taken[k].append(row)
            return {}
        refused: dict[int, str] = {}
        finite = np.isfinite(matrix).all(axis=1)
        for k in wanted:
            if finite[k]:
                self._taken[k].append(row)
            else:
                j = int(np.flatnonzero(~np.isfinite(matrix[k]))[0])
                refused[k] = f"signal {self.names[j]!r} is {matrix[k, j]} (not finite)"
        return refused

    def _matrix(self, signals: Mapping[str, Any]) -> np.ndarray:
        if isinstance(signals, SignalTable) and signals.names == self.names:
            return signals.matrix
        matrix = np.empty((self.k, len(self.names)), dtype=np.float64)
        for j, name in enumerate(self.names):
            matrix[:, j] = np.asarray(signals[name], dtype=np.float64)
        return matrix

    def trace(
        self,
        k: int,
        trace_id: str,
        *,
        dt: float | None,
        units: Mapping[str, str],
        meta: Mapping[str, MetaValue],
        params: Mapping[str, Any] | None = None,
    ) -> Trace:
        """Robot ``k``'s samples as a Trace (units of the signals it has, ``meta`` and the
        scenario ``params`` as given)."""
        data = np.stack([self._rows[i][k] for i in self._taken[k]])
        signals = {name: data[:, j] for j, name in enumerate(self.names)}
        return Trace(
            trace_id,
            signals,
            dt=dt,
            units={n: str(u) for n, u in units.items() if n in signals},
            meta=dict(meta),
            params=dict(params or {}),
        )


class RecordSignals(gymnasium.Wrapper[Any, Any, Any, Any]):
    """Record ``info["signals"]`` of each episode; :meth:`trace` returns it as a Trace.

    The first sample is the one ``reset`` returns, then one per ``step``, so a trace of an
    episode of n steps has n + 1 samples. Every sample must carry the same signal names as
    the first; a missing or non-numeric signal is a :class:`BackendError` naming the step.

    Args:
        env: a ``gymnasium.Env`` (anything else is refused).
        meta: metadata added to every trace (backend name, campaign id ...).

    >>> import gymnasium as gym
    >>> class Counter(gym.Env):
    ...     observation_space = gym.spaces.Discrete(10)
    ...     action_space = gym.spaces.Discrete(2)
    ...     dt, signal_units = 0.5, {"n": "1"}
    ...     def reset(self, *, seed=None, options=None):
    ...         super().reset(seed=seed)
    ...         self.n = 0
    ...         return 0, {"signals": {"n": 0.0}}
    ...     def step(self, action):
    ...         self.n += 1
    ...         return self.n, 0.0, self.n == 3, False, {"signals": {"n": float(self.n)}}
    >>> rec = RecordSignals(Counter())
    >>> _ = rec.reset(seed=4)
    >>> while not rec.step(0)[2]: pass
    >>> tr = rec.trace("demo")
    >>> tr.signals["n"].tolist(), tr.dt, tr.units["n"], tr.meta["seed"], tr.meta["steps"]
    ([0.0, 1.0, 2.0, 3.0], 0.5, '1', 4, 3)
    """

    def __init__(
        self, env: gymnasium.Env[Any, Any], *, meta: Mapping[str, MetaValue] | None = None
    ) -> None:
        if not isinstance(env, gymnasium.Env):
            raise BackendConfigError(
                f"RecordSignals wraps a gymnasium.Env, found {type(env).__name__}"
            )
        super().__init__(env)
        self._meta: dict[str, MetaValue] = dict(meta or {})
        self._names: tuple[str, ...] = ()
        self._recorder = BatchRecorder(1)  # the runner's recorder, with one robot
        self._episodes = 0
        self._seed: int | None = None
        self._steps = 0
        self._terminated = False
        self._truncated = False
        self._outcome: str | None = None

    # ------------------------------------------------------------ gymnasium
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Any, dict[str, Any]]:
        """Reset the env and start a new recording with the reset sample."""
        obs, info = self.env.reset(seed=seed, options=options)
        sample = self._signals_of(info, "reset")
        self._names = tuple(sample)
        self._recorder.start()
        self._add(sample, "reset")
        self._episodes += 1
        self._seed = seed
        self._steps = 0
        self._terminated = self._truncated = False
        self._outcome = _outcome_of(info)
        return obs, info

    def step(self, action: Any) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        """Step the env and append its sample."""
        if not self._names:
            raise BackendError("RecordSignals.step() called before reset()")
        obs, reward, terminated, truncated, info = self.env.step(action)
        self._steps += 1
        sample = self._signals_of(info, f"step {self._steps}")
        if set(sample) != set(self._names):
            missing = sorted(set(self._names) - set(sample))
            extra = sorted(set(sample) - set(self._names))
            raise BackendError(
                f"{self._env_name()}: the signals changed at step {self._steps}: "
                f"missing {missing}, new {extra} (expected the names given at reset)"
            )
        self._add(sample, f"step {self._steps}")
        self._terminated, self._truncated = bool(terminated), bool(truncated)
        self._outcome = _outcome_of(info) or self._outcome
        return obs, reward, terminated, truncated, info

    # ------------------------------------------------------------- results
    def trace(
        self, trace_id: str | None = None, *, meta: Mapping[str, MetaValue] | None = None
    ) -> Trace:
        """The current (or just finished) episode as a Trace.

        ``meta`` holds the wrapper's ``meta``, then ``seed``, ``episode``, ``steps``,
        ``terminated``, ``truncated``, ``outcome`` (when the env reports one) and ``env``, then
        the ``meta`` given here. The default id is ``"<env>-seed<seed>-ep<episode>"``.
        """
        if not self._names:
            raise BackendError("RecordSignals.trace() called before any reset()")
        env_name = self._env_name()
        tid = trace_id or f"{env_name}-seed{self._seed}-ep{self._episodes}"
        all_meta: dict[str, MetaValue] = {
            **self._meta,
            "env": env_name,
            "seed": self._seed,
            "episode": self._episodes,
            "steps": self._steps,
            "terminated": self._terminated,
            "truncated": self._truncated,
        }
        if self._outcome is not None:
            all_meta["outcome"] = self._outcome
        all_meta.update(meta or {})
        units = _attr(self.env, "signal_units")
        dt = _attr(self.env, "dt")
        return self._recorder.trace(
            0,
            tid,
            dt=None if dt is None else float(dt),
            units={k: str(v) for k, v in dict(units or {}).items()},
            meta=all_meta,
        )

    # ------------------------------------------------------------- helpers
    def _env_name(self) -> str:
        spec = getattr(self.env, "spec", None)
        return str(spec.id) if spec is not None else type(self.env.unwrapped).__name__

    def _add(self, sample: Mapping[str, float], where: str) -> None:
        row = {name: np.array([value]) for name, value in sample.items()}
        for why in self._recorder.record(row, np.ones(1, dtype=bool)).values():
            raise BackendError(f"{self._env_name()}: {where}: {why}")

    def _signals_of(self, info: Mapping[str, Any], where: str) -> dict[str, float]:
        raw = info.get("signals") if isinstance(info, Mapping) else None
        if not isinstance(raw, Mapping) or not raw:
            raise BackendError(
                f"{self._env_name()}: {where} returned no info['signals'] mapping; a backend "
                "must report {name: float} at reset and every step"
            )
        out: dict[str, float] = {}
        for name, value in raw.items():
            try:
                number = float(value)
            except (TypeError, ValueError) as err:
                raise BackendError(
                    f"{self._env_name()}: {where}: signal {name!r} must be a number, found "
                    f"{value!r}"
                ) from err
            out[str(name)] = number
        return out


def _outcome_of(info: Mapping[str, Any]) -> str | None:
    outcome = info.get("outcome") if isinstance(info, Mapping) else None
    return None if outcome is None else str(outcome)


def _attr(env: gymnasium.Env[Any, Any], name: str) -> Any:
    """An attribute of the env or of the env it wraps (``get_wrapper_attr`` without raising)."""
    try:
        return env.get_wrapper_attr(name)
    except AttributeError:
        return None
