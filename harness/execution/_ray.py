"""The Ray executor: one actor per worker, each owning its backends and its policy.

The driver keeps one work unit in flight per actor. The actor's ``run`` is a Ray generator that
yields each rollout's result the step it ends, and the driver waits on those streams with
``ray.wait``, so every rollout reaches the verifier the moment it finishes. An actor that dies
(a crashed process, a lost node) or runs a unit past its deadline is killed and replaced, and
the rollouts of its unit not delivered yet go back to the front of the queue for any actor to
take (in their original slots), up to ``retries`` times; after that each of them is reported as
not completed, with the reason.

Inside a :meth:`RayExecutor.session` (a night of checkpoints, a falsification's generations) the
actors a run leaves idle are kept for the next run instead of killed; one whose runner holds
another config builds it again in the same process (``_WorkerBody.configure``), which has
imported torch and the backend already.

Ray is imported only when a run starts (``harness.execution`` itself never imports it).
"""

from __future__ import annotations

import contextlib
import os
import re
import threading
import time
from collections import deque
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from typing import Any

from harness._lazy import require
from harness.errors import ExecutionError
from harness.execution._archive import log_stamp
from harness.execution._inprocess import LogSink, ResultSink
from harness.execution._ray_cleanup import EmbeddedRay, cleanup_stale_ray
from harness.execution._retry import give_up, next_attempt
from harness.execution._types import RolloutStatus, WorkerConfig, WorkUnit, robot_config

__all__ = ["RayExecutor"]

#: Seconds to wait for a first worker to come up before deciding none can.
_START_TIMEOUT_S = 120.0

#: Seconds to wait for a cluster's address to accept a connection before ``ray.init``, which
#: otherwise retries an unreachable address for minutes.
CONNECT_TIMEOUT_S = 10.0

#: What a worker of each policy kind imports to load its policy (torch alone is ~1 s).
_POLICY_MODULES = {"sb3": ("torch", "stable_baselines3"), "torchscript": ("torch",)}


def preload_modules(config: WorkerConfig) -> tuple[str, ...]:
    """The modules a worker for ``config`` imports before it can run a rollout: a local Ray
    instance imports them in its worker processes as they start, while the driver is still
    connecting (Ray's ``preload_python_modules``), instead of in the actor's constructor.

    >>> from harness.execution._types import PolicySource
    >>> preload_modules(WorkerConfig("pybullet/turtlebot3-nav", {}, PolicySource("sb3", "m.zip")))
    ('harness.execution._rollout', 'backends.pybullet', 'torch', 'stable_baselines3')
    """
    from harness.registry import resolve

    names = ["harness.execution._rollout"]
    try:
        target = resolve(config.backend)
    except Exception:  # an unknown backend: the worker's own import says why
        target = None
    if target is not None:
        factory = target.vec_factory if config.batch > 1 and target.vec_factory else target.factory
        names.append(factory.partition(":")[0])
    names += _POLICY_MODULES.get(config.policy.kind, ())
    return tuple(dict.fromkeys(names))


def check_reachable(address: str, timeout_s: float = CONNECT_TIMEOUT_S) -> None:
    """Fail fast, with the reason, when a Ray address does not accept TCP connections.

    ``auto`` (the address file ``ray start`` leaves) and ``local`` are Ray's to resolve.

    >>> check_reachable("127.0.0.1:1", timeout_s=2)
    Traceback (most recent call last):
    ...
    harness.errors.ExecutionError: cannot join the Ray cluster at 127.0.0.1:1: ...
    """
    import socket

    if address in ("auto", "local"):
        return
    hostport = address.split("://", 1)[-1]
    host, sep, port = hostport.rpartition(":")
    if not sep or not port.isdigit():
        raise ExecutionError(
            f"--address {address}: expected HOST:PORT (the GCS address `ray start --head` "
            "prints), 'auto' or 'ray://HOST:PORT'"
        )
    try:
        with socket.create_connection((host.strip("[]"), int(port)), timeout=timeout_s):
            pass
    except OSError as err:
        reason = "timed out" if isinstance(err, TimeoutError) else (err.strerror or str(err))
        raise ExecutionError(
            f"cannot join the Ray cluster at {address}: {reason} (within {timeout_s:g} s); is "
            "`ray start --head` running there, and is the port the GCS port it printed?"
        ) from err


#: Ray releases whose head start-up :func:`_lean_head` was checked against (``Node.__init__``
#: reads ``RayParams.no_monitor`` and ``include_log_monitor``; ``start_head_processes`` calls
#: ``start_api_server``). Another release starts the full head, and the monitors are killed
#: after ``ray.init`` as before (``tests/harness/execution/test_ray_prestart.py`` then fails).
LEAN_HEAD_RAY = ("2.61.",)

#: Ray's system config for a local instance the harness starts, on a release of
#: :data:`LEAN_HEAD_RAY` (both keys are in its ``ray_config_def.h``). A process's connection to
#: a local socket (the raylet's to its own object store, a worker's to the raylet) that comes
#: too early is tried again after ``raylet_client_connect_timeout_milliseconds`` (1000 ms by
#: default): 7 of 19 local starts measured on 2026-12-22 waited out that second between the
#: object store and the object manager, none of 13 with this. Every 100 ms, 100 times: the
#: same 10 s before giving up.
LOCAL_SYSTEM_CONFIG: dict[str, object] = {
    "raylet_client_connect_timeout_milliseconds": 100,
    "raylet_client_num_connect_attempts": 100,
}

_LEAN_LOCK = threading.Lock()


@contextlib.contextmanager
def _lean_head(ray: Any) -> Iterator[bool]:
    """While ``ray.init`` starts a local instance: start neither the autoscaler monitor, nor the
    log monitor, nor the dashboard head (about a CPU-second of Python each on start-up).

    A fixed local instance has nothing to autoscale; with ``log_to_driver=False`` nobody reads
    what the log monitor forwards; and with ``include_dashboard=False`` the dashboard head
    serves only usage statistics, yet ``ray.init`` waits for it to register. Actors, their
    deaths and ``ray.kill`` are the GCS's and the raylet's work. ``ray.init`` exposes none of
    this, so the head ``Node`` it creates is, for this call only, a subclass that sets Ray's
    own ``RayParams.no_monitor`` and ``include_log_monitor`` and starts no API server. Yields
    whether it could (a Ray release not in :data:`LEAN_HEAD_RAY`: no).
    """
    module: Any = getattr(getattr(ray, "_private", None), "node", None)
    base = getattr(module, "Node", None)
    version = str(getattr(ray, "__version__", ""))
    if base is None or not version.startswith(LEAN_HEAD_RAY):
        yield False
        return

    class _LeanHeadNode(base):  # type: ignore[misc, valid-type]
        def __init__(self, ray_params: Any, *args: Any, **kwargs: Any) -> None:
            if kwargs.get("head"):
                ray_params.update(no_monitor=True, include_log_monitor=False)
            super().__init__(ray_params, *args, **kwargs)

        def start_api_server(self, **_: Any) -> None:
            """No dashboard head (``ray.init`` then reports no dashboard URL)."""

    with _LEAN_LOCK:
        module.Node = _LeanHeadNode
        try:
            yield True
        finally:
            module.Node = base


def _stop_monitors(ray: Any, *, log_monitor: bool) -> None:
    """Kill the autoscaler monitor (and the log monitor) of the local instance this process
    started: a fixed local instance has nothing to autoscale, and with ``log_to_driver=False``
    nobody reads what the log monitor forwards. ``ray.shutdown`` would give the autoscaler
    monitor a second to exit on SIGTERM, which it never takes; killed, it costs nothing.
    Ray's own ``Node`` does the killing (a Ray without it: nothing happens). The fallback for a
    Ray release :func:`_lean_head` does not know, which starts them."""
    node = getattr(getattr(ray, "_private", None), "worker", None)
    node = getattr(node, "_global_node", None)
    if node is None or not node.is_head():
        return
    with contextlib.suppress(Exception):
        node.kill_monitor(check_alive=False)
        if log_monitor:
            node.kill_log_monitor(check_alive=False)


class _WorkerBody:
    """The actor: builds its runner once, then runs work units on request."""

    def __init__(self, config: WorkerConfig) -> None:
        from harness.execution._rollout import RolloutRunner

        self._runner: Any = RolloutRunner(config)

    def ready(self, kept: bool = False) -> str:
        """Where this worker runs; ``kept``: it ran the session's run before (``reuse``)."""
        import ray

        where = f"pid {os.getpid()}, node {ray.get_runtime_context().get_node_id()}"
        return f"{where}; kept from the run before" if kept else where

    def configure(self, config: WorkerConfig) -> str:
        """Close this worker's runner and build one for ``config`` (a session's next run, such
        as the night's next checkpoint): the process, with what it has imported, is kept."""
        from harness.execution._rollout import RolloutRunner

        old, self._runner = self._runner, None
        if old is not None:
            old.close()
        self._runner = RolloutRunner(config)
        return self.ready(kept=True)

    def observation_shape(self) -> list[int] | None:
        shape = getattr(self._runner.policy, "observation_shape", None)
        return None if shape is None else [int(n) for n in shape]

    def run(self, unit: WorkUnit, attempt: int) -> Iterator[Any]:
        # a generator method: Ray streams each rollout's result the moment it ends
        yield from self._runner.run_iter(unit, attempt=attempt)


_ACTOR_CLASS: Any = None


def _let_go(ray: Any, workers: Sequence[tuple[Any, Any]], keep: Any = None) -> None:
    """Kill these (actor, ready ref) workers, or hand each to ``keep`` (``park``) first, which
    says whether it took it. Each ready ref is read before it is dropped: a ref that holds an
    error (a ``configure`` that could not load the next policy) and is never read makes Ray
    print the traceback as an unhandled error when it is freed."""
    for actor, ready in workers:
        if ready is not None:
            with contextlib.suppress(Exception):
                ray.get(ready, timeout=0)
        if keep is None or not keep(actor):
            with contextlib.suppress(Exception):
                ray.kill(actor, no_restart=True)


_ANSI = re.compile(r"\x1b\[[0-9;]*m")


def _last_line(err: BaseException) -> str:
    """The line of a Ray error that says what went wrong (the end of the remote traceback)."""
    text = _ANSI.sub("", str(getattr(err, "error_msg", None) or err))
    lines = [line.strip() for line in text.splitlines() if line.strip()]
    return lines[-1] if lines else type(err).__name__


def _actor_class(ray: Any) -> Any:
    global _ACTOR_CLASS
    if _ACTOR_CLASS is None:
        _ACTOR_CLASS = ray.remote(_WorkerBody)
    return _ACTOR_CLASS


@dataclass
class _Slot:
    """One worker place: its current actor, and what it is doing."""

    number: int
    actor: Any = None
    ready_ref: Any = None
    ready: bool = False
    unit: WorkUnit | None = None
    attempt: int = 0
    stream: Any = None  # the ObjectRefGenerator of the unit being run
    delivered: set[int] = field(default_factory=set)
    deadline: float = float("inf")
    started: float = field(default_factory=time.monotonic)


class RayExecutor:
    """Run work units on Ray actors.

    Args:
        workers: number of actors (each takes ``cpus_per_worker`` CPUs).
        address: a Ray cluster to join (``ray.init(address=...)``); ``None`` joins the cluster
            named by ``RAY_ADDRESS`` if set, else starts a local instance with ``workers`` CPUs.
        cpus_per_worker: CPUs each actor reserves.
        robots: real robots, one actor each (``workers`` is then their number): actor n asks
            for the custom resource ``robot:<name>`` (so it lands on the node wired to that
            robot) and drives it with ``params["namespace"] = name``. A local instance this
            executor starts offers every ``robot:<name>`` itself.
    """

    name = "ray"

    def __init__(
        self,
        *,
        workers: int,
        address: str | None = None,
        cpus_per_worker: float = 1.0,
        robots: Sequence[str] = (),
    ) -> None:
        if workers < 1:
            raise ExecutionError(f"workers must be at least 1, found {workers}")
        self.robots = tuple(robots)
        if self.robots and workers != len(self.robots):
            raise ExecutionError(
                f"one worker per robot: {len(self.robots)} robots, found workers={workers}"
            )
        self.workers = workers
        self.address = address
        self.cpus_per_worker = cpus_per_worker
        self.embedded: EmbeddedRay | None = None  # the local instance this executor started
        # prestart(): a thread that starts Ray, keeps it (the processes it starts die with the
        # thread that forked them: PR_SET_PDEATHSIG) and shuts it down once released
        self._keeper: threading.Thread | None = None
        self._started = threading.Event()
        self._release = threading.Event()
        self._held = 0  # session()s open: Ray stays up between runs, and so do idle workers
        #: a session's idle workers, each with the config its runner was built for
        self._parked: list[tuple[Any, WorkerConfig]] = []
        self._start_error: BaseException | None = None
        self._start_log: list[str] = []
        self._warm_lock = threading.Lock()  # warm_up() against the keeper's start
        self._warm_config: WorkerConfig | None = None  # warm_up(): actors started early
        self._warm: list[tuple[Any, Any]] = []  # (actor, its ready ref), for _warm_config
        self._warm_started = 0.0  # time.monotonic() when they were asked for

    def prestart(self, config: WorkerConfig | None = None) -> None:
        """Start the local Ray instance in the background now, while the driver checks and
        plans; :meth:`run` picks it up, and the shutdown after the run no longer holds the
        driver (it signs while Ray stops); :meth:`close` waits for it. With ``config``, its
        worker processes start with the raylet and import what a worker for ``config`` needs
        (:func:`preload_modules`) while the driver connects.

        Nothing happens when the executor joins a cluster (``address`` or ``RAY_ADDRESS``),
        whose reachability is checked first, or when Ray is already up in this process.
        """
        if self._keeper is not None or self.address or os.environ.get("RAY_ADDRESS"):
            return
        ray = require("ray", "ray", "the Ray executor")
        if ray.is_initialized():
            return
        preload = () if config is None or self.robots else preload_modules(config)

        def keep() -> None:
            try:
                started = self._init(ray, self._start_log.append, preload)
                with self._warm_lock:
                    self._spawn_warm(ray)
                    self._started.set()
            except BaseException as err:  # handed to the thread that runs the campaign
                self._start_error = err
                return
            finally:
                self._started.set()
            self._release.wait()
            if started:
                self._shutdown(ray)

        self._keeper = threading.Thread(target=keep, name="ray-keeper", daemon=True)
        self._keeper.start()

    def warm_up(self, config: WorkerConfig) -> None:
        """After :meth:`prestart`: start the workers for ``config`` too, as soon as Ray is up
        (they load the backend and policy while the driver still checks the campaign); a
        :meth:`run` with the same config takes them. Nothing happens without prestart() or
        with robots (each worker is placed on its robot's node when the run starts)."""
        if self._keeper is None or self.robots:
            return
        with self._warm_lock:  # the keeper spawns them if Ray is not up yet
            stale: list[tuple[Any, Any]] = []
            if config != self._warm_config:  # left by a run that stopped before its rollouts
                stale, self._warm = self._warm, []
            self._warm_config = config
            started = self._started.is_set() and self._start_error is None
        if stale or started:
            ray = require("ray", "ray", "the Ray executor")
            _let_go(ray, stale)
            if started:
                self._spawn_warm(ray)

    def _spawn_warm(self, ray: Any) -> None:
        config = self._warm_config
        if config is None or self._warm or not ray.is_initialized():
            return
        actor_cls = _actor_class(ray)
        kept = [k for k in (self.reuse(config) for _ in range(self.workers)) if k is not None]
        for _ in range(self.workers - len(kept)):
            actor = actor_cls.options(
                num_cpus=self.cpus_per_worker, max_restarts=0, max_task_retries=0
            ).remote(config)
            self._warm.append((actor, actor.ready.remote()))
        self._warm += kept  # taken first (take_warm pops from the end): they are ready soonest
        self._warm_started = time.monotonic()

    def park(self, actor: Any, config: WorkerConfig) -> bool:
        """Keep an idle worker of a finished run for the session's next run (True), instead of
        killing it: not outside a session, nor with robots (each worker is its robot's), nor
        beyond ``workers`` of them (each holds its CPUs)."""
        if not self._held or self.robots or len(self._parked) >= self.workers:
            return False
        self._parked.append((actor, config))
        return True

    def reuse(self, config: WorkerConfig) -> tuple[Any, Any] | None:
        """A parked worker (and the ref that says it is ready) for ``config``: as it is when
        its runner was built for the same config, else built again for this one
        (``_WorkerBody.configure``): new backends and policy in a process that has imported
        them already, instead of a new process."""
        if not self._parked:
            return None
        actor, had = self._parked.pop()
        if had == config:
            return actor, actor.ready.remote(kept=True)
        return actor, actor.configure.remote(config)

    def _drop_parked(self, ray: Any) -> None:
        parked, self._parked = self._parked, []
        _let_go(ray, [(actor, None) for actor, _ in parked])

    def check_policy(self, config: WorkerConfig) -> tuple[int, ...] | None:
        """The policy's observation shape, as a worker :meth:`warm_up` started for ``config``
        loaded it (preflight then starts no process of its own to load it).

        Raises:
            PolicyError: that worker could not load the policy (the worker's message).
            LookupError: no worker was warmed up for ``config`` (check the policy elsewhere).
        """
        from harness.errors import PolicyError

        if self._keeper is None:
            raise LookupError("no worker was warmed up (prestart() was not called)")
        self._started.wait()
        if not self._warm or config != self._warm_config:
            raise LookupError("no warm worker for this config")
        ray = require("ray", "ray", "the Ray executor")
        actor, _ = self._warm[-1]
        try:
            shape = ray.get(actor.observation_shape.remote(), timeout=_START_TIMEOUT_S)
        except Exception as err:
            if not getattr(err, "actor_init_failed", False):
                raise LookupError(f"the warm worker did not answer: {_last_line(err)}") from err
            reason = re.sub(r"^[\w.]+(Error|Exception): ", "", _last_line(err))
            raise PolicyError(reason) from err
        return None if shape is None else tuple(shape)

    def take_warm(self, config: WorkerConfig) -> tuple[Any, Any] | None:
        """A worker :meth:`warm_up` started for ``config`` (and its ready ref), if any left."""
        if self._warm and config == self._warm_config:
            return self._warm.pop()
        return None

    def _join_start(self, log: LogSink) -> bool:
        """Wait for :meth:`prestart`'s Ray to be up (its log lines go to ``log``)."""
        self._started.wait()
        for line in self._start_log:
            log(line)
        self._start_log = []
        if self._start_error is not None:
            err, self._start_error = self._start_error, None
            raise err
        return False  # the keeper thread stops it

    def _drop_warm(self, ray: Any, keep_as: WorkerConfig | None = None) -> None:
        """Let the warm workers go; with ``keep_as``, a session keeps them (``park``) as
        workers of that config."""
        warm, self._warm, self._warm_config = self._warm, [], None
        keep = None if keep_as is None else (lambda actor: self.park(actor, keep_as))
        _let_go(ray, warm, keep)

    def close(self) -> None:
        """Stop the Ray instance :meth:`prestart` started and wait until it is down."""
        keeper, self._keeper = self._keeper, None
        if keeper is not None:
            self._release.set()
            keeper.join()

    def alive(self) -> bool:
        """False once the local Ray instance this process started has lost one of its own
        processes (the GCS, the raylet): a session's later runs then need a new instance.
        True while Ray is not up, or was joined (a cluster's health is the cluster's)."""
        if self.embedded is None:
            return True
        ray = require("ray", "ray", "the Ray executor")
        node = getattr(getattr(ray, "_private", None), "worker", None)
        node = getattr(node, "_global_node", None)
        if node is None or not node.is_head():
            return True
        try:
            return not node.dead_processes()
        except Exception:  # a Ray whose Node says nothing of it: assume it is up
            return True

    def preflight(self) -> None:
        """Check, before a run folder exists, that the cluster to join answers at all."""
        address = self.address or os.environ.get("RAY_ADDRESS") or None
        if address:
            check_reachable(address)

    def _connect(self, ray: Any, log: LogSink) -> bool:
        """Join or start Ray; returns True when this call started it (and so must stop it)."""
        if self._keeper is not None:
            return self._join_start(log)
        return self._init(ray, log)

    def _init(self, ray: Any, log: LogSink, preload: Sequence[str] = ()) -> bool:
        if ray.is_initialized():
            return False
        address = self.address or os.environ.get("RAY_ADDRESS") or None
        common = {"include_dashboard": False, "log_to_driver": False, "logging_level": "ERROR"}
        if address:
            check_reachable(address)
        else:
            killed = cleanup_stale_ray()
            if killed:
                log(f"killed {len(killed)} processes a killed run's Ray instance left: {killed}")
        try:
            if address:
                ray.init(address=address, **common)
                log(f"joined the Ray cluster at {address}")
            else:
                # "local": a fresh instance even when `ray start` left one running on this machine
                began = time.time()
                cpus = max(1, int(self.workers * self.cpus_per_worker))
                resources = {f"robot:{r}": 1.0 for r in self.robots}
                system: dict[str, Any] = {}
                if preload:  # workers start with the raylet, importing these meanwhile
                    system = {"enable_worker_prestart": True, "preload_python_modules": preload}
                with _lean_head(ray) as lean:
                    if lean:  # a release these keys were checked against
                        system = {**LOCAL_SYSTEM_CONFIG, **system}
                    ray.init(
                        address="local",
                        num_cpus=cpus,
                        resources=resources or None,
                        _system_config=system or None,
                        **common,
                    )
                if not lean:
                    _stop_monitors(ray, log_monitor=True)
                self.embedded = EmbeddedRay()
                self.embedded.record()
                log(
                    f"started a local Ray instance with {self.workers} worker CPUs in "
                    f"{time.time() - began:.2f} s (from {log_stamp(began)})"
                )
        except Exception as err:
            where = f"the Ray cluster at {address}" if address else "a local Ray instance"
            raise ExecutionError(f"cannot start or join {where}: {err}") from err
        return True

    @contextlib.contextmanager
    def session(self, log: LogSink) -> Iterator[None]:
        """Keep Ray up across several :meth:`run` calls (a search runs one per generation, a
        night one per checkpoint). A Ray :meth:`prestart` started stays up until the session
        ends (then :meth:`close` stops it), not just until the first run."""
        ray = require("ray", "ray", "the Ray executor")
        # a prestart()ed Ray is the keeper thread's to start and stop; else this joins or starts
        started = False if self._keeper is not None else self._connect(ray, log)
        self._held += 1
        try:
            yield
        finally:
            self._held -= 1
            if not self._held:
                self._drop_parked(ray)
                self._release.set()  # the keeper (if any) stops its Ray
            if started:
                self._shutdown(ray)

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
        ray = require("ray", "ray", "the Ray executor")
        started = self._connect(ray, log)
        if self._warm_config != config:
            self._drop_warm(ray)  # warmed for another config: free their CPUs
        try:
            scheduler = _Scheduler(ray, self, config, units, retries, timeout_s, on_result, log)
            scheduler.stop = stop  # set by a sequential run once settled: the actors are killed
            scheduler.run()
        finally:
            self._drop_warm(ray, keep_as=config)  # warm workers no slot took: kept, or killed
            if started:
                self._shutdown(ray)
            if not self._held:
                self._release.set()  # a prestart()ed Ray stops while the driver signs

    def _shutdown(self, ray: Any) -> None:
        """Stop the Ray instance this executor started, and forget its record."""
        if self.embedded is not None:
            _stop_monitors(ray, log_monitor=False)
        ray.shutdown()
        if self.embedded is not None:
            self.embedded.forget()
            self.embedded = None


class _Scheduler:
    stop: threading.Event | None = None

    def __init__(
        self,
        ray: Any,
        executor: RayExecutor,
        config: WorkerConfig,
        units: Sequence[WorkUnit],
        retries: int,
        timeout_s: float | None,
        on_result: ResultSink,
        log: LogSink,
    ) -> None:
        self.ray = ray
        self.executor = executor
        self.config = config
        self.queue: deque[tuple[WorkUnit, int]] = deque((u, 1) for u in units)
        self.retries = retries
        self.timeout_s = timeout_s
        self.on_result = on_result
        self.log = log
        self.slots = [_Slot(n) for n in range(min(executor.workers, max(1, len(units))))]
        self.start_failures = 0
        self.ever_ready = False

    # -- actors ---------------------------------------------------------------------------

    def _spawn(self, slot: _Slot) -> None:
        warm = None if self.executor.robots else self.executor.take_warm(self.config)
        if warm is not None:
            slot.actor, slot.ready_ref = warm
            slot.ready = False
            slot.started = self.executor._warm_started
            return
        kept = None if self.executor.robots else self.executor.reuse(self.config)
        if kept is not None:
            slot.actor, slot.ready_ref = kept
            slot.ready = False
            slot.started = time.monotonic()
            return
        actor_cls = _actor_class(self.ray)
        config, resources = self.config, None
        if self.executor.robots:
            robot = self.executor.robots[slot.number]
            config = robot_config(config, robot)
            resources = {f"robot:{robot}": 1.0}
        slot.actor = actor_cls.options(
            num_cpus=self.executor.cpus_per_worker,
            max_restarts=0,
            max_task_retries=0,
            resources=resources,
        ).remote(config)
        slot.ready_ref = slot.actor.ready.remote()
        slot.ready = False
        slot.started = time.monotonic()

    def _replace(self, slot: _Slot) -> None:
        if slot.actor is not None:
            try:
                self.ray.kill(slot.actor, no_restart=True)
            except Exception as err:  # the actor may be gone already
                self.log(f"worker {slot.number}: kill after failure: {err!r}")
        slot.actor = None
        slot.ready = False
        slot.unit = None
        slot.stream = None
        slot.deadline = float("inf")
        if self.queue or any(s.unit is not None for s in self.slots):
            self._spawn(slot)

    def _deadline(self, unit: WorkUnit) -> float:
        if self.timeout_s is None:
            return float("inf")
        return time.monotonic() + self.timeout_s * len(unit.tasks)

    # -- the loop -------------------------------------------------------------------------

    def run(self) -> None:
        if not self.queue:
            return
        for slot in self.slots:
            self._spawn(slot)
        try:
            while self.queue or any(s.unit is not None for s in self.slots):
                if self.stop is not None and self.stop.is_set():
                    self.log("stop requested: the workers are stopped")
                    break
                self._dispatch()
                self._wait_once()
                self._check_start()
        finally:
            for slot in self.slots:
                idle = slot.actor is not None and slot.unit is None  # ready, or still starting
                if idle and self.executor.park(slot.actor, self.config):
                    continue  # the session's next run takes it
                if slot.actor is not None:
                    try:
                        self.ray.kill(slot.actor, no_restart=True)
                    except Exception as err:
                        self.log(f"worker {slot.number}: kill at shutdown: {err!r}")

    def _dispatch(self) -> None:
        for slot in self.slots:
            if not self.queue:
                return
            if slot.actor is None:
                self._spawn(slot)  # a place left empty when there was nothing to run
            elif slot.ready and slot.unit is None:
                unit, attempt = self.queue.popleft()
                slot.unit, slot.attempt = unit, attempt
                slot.stream = slot.actor.run.remote(unit, attempt)
                slot.delivered = set()
                slot.deadline = self._deadline(unit)

    def _wait_once(self) -> None:
        waitables: list[Any] = []
        owners: dict[int, tuple[_Slot, bool]] = {}
        for slot in self.slots:
            if slot.actor is not None and not slot.ready:
                waitables.append(slot.ready_ref)
                owners[id(slot.ready_ref)] = (slot, True)
            elif slot.stream is not None:
                waitables.append(slot.stream)
                owners[id(slot.stream)] = (slot, False)
        if not waitables:
            time.sleep(0.05)
            return
        now = time.monotonic()
        next_deadline = min((s.deadline for s in self.slots), default=float("inf"))
        wait_s = min(max(0.0, next_deadline - now), 1.0)
        done, _ = self.ray.wait(waitables, num_returns=1, timeout=wait_s)
        for item in done:
            slot, starting = owners[id(item)]
            if starting:
                self._on_ready(slot, item)
            elif slot.stream is item:
                self._on_streamed(slot)
        now = time.monotonic()
        for slot in self.slots:
            if slot.unit is not None and now > slot.deadline:
                assert self.timeout_s is not None
                budget = self.timeout_s * len(slot.unit.tasks)
                self._failed(
                    slot, RolloutStatus.TIMEOUT, f"worker timed out (no result within {budget:g} s)"
                )

    def _on_ready(self, slot: _Slot, ref: Any) -> None:
        try:
            where = self.ray.get(ref)
        except Exception as err:
            self.start_failures += 1
            reason = _last_line(err)
            self.log(f"worker {slot.number} failed to start: {reason}")
            if getattr(err, "actor_init_failed", False):
                # its own constructor raised (bad checkpoint, unknown backend): so will every one
                raise ExecutionError(f"the Ray workers cannot start: {reason}") from err
            if not self.ever_ready and self.start_failures > self.retries + len(self.slots):
                raise ExecutionError(f"no Ray worker could start; the last said: {reason}") from err
            self._replace(slot)
            return
        slot.ready = True
        if not self.ever_ready and self.executor.embedded is not None:
            self.executor.embedded.record()  # the runtime-env agent has started workers by now
        self.ever_ready = True
        took = time.monotonic() - slot.started
        self.log(f"worker {slot.number} ready ({where}) {took:.2f} s after it was started")

    def _on_streamed(self, slot: _Slot) -> None:
        """The next result of a slot's unit is in (or the unit is over, or its worker died)."""
        unit = slot.unit
        assert unit is not None
        try:
            ref = next(slot.stream)
        except StopIteration:
            slot.unit = None
            slot.stream = None
            slot.deadline = float("inf")
            return
        try:
            result = self.ray.get(ref)
        except Exception as err:
            self.log(f"unit {unit.number}: {_last_line(err)}")
            self._failed(slot, RolloutStatus.CRASHED, f"worker died: {type(err).__name__}")
            return
        slot.delivered.add(result.index)
        self.on_result(result)

    def _failed(self, slot: _Slot, status: RolloutStatus, reason: str) -> None:
        """Replace the slot's actor; the rollouts of its unit not delivered yet go again."""
        unit, attempt = slot.unit, slot.attempt
        assert unit is not None
        left = [t.index for t in unit.tasks if t.index not in slot.delivered]
        self.log(f"unit {unit.number} {left} attempt {attempt}: {reason}")
        slot.unit = None
        again = next_attempt(
            unit, slot.delivered, attempt, self.retries, (status, reason), self.on_result
        )
        if again is not None:
            self.queue.appendleft(again)
        self._replace(slot)

    def _check_start(self) -> None:
        """Stop waiting when no worker is up and none has come up for ``_START_TIMEOUT_S``."""
        if any(s.ready for s in self.slots):
            return
        newest = max((s.started for s in self.slots if s.actor is not None), default=None)
        if newest is None or time.monotonic() - newest <= _START_TIMEOUT_S:
            return
        message = (
            f"no Ray worker became ready within {_START_TIMEOUT_S:g} s; does the cluster "
            f"have {self.executor.cpus_per_worker:g} free CPU per worker?"
        )
        if not self.ever_ready:
            raise ExecutionError(message)
        self.log(message)  # workers ran, then the cluster lost them all: report, do not hang
        while self.queue:
            unit, attempt = self.queue.popleft()
            give_up(
                unit, RolloutStatus.CRASHED, "no Ray worker left to run it", attempt, self.on_result
            )
