"""Values the execution engine passes between the driver, its workers and the run directory."""

from __future__ import annotations

import abc
import dataclasses
import enum
import threading
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, ClassVar, Self

if TYPE_CHECKING:
    from harness.traces import Trace

#: Scalar values a scenario parameter, a policy option or a trace's meta entry may take.
Scalar = str | int | float | bool | None


class RolloutStatus(enum.Enum):
    """How one rollout ended.

    ``OK`` rollouts count as a pass or a fail of each rule; ``POLICY_FAILED`` ones count as a
    fail of every rule (the policy raised, answered late or malformed, or its process died:
    ``harness.execution._rollout`` draws that line). Both carry a trace (a policy-failed
    rollout's holds the samples up to its failure). The other statuses are *incomplete*: an
    infrastructure fault, no trace, in no requirement's count.
    """

    OK = "ok"
    POLICY_FAILED = "policy_failed"  # the policy failed during the rollout: a failure of it
    ERROR = "error"  # the backend or the harness failed (a NaN signal, a simulator error...)
    LINK_LOST = "link_lost"  # the robot stopped answering (the backend's RobotLinkError)
    CRASHED = "crashed"  # its worker died on every attempt
    TIMEOUT = "timeout"  # it ran past its timeout on every attempt
    STOPPED = "stopped"  # the campaign stopped before it had a result (on_incomplete: stop)


@dataclass(frozen=True)
class RolloutTask:
    """One planned rollout: its place in the plan, its seed and its scenario parameters.

    Mirrors ``harness.campaign.RolloutSpec`` so that the engine needs nothing but this value.
    """

    index: int
    seed: int
    params: Mapping[str, Any] = field(default_factory=dict)

    @property
    def trace_id(self) -> str:
        """The trace id of this rollout: fixed by its plan index, so resume can find it.

        >>> RolloutTask(7, 123).trace_id
        'rollout-00007'
        """
        return f"rollout-{self.index:05d}"


@dataclass(frozen=True)
class RolloutResult:
    """What one rollout produced. ``trace`` is set for ``OK`` (the whole episode) and for
    ``POLICY_FAILED`` (the samples recorded before the failing policy call); ``error`` says why
    a rollout is not ``OK``.

    ``attached`` holds the bytes of the files the backend attached to the trace, by kind
    (``{"bag": {"metadata.yaml": b"..."}}``; ``harness.execution._attachments``): they travel
    with the result from the worker to the driver, which archives them beside the trace.
    """

    index: int
    seed: int
    status: RolloutStatus
    trace: Trace | None = None
    error: str | None = None
    attempts: int = 1
    attached: Mapping[str, Mapping[str, bytes]] = field(default_factory=dict)

    @property
    def complete(self) -> bool:
        """Whether the rollout ran to the end of its episode (a pass or fail of each rule)."""
        return self.status is RolloutStatus.OK

    @property
    def incomplete(self) -> bool:
        """Whether the rollout counts in no requirement (an infrastructure fault)."""
        return self.status not in (RolloutStatus.OK, RolloutStatus.POLICY_FAILED)


@dataclass(frozen=True)
class PolicySource:
    """How a worker loads the policy under test (passed to ``harness.policy.load_policy``).

    ``sha256`` is the checkpoint the driver certifies: a worker whose file at ``path`` has other
    bytes (another node holding another version) refuses to run instead of rolling it out.
    ``trust`` is the campaign's ``policy.trust``; ``sandbox`` is false only under
    ``--unsandboxed``.
    """

    kind: str
    path: str | None = None
    options: Mapping[str, Scalar] = field(default_factory=dict)
    sha256: str | None = None
    trust: str = "data"
    sandbox: bool = True


@dataclass(frozen=True)
class WorkerConfig:
    """Everything a worker needs to build its backend(s) and policy once, before any rollout.

    Attributes:
        backend: registry name of the scenario backend (``"rover/TurtleBot3Nav-v0"``).
        params: scenario parameters shared by every rollout (per-rollout ones ride on the task).
        policy: how to load the policy.
        batch: rollouts a worker runs side by side (one batched policy call per step).

    A worker imports nothing from the campaign's folder or the driver's current folder: a
    callable policy comes from the installed environment or from its own ``policy.path``.
    """

    backend: str
    params: Mapping[str, Any]
    policy: PolicySource
    batch: int = 8


@dataclass(frozen=True)
class WorkUnit:
    """A fixed group of consecutive plan entries run together by one worker.

    Unit ``n`` covers plan indices ``[n * batch, (n + 1) * batch)`` (``start = n * batch``);
    rollout ``i`` always runs in slot ``i - start``. Units are cut from the plan by index alone,
    so the same rollouts share a batch, in the same slots, whatever the number of workers, the
    executor, or the order in which units finish. A resumed run keeps only the missing tasks.
    """

    number: int
    start: int
    tasks: tuple[RolloutTask, ...]

    @property
    def indices(self) -> tuple[int, ...]:
        return tuple(t.index for t in self.tasks)


def cut_units(tasks: Sequence[RolloutTask], batch: int) -> tuple[WorkUnit, ...]:
    """Group rollouts into the work units of ``batch`` plan indices they fall in.

    >>> [u.indices for u in cut_units([RolloutTask(i, i) for i in range(5)], 2)]
    [(0, 1), (2, 3), (4,)]
    >>> [(u.start, u.indices) for u in cut_units([RolloutTask(1, 1), RolloutTask(4, 4)], 2)]
    [(0, (1,)), (4, (4,))]
    """
    if batch < 1:
        raise ValueError(f"batch must be at least 1, found {batch}")
    groups: dict[int, list[RolloutTask]] = {}
    for task in sorted(tasks, key=lambda t: t.index):
        groups.setdefault(task.index // batch, []).append(task)
    return tuple(WorkUnit(n, n * batch, tuple(g)) for n, g in sorted(groups.items()))


def robot_config(config: WorkerConfig, robot: str) -> WorkerConfig:
    """``config`` for the worker wired to ``robot``: its scenario ``namespace`` is the robot's.

    >>> robot_config(WorkerConfig("ros2/x", {"reset": "none"}, PolicySource("sb3")), "tb3_1").params
    {'reset': 'none', 'namespace': 'tb3_1'}
    """
    return dataclasses.replace(config, params={**config.params, "namespace": robot})


#: Called in the driver with each rollout result as soon as it is known.
ResultSink = Callable[[RolloutResult], None]
#: Called with one line for ``run.log`` when something worth recording happens.
LogSink = Callable[[str], None]


class Executor(abc.ABC):
    """Runs work units and hands every rollout result to ``on_result`` as it arrives.

    Used as a context manager (``with executor:``, which may nest), an executor keeps what it
    brings up (a Ray instance, its idle workers) from one :meth:`run` to the next and releases
    it when the outermost block ends (:meth:`close`): a night runs its checkpoints that way, a
    falsification search its generations. Outside a ``with`` block each :meth:`run` releases
    what it brought up before it returns. Only :meth:`run` must be implemented; the other
    methods do nothing by default.
    """

    #: The executor's name in ``run.log`` and in ``--executor``.
    name: ClassVar[str]
    _holders = 0  # the open ``with`` blocks

    @property
    def held(self) -> bool:
        """Whether a ``with`` block keeps what this executor brings up between runs."""
        return self._holders > 0

    def __enter__(self) -> Self:
        self._holders += 1
        return self

    def __exit__(self, *exc_info: object) -> None:
        self._holders -= 1
        if not self._holders:
            self.close()

    def prepare(self, config: WorkerConfig) -> None:
        """Get ready to run ``config``'s units, before the run folder exists: fail now when
        the executor cannot run at all, and inside a ``with`` block begin bringing up the
        workers (returning at once), so they load the backend and policy while the driver
        checks the campaign; the next :meth:`run` of ``config`` uses them.

        Raises:
            ExecutionError: the executor cannot run (a cluster address that does not answer).
        """
        del config

    def policy_shape(self, config: WorkerConfig, observation: Any = None) -> tuple[int, ...] | None:
        """The observation shape ``config``'s policy declares (``None``: none), as a worker
        :meth:`prepare` started loaded it, so the driver need not load the policy itself; with
        ``observation``, that worker first calls the policy on it (``probe_policy``).

        Raises:
            PolicyError: that worker could not load the policy (its message).
            LookupError: no worker was started for ``config`` (check the policy elsewhere).
        """
        del observation
        raise LookupError(f"executor {self.name} started no worker for {config.backend}")

    @abc.abstractmethod
    def run(
        self,
        config: WorkerConfig,
        units: Sequence[WorkUnit],
        *,
        retries: int,
        timeout_s: float | None,
        on_result: ResultSink,
        log: LogSink,
        stop: threading.Event | None = None,
    ) -> None:
        """Run ``units``; once ``stop`` is set, start no new rollout and return soon."""

    def close(self) -> None:  # noqa: B027 (a no-op default, not an abstract method)
        """Release what this executor brought up, and return once it is down."""
