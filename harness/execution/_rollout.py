"""Run a work unit: up to K rollouts side by side, one batched policy call per step.

A :class:`RolloutRunner` is what every executor runs, in the driver (in-process) or inside a
Ray actor: it builds its backend and loads the policy once, then runs work units by seed.

Why results do not depend on the executor or the worker count: a unit covers the plan indices
``[start, start + K)`` and rollout ``i`` always runs in slot ``i - start`` (robot ``i - start``
of the backend's batched env); slots with no rollout to run (the plan's tail, or rollouts a
resumed run already holds) are filled with a copy of a real rollout whose result is dropped; and
the policy is always called on all K rows with per-row seeds (``policy.reset([seed_0, ...])``),
so a row's actions depend on that row alone.

Where a failure belongs is decided here, and only here, by which call raised. An exception of
any kind from the policy's ``reset`` or ``predict`` (its own bug, a :class:`PolicyError` the
sandbox or a remote adapter raises for a late, garbled or missing answer, a dead policy
process), and an answer that is not one valid action per row (wrong shape, outside the action
space, NaN), fail the rollouts that call served as ``POLICY_FAILED``: failures of that policy,
never retried. A batched call that raises fails every rollout still running in it (which row
caused it cannot be told); a malformed row fails its own rollout. What the backend raises or
reports (a simulator error, a signal missing or NaN) is the infrastructure's: ``ERROR`` for a
:class:`HarnessError`, and anything else propagates for the executor to retry.
"""

from __future__ import annotations

import json
import sys
import time
from collections.abc import Iterator, Mapping, Sequence
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from harness._files import load_json
from harness.errors import (
    AttachmentError,
    HarnessError,
    PolicyError,
    RobotLinkError,
    RolloutError,
)
from harness.execution._attachments import split_meta
from harness.execution._types import (
    PolicySource,
    RolloutResult,
    RolloutStatus,
    RolloutTask,
    WorkerConfig,
    WorkUnit,
)

if TYPE_CHECKING:
    from harness.policy import ActionSpec

__all__ = [
    "BatchEnv",
    "RolloutRunner",
    "check_worker_policy",
    "load_worker_policy",
    "make_batch_env",
    "probe_policy",
    "worker_batch",
]


class _BatchPolicy(Protocol):
    def predict(self, obs: np.ndarray) -> np.ndarray: ...

    def reset(self, seed: Any) -> None: ...


class BatchEnv(Protocol):
    """K robots stepped together (the shape of ``TurtleBot3NavVecEnv``), without auto-reset.

    ``infos["signals"]`` maps each signal to a (K,) array; ``infos["outcome"]`` holds K strings.
    A robot whose episode ended is not moved by later steps.
    """

    num_envs: int
    dt: float
    signal_units: Mapping[str, str]

    def reset(
        self, *, seeds: Sequence[int], options: Sequence[Mapping[str, Any]]
    ) -> tuple[np.ndarray, Mapping[str, Any]]: ...

    def step(
        self, actions: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, Mapping[str, Any]]: ...

    def close(self) -> None: ...


class _SingleEnvs:
    """K plain gymnasium envs behind the :class:`BatchEnv` interface (for simple backends)."""

    def __init__(self, envs: Sequence[Any]) -> None:
        self.envs = list(envs)
        self.num_envs = len(self.envs)
        first = self.envs[0]
        self.dt = _attr(first, "dt", None)
        self.signal_units: Mapping[str, str] = dict(_attr(first, "signal_units", {}))
        self.single_action_space = getattr(first, "action_space", None)
        self.single_observation_space = getattr(first, "observation_space", None)
        self._done = np.zeros(self.num_envs, dtype=bool)
        self._obs: list[np.ndarray] = []
        self._signals: list[Mapping[str, float]] = []
        self._outcome: list[str] = []
        self._meta: list[Mapping[str, Any]] = []

    def _infos(self) -> dict[str, Any]:
        names = list(self._signals[0])
        return {
            "signals": {
                n: np.array([s[n] for s in self._signals], dtype=np.float64) for n in names
            },
            "outcome": tuple(self._outcome),
            "trace_meta": tuple(self._meta),
        }

    def reset(
        self, *, seeds: Sequence[int], options: Sequence[Mapping[str, Any]]
    ) -> tuple[np.ndarray, Mapping[str, Any]]:
        self._obs, self._signals, self._outcome = [], [], []
        self._meta = [{} for _ in self.envs]
        for env, seed, opts in zip(self.envs, seeds, options, strict=True):
            obs, info = env.reset(seed=int(seed), options=dict(opts))
            self._obs.append(np.asarray(obs))
            self._signals.append(dict(info["signals"]))
            self._outcome.append(str(info.get("outcome", "running")))
        self._done[:] = False
        return np.stack(self._obs), self._infos()

    def step(
        self, actions: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, Mapping[str, Any]]:
        rewards = np.zeros(self.num_envs)
        terminated = np.zeros(self.num_envs, dtype=bool)
        truncated = np.zeros(self.num_envs, dtype=bool)
        for k, env in enumerate(self.envs):
            if self._done[k]:
                continue
            obs, reward, term, trunc, info = env.step(actions[k])
            self._obs[k] = np.asarray(obs)
            self._signals[k] = dict(info["signals"])
            self._outcome[k] = str(info.get("outcome", "running"))
            self._meta[k] = dict(info.get("trace_meta", {}))
            rewards[k], terminated[k], truncated[k] = reward, term, trunc
            self._done[k] = bool(term or trunc)
        return np.stack(self._obs), rewards, terminated, truncated, self._infos()

    def close(self) -> None:
        for env in self.envs:
            env.close()


def _attr(env: Any, name: str, default: Any) -> Any:
    value = getattr(env, name, None)
    if value is None:
        value = getattr(getattr(env, "unwrapped", None), name, None)
    return default if value is None else value


def worker_batch(backend: str, batch: int) -> int:
    """The batch one worker process runs: ``batch``, or fewer when the backend limits how many
    envs a process may hold (``envs_per_process``, 1 for stable-retro's one emulator).

    So a retro campaign runs one emulator per Ray actor, and in process one at a time.

    >>> worker_batch("pybullet/turtlebot3-nav", 10), worker_batch("retro/Airstriker-Genesis-v0", 10)
    (10, 1)
    """
    from harness.registry import envs_per_process

    limit = envs_per_process(backend)
    return batch if limit is None else max(1, min(batch, limit))


def make_batch_env(backend: str, params: Mapping[str, Any], k: int) -> BatchEnv:
    """K robots of ``backend`` (through ``harness.registry``): its batched env when it has one,
    else K of its single envs behind the same interface."""
    from harness.registry import envs_per_process, make_env, make_vec_env

    limit = envs_per_process(backend)
    if limit is not None and k > limit:
        raise RolloutError(
            f"backend {backend!r} allows {limit} env(s) per process, a worker was asked for {k}; "
            "cut the work with harness.execution.worker_batch"
        )

    vec = make_vec_env(backend, k, dict(params))
    if vec is not None:
        return vec  # type: ignore[no-any-return]
    return _SingleEnvs([make_env(backend, dict(params)) for _ in range(k)])


def load_worker_policy(
    source: PolicySource, *, observation_space: Any = None, action_space: Any = None
) -> _BatchPolicy:
    """Load the policy under test through ``harness.policy.load_policy``.

    Given the env's spaces, an ``onnx`` or ``remote`` policy is checked against them when it
    loads (its ``observation_shape`` and ``action_spec`` options).
    A callable's package is digested and compared with ``source.sha256`` by the process that
    imports it, before it imports anything of it (``harness.policy.CallablePolicy``).

    Raises:
        PolicyError: the checkpoint this worker sees is not the one the driver certifies.
    """
    from harness.errors import PolicyError
    from harness.policy import load_policy, policy_digest

    options: dict[str, Any] = dict(source.options)
    if source.kind == "callable":
        options["sha256"] = source.sha256
    elif source.sha256 is not None and source.path is not None:
        found = policy_digest(source.path)
        if found != source.sha256:
            import socket

            raise PolicyError(
                f"{source.path}: on {socket.gethostname()} this checkpoint has sha256 {found}, "
                f"but the campaign certifies {source.sha256}: every node must hold the same file"
            )
    shape, spec = getattr(observation_space, "shape", None), _action_spec(action_space)
    if source.kind in ("onnx", "remote"):  # the formats checked against the env's spaces
        options.update({} if shape is None else {"observation_shape": tuple(shape)})
        options.update({} if spec is None else {"action_spec": spec})
    return load_policy(
        source.kind, source.path, trust=source.trust, sandbox=source.sandbox, **options
    )


#: Batch sizes :func:`probe_policy` calls the policy with: one row catches a function of one
#: observation that indexes it (``obs[0]``), two rows one that unpacks it (``x, v = obs``).
PROBE_ROWS = (1, 2)


def probe_policy(policy: _BatchPolicy, observation: np.ndarray, kind: str) -> None:
    """Call the policy as a rollout does, on batches of one real ``observation`` (the
    scenario's first, :data:`PROBE_ROWS` rows), and check it answers one action per row. A
    policy that declares another ``observation_shape`` is not called (the caller names the
    mismatch).

    Raises:
        PolicyError: it raised, or answered another number of rows. For a ``callable`` the
            message begins "callable policies get a batch of shape (K, obs_dim)".
    """
    obs = np.asarray(observation)
    declared = getattr(policy, "observation_shape", None)
    if declared is not None and tuple(declared) != obs.shape:
        return
    for rows in PROBE_ROWS:
        batch = np.repeat(obs[None, ...], rows, axis=0)
        try:
            policy.reset(list(range(rows)))
            actions = np.asarray(policy.predict(batch))
            found = None if actions.shape[:1] == (rows,) else f"an answer of shape {actions.shape}"
        except Exception as err:  # the policy's own failure, reported before any rollout
            found = f"an error: {err}"
        if found is None:
            continue
        if kind == "callable":
            raise PolicyError(
                f"policy: callable policies get a batch of shape (K, obs_dim); found {found} "
                f"on a batch of shape {batch.shape} (the scenario's first observation, "
                f"{rows} row(s)); expected {rows} action(s)"
            )
        raise PolicyError(
            f"policy: on a batch of shape {batch.shape} (the scenario's first observation, "
            f"{rows} row(s)) the {kind} policy gave {found}; expected {rows} action(s)"
        )


#: Run with ``python -P -c``: no current-folder entry on its ``sys.path``. The observation to
#: probe the policy with (``probe_policy``), if any, comes as JSON on stdin.
_CHECK_POLICY = """
import json, sys
import numpy as np
from harness.errors import HarnessError
from harness.execution._rollout import load_worker_policy, probe_policy
from harness.execution._types import PolicySource
try:
    source = PolicySource(**json.loads(sys.argv[1]))
    policy = load_worker_policy(source)
    probe = json.loads(sys.stdin.read() or "null")
    if probe is not None:
        obs = np.asarray(probe["values"], dtype=probe["dtype"]).reshape(probe["shape"])
        probe_policy(policy, obs, source.kind)
except HarnessError as err:
    print(json.dumps({"error": type(err).__name__, "message": str(err)}))
except Exception as err:
    print(json.dumps({"error": "", "message": repr(err)}))
else:
    shape = getattr(policy, "observation_shape", None)
    print(json.dumps({"shape": None if shape is None else [int(n) for n in shape]}))
"""


def check_worker_policy(
    source: PolicySource, observation: np.ndarray | None = None
) -> tuple[int, ...] | None:
    """Load the policy as a worker will, in a child process, and return its observation shape;
    with ``observation``, call it there once on it (:func:`probe_policy`).

    The driver of a Ray campaign never rolls the policy out: loading it here would put torch
    (about 250 MB) into the driver for the whole run, so the check runs in a process of its own,
    which exits once it answered. The child runs with ``-P``: the current folder is not on its
    import path (a ``torch.py`` there stays a file).

    Raises:
        PolicyError: the policy cannot be loaded (the message is the one a worker would give).
    """
    import subprocess

    fields = {
        "kind": source.kind,
        "path": source.path,
        "options": dict(source.options),
        "sha256": source.sha256,
        "trust": source.trust,
        "sandbox": source.sandbox,
    }
    argv = [sys.executable, "-P", "-c", _CHECK_POLICY, json.dumps(fields)]
    probe = None
    if observation is not None:
        obs = np.asarray(observation)
        probe = {"values": obs.ravel().tolist(), "dtype": obs.dtype.str, "shape": obs.shape}
    try:
        done = subprocess.run(
            argv,
            input=json.dumps(probe),
            capture_output=True,
            text=True,
            check=False,
            timeout=600,
        )
    except (OSError, subprocess.SubprocessError) as err:
        raise PolicyError(f"policy: cannot start the process that loads it: {err!r}") from err
    try:
        answer = load_json(done.stdout.strip().splitlines()[-1])
    except (ValueError, IndexError) as err:
        raise PolicyError(
            f"policy: loading the {source.kind} policy killed the process that loads it (exit "
            f"status {done.returncode}): {done.stderr.strip()[-500:]}"
        ) from err
    if "error" in answer:
        if answer["error"]:
            raise PolicyError(answer["message"])
        raise PolicyError(f"policy: cannot load {source.kind} policy: {answer['message']}")
    shape = answer.get("shape")
    return None if shape is None else tuple(shape)


def _action_spec(space: Any) -> ActionSpec | None:
    """The backend's action space as an ``ActionSpec`` (Discrete from 0, Box), else ``None``."""
    from harness.policy import ActionSpec

    if space is None:
        return None
    try:
        return ActionSpec.from_space(space)
    except PolicyError:
        return None


class _Slot:
    """One robot of the batch: the rollout it runs (``None`` for padding) and its samples."""

    def __init__(self, task: RolloutTask | None) -> None:
        self.task = task
        self.outcome: str | None = None
        self.error: str | None = None
        self.done = task is None
        self.reported = False
        self.meta: dict[str, Any] = {}  # the backend's trace metadata, given as it ends
        self.attached: dict[str, dict[str, bytes]] = {}  # files the backend attached, by kind

        self.by_policy = False  # the failure is the policy's (POLICY_FAILED), not ERROR
        self.link_lost = False  # the robot stopped answering (LINK_LOST), not ERROR

    def fail(self, message: str, *, by_policy: bool = False, link_lost: bool = False) -> None:
        assert self.task is not None
        self.done = True
        self.by_policy = by_policy
        self.link_lost = link_lost
        self.error = f"rollout {self.task.index} (seed {self.task.seed}): {message}"


#: The longest failure message a policy's exception may put in a verdict.
_MESSAGE_CHARS = 500


def policy_failure(err: BaseException) -> str:
    """What a policy's exception says, as the verdict records it: on one line of printable
    characters, at most :data:`_MESSAGE_CHARS` of them (the exception's text is the vendor's:
    it must not forge a ``run.log`` line or drive a terminal).

    >>> policy_failure(ValueError("bad\\nrow \\x1b[2J"))
    'ValueError: bad row ?[2J'
    >>> policy_failure(PolicyError("late"))
    'late'
    """
    try:
        text = str(err)
    except Exception:  # a policy's exception whose __str__ raises
        text = "(its message cannot be read)"
    if not isinstance(err, PolicyError):
        text = f"{type(err).__name__}: {text}" if text else type(err).__name__
    text = "".join(c if c.isprintable() else "?" for c in " ".join(text.split()))
    return text if len(text) <= _MESSAGE_CHARS else text[: _MESSAGE_CHARS - 1] + "…"


def _scalars(meta: Any) -> dict[str, Any]:
    """The scalar entries of a backend's ``info["trace_meta"]`` (what a trace's meta holds)."""
    if not isinstance(meta, Mapping):
        return {}
    return {
        str(k): v for k, v in meta.items() if v is None or isinstance(v, str | int | float | bool)
    }


def _json_safe(value: Any) -> Any:
    return list(value) if isinstance(value, tuple) else value


class RolloutRunner:
    """Owns one batched backend of ``config.batch`` robots and one policy.

    Args:
        config: backend, scenario parameters, policy source and batch size.
        policy: an already loaded policy (skips ``load_worker_policy``).
    """

    def __init__(self, config: WorkerConfig, *, policy: _BatchPolicy | None = None) -> None:
        self.config = config
        self._env = make_batch_env(config.backend, config.params, config.batch)
        self._k = int(self._env.num_envs)
        self._space = getattr(self._env, "single_action_space", None)
        self._spec = _action_spec(self._space)
        if policy is None:
            observations = getattr(self._env, "single_observation_space", None)
            try:
                policy = load_worker_policy(
                    config.policy, observation_space=observations, action_space=self._space
                )
            except Exception:
                self._env.close()
                raise
        self._policy = policy
        self.policy = self._policy
        from harness.policy import ActionSpec

        answers = getattr(self._policy, "action_spec", None)  # the space the policy states
        if isinstance(answers, ActionSpec) and self._spec is not None and answers != self._spec:
            self._env.close()
            raise PolicyError(
                f"policy {self._policy!r} answers in {answers}, but backend "
                f"{config.backend!r} takes {self._spec} ({self._space})"
            )
        from harness.recording import BatchRecorder

        self._recorder = BatchRecorder(self._k)  # the samples of the unit being run
        self._units: Mapping[str, str] = dict(getattr(self._env, "signal_units", {}) or {})
        self._dt: float | None = getattr(self._env, "dt", None)

    def close(self) -> None:
        self._env.close()
        close_policy = getattr(self._policy, "close", None)
        if callable(close_policy):
            close_policy()  # a sandboxed policy's process, a remote policy's channel

    def run(self, unit: WorkUnit, *, attempt: int = 1) -> list[RolloutResult]:
        """Run every rollout of ``unit``; the results in plan order."""
        return sorted(self.run_iter(unit, attempt=attempt), key=lambda r: r.index)

    def run_iter(
        self, unit: WorkUnit, *, attempt: int = 1, deadline: float | None = None
    ) -> Iterator[RolloutResult]:
        """Run every rollout of ``unit``, yielding each result the step its rollout ends.

        A rollout its policy failed ends ``POLICY_FAILED`` (module docstring); one the backend
        failed with a HarnessError ends ``ERROR``; either way the others go on. Exceptions of
        other kinds from the backend (a simulator bug) propagate: the executor retries the
        rollouts not yielded yet.

        ``deadline`` (a ``time.monotonic()`` value): the first step that would begin after it
        is not taken, and the iteration ends with the rollouts still running not yielded (the
        caller reports them timed out). Checked between steps only: a step or policy call
        that never returns is not ended here (the policy's own deadlines bound its calls).
        """
        slots = [_Slot(None) for _ in range(self._k)]
        for task in unit.tasks:
            pos = task.index - unit.start
            if not 0 <= pos < self._k:
                raise RolloutError(
                    f"work unit {unit.number} (start {unit.start}) holds rollout {task.index}, "
                    f"outside the worker's batch of {self._k}"
                )
            slots[pos] = _Slot(task)
        self._recorder.start()
        pad = unit.tasks[0]
        runs = [s.task or pad for s in slots]
        seeds = [int(t.seed) for t in runs]
        options = [{k: _json_safe(v) for k, v in t.params.items()} for t in runs]
        try:
            obs, infos = self._env.reset(seeds=seeds, options=options)
        except HarnessError as err:
            for s in slots:
                if not s.done:
                    s.fail(f"reset failed: {err}", link_lost=isinstance(err, RobotLinkError))
        else:
            self._record(slots, infos, np.ones(self._k, dtype=bool), 0)
            try:
                self._policy.reset(seeds)
            except (Exception, SystemExit) as err:  # whatever the policy raises is its failure
                self._policy_failed(slots, f"the policy's reset failed: {policy_failure(err)}")
        yield from self._finished(slots, attempt)
        step = 0
        everyone = np.ones(self._k, dtype=bool)
        while not all(s.done for s in slots):
            if deadline is not None and time.monotonic() > deadline:
                return
            step += 1
            try:
                answer, valid, safe = self._actions(obs, slots)
            except (Exception, SystemExit) as err:  # whatever the policy raises is its failure
                self._policy_failed(slots, f"step {step}: the policy failed: {policy_failure(err)}")
                break
            for k in np.flatnonzero(~valid).tolist():
                if not slots[k].done:
                    slots[k].fail(
                        f"step {step}: the policy answered {_shown(answer[k])}, outside the "
                        f"action space {self._space}",
                        by_policy=True,
                    )
            yield from self._finished(slots, attempt)  # before the backend steps: never retried
            if all(s.done for s in slots):
                break  # every rollout still running got a malformed action: nothing to step
            try:
                obs, _r, terminated, truncated, infos = self._env.step(safe)
            except HarnessError as err:
                for s in slots:
                    if not s.done:
                        s.fail(f"step {step}: {err}", link_lost=isinstance(err, RobotLinkError))
                break
            active = infos.get("active")
            moved = everyone if active is None else np.asarray(active, dtype=bool)
            self._record(slots, infos, moved, step)
            ends = np.asarray(terminated, dtype=bool) | np.asarray(truncated, dtype=bool)
            outcomes = infos.get("outcome")
            metas = infos.get("trace_meta")
            for k in np.flatnonzero(moved & ends).tolist():
                s = slots[k]
                if not s.done:
                    s.done = True
                    s.outcome = None if outcomes is None else str(outcomes[k])
                    if metas is not None:
                        self._take_meta(s, metas[k])
            yield from self._finished(slots, attempt)
        yield from self._finished(slots, attempt)

    @staticmethod
    def _take_meta(s: _Slot, meta: Any) -> None:
        """Keep a backend's trace meta: its scalars, and the files it attached (if any)."""
        assert s.task is not None
        if not isinstance(meta, Mapping):
            return
        try:
            s.meta, s.attached = split_meta(s.task.trace_id, meta)
        except AttachmentError as err:
            s.meta = _scalars(meta)
            s.fail(f"the backend attached files that cannot be archived: {err}")

    def _finished(self, slots: Sequence[_Slot], attempt: int) -> Iterator[RolloutResult]:
        """Results of the rollouts that ended and were not handed out yet."""
        for k, s in enumerate(slots):
            if s.task is not None and s.done and not s.reported:
                s.reported = True
                yield self._result(k, s, attempt)

    @staticmethod
    def _policy_failed(slots: Sequence[_Slot], message: str) -> None:
        """A policy call failed: every rollout it served that is still running fails with it."""
        for s in slots:
            if not s.done:
                s.fail(message, by_policy=True)

    def _actions(
        self, obs: np.ndarray, slots: Sequence[_Slot]
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The policy's answer, which of its rows are valid actions, and the actions to step
        the backend with (the invalid rows replaced by a valid one; their results are dropped).

        Raises:
            PolicyError: the answer is not one action per observation row.
            Exception: whatever the policy's ``predict`` raised.
        """
        actions = np.asarray(self._policy.predict(obs))
        if actions.shape[:1] != (self._k,):
            raise PolicyError(
                f"expected one action per observation row ({self._k}), found an array of "
                f"shape {actions.shape}"
            )
        ok = self._valid_rows(actions)
        safe, good = actions, np.flatnonzero(ok)
        if good.size < self._k and good.size:
            safe = actions.copy()
            safe[~ok] = actions[good[0]]
        if not (ok & np.array([not s.done for s in slots], dtype=bool)).any():
            return actions, ok, safe  # nothing to step: every running row is malformed
        return actions, ok, safe if self._spec is None else self._spec.coerce(safe)

    def _valid_rows(self, actions: np.ndarray) -> np.ndarray:
        """Which rows are actions of the backend's space: ``ActionSpec.valid_rows`` (the one
        test of Discrete and Box actions, ``harness.policy``), else the space's ``contains``."""
        if self._spec is not None:
            return self._spec.valid_rows(actions)
        return np.array([self._valid(actions[k]) for k in range(self._k)], dtype=bool)

    def _valid(self, action: np.ndarray) -> bool:
        a = np.asarray(action)
        if np.issubdtype(a.dtype, np.floating) and not np.all(np.isfinite(a)):
            return False
        if self._space is None:
            return True
        return bool(self._space.contains(a.astype(self._space.dtype) if a.ndim else a.item()))

    def _record(
        self, slots: Sequence[_Slot], infos: Mapping[str, Any], moved: np.ndarray, step: int
    ) -> None:
        """Record this step's samples; each running robot that moved gets one."""
        take = moved & np.array([not s.done for s in slots], dtype=bool)
        for k, why in self._recorder.record(infos.get("signals"), take).items():
            slots[k].fail(f"step {step}: {why}")

    def _result(self, k: int, s: _Slot, attempt: int) -> RolloutResult:
        task = s.task
        assert task is not None
        if s.error is not None and not s.by_policy:
            status = RolloutStatus.LINK_LOST if s.link_lost else RolloutStatus.ERROR
            return RolloutResult(task.index, task.seed, status, error=s.error, attempts=attempt)
        # a policy-failed rollout keeps the samples before the failing call (the reset one at
        # least: the policy is reset after it is recorded)
        trace = self._recorder.trace(
            k,
            task.trace_id,
            dt=self._dt,
            units=self._units,
            meta={
                **s.meta,
                "index": task.index,
                "seed": task.seed,
                "backend": self.config.backend,
                "outcome": s.outcome,
                "steps": self._recorder.samples(k) - 1,
            },
            params=task.params,
        )
        if s.by_policy:
            return RolloutResult(
                task.index,
                task.seed,
                RolloutStatus.POLICY_FAILED,
                trace=trace,
                error=s.error,
                attempts=attempt,
            )
        return RolloutResult(
            task.index,
            task.seed,
            RolloutStatus.OK,
            trace=trace,
            attempts=attempt,
            attached=s.attached,
        )


def _shown(action: Any) -> str:
    """A malformed action as a message shows it (bounded: the policy chose its size)."""
    text = repr(np.asarray(action).tolist())
    return text if len(text) <= 80 else text[:79] + "…"
