"""One certification campaign end to end: plan, execute, verify as traces arrive, sign.

:func:`run_campaign` is what ``rover-harness run`` calls. It plans the rollouts, skips those a
resumed run directory already holds, hands the rest to an executor in fixed work units, archives
and verifies each trace as it arrives, then writes the metrics, the status of every rollout that
did not complete, the manifest and the signed verdict.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Protocol

from harness._files import file_sha256
from harness.certification._preflight import preflight
from harness.certification._registration import RunSigner, record_run_outcome, register_for_run
from harness.certification._sequential import SequentialState
from harness.errors import ExecutionError
from harness.execution import (
    Executor,
    PolicySource,
    RolloutResult,
    RolloutStatus,
    RolloutTask,
    RuleProgress,
    RunDir,
    StreamingVerifier,
    TraceRecord,
    WorkerConfig,
    cut_units,
    worker_batch,
)
from harness.metrics import outcome_counts, trace_outcome
from harness.traces import max_samples
from harness.verdict import judged_requirements, spent_note

if TYPE_CHECKING:
    from harness.campaign import Campaign, PopulationRecord, ScenarioPopulation
    from harness.metrics import MetricsReport
    from harness.registry import EnvCode
    from harness.rules import RuleSet
    from harness.verdict import DesignRecord, Outcome, RegistryRecord, RequirementResult

__all__ = ["DEFAULT_BATCH", "Progress", "RunResult", "default_run_dir", "run_campaign"]

#: Rollouts a worker runs side by side when the campaign does not say (``execution.batch``).
DEFAULT_BATCH = 8


class Progress(Protocol):
    """What the run reports to a display (the CLI's rich progress bar)."""

    def start(self, *, total: int, done: int, rules: Sequence[RuleProgress]) -> None: ...

    def update(self, result: RolloutResult, rules: Sequence[RuleProgress]) -> None: ...

    def stop(self) -> None: ...


@dataclass(frozen=True)
class RunResult:
    """What a campaign run produced (everything is also in ``run_dir``).

    Attributes:
        run_dir: the run directory.
        outcome: the verdict's outcome (``harness.verdict.Outcome``).
        requirements: per-requirement results, as ``harness.verdict.decide`` returned them.
        metrics: the ``harness.metrics.MetricsReport`` (``None`` when no rollout completed);
            ``metrics.json`` in ``run_dir`` holds its JSON.
        planned: rollouts in the plan.
        completed: rollouts with an archived, verified trace.
        incomplete: rollouts that did not complete, each with the reason.
        policy_failed: rollouts the policy failed (a violation of every requirement), each
            with its partial trace's record (``failure`` says why).
        ran: rollouts this invocation ran (a resumed run skips the archived ones).
        verdict_path: the signed verdict.
        new_key: the per-user default signing key, when this run created it.
        elapsed_s: wall time of this invocation.
        verifier_busy_s: part of it spent evaluating rules.
        outcomes: how the planned rollouts ended (``harness.metrics.outcome_counts``).
        population: the scenario population the verdict's claim is about.
        registry: the verdict's account of the registered runs of this policy and claim
            (``harness.verdict.RegistryRecord``); ``registry_note`` says why the outcome was
            held at INCONCLUSIVE by it (the claim's error spent), else ``None``.
    """

    run_dir: Path
    outcome: Outcome
    requirements: tuple[RequirementResult, ...]
    metrics: MetricsReport | None
    planned: int
    completed: int
    incomplete: tuple[RolloutResult, ...]
    ran: int
    verdict_path: Path
    new_key: Path | None
    elapsed_s: float
    verifier_busy_s: float
    outcomes: Mapping[str, int] = field(default_factory=dict)
    policy_failed: tuple[TraceRecord, ...] = ()
    population: PopulationRecord | None = None
    registry: RegistryRecord | None = None
    registry_note: str | None = None

    @property
    def exit_status(self) -> int:
        """0 certified, 1 not certified, 3 inconclusive."""
        from harness.verdict import exit_status

        return exit_status(self.outcome)

    def to_json(self) -> dict[str, object]:
        """The result as JSON (what ``rover-harness run --json`` prints)."""
        return {
            "outcome": self.outcome.value,
            "exit_status": self.exit_status,
            "requirements": [
                r.model_dump(mode="json", exclude={"passed"}) for r in self.requirements
            ],
            "planned": self.planned,
            "completed": self.completed,
            "incomplete": [
                {"index": r.index, "seed": r.seed, "status": r.status.value, "reason": r.error}
                for r in self.incomplete
            ],
            "policy_failed": [
                {"index": r.index, "seed": r.seed, "reason": r.failure} for r in self.policy_failed
            ],
            "ran": self.ran,
            "run_dir": str(self.run_dir),
            "verdict": str(self.verdict_path),
            "new_key": str(self.new_key) if self.new_key is not None else None,
            "elapsed_s": round(self.elapsed_s, 3),
            "registry": (
                None
                if self.registry is None
                else {**self.registry.model_dump(mode="json"), "note": self.registry_note}
            ),
            "metrics": (
                None
                if self.metrics is None
                else {**self.metrics.model_dump(mode="json"), "outcomes": dict(self.outcomes)}
            ),
        }


def default_run_dir(campaign: Campaign, root: Path = Path("runs")) -> Path:
    """``runs/<campaign name>/<UTC timestamp>/`` (the stamp only names the folder)."""
    stamp = time.strftime("%Y%m%dT%H%M%SZ", time.gmtime())
    return root / str(campaign.name) / stamp


def effective_batch(campaign: Campaign) -> int:
    """``execution.batch``, or :data:`DEFAULT_BATCH` when the campaign leaves it ``null``, cut
    to what the backend allows in one process (1 for stable-retro: ``worker_batch``).

    The verdict records it: slot and batch move a rollout's signals in the last bits.
    """
    return worker_batch(campaign.scenario.backend, campaign.execution.batch or DEFAULT_BATCH)


def worker_config(campaign: Campaign, *, sandbox: bool = True) -> WorkerConfig:
    """What each worker needs to build its backends and policy, from the campaign
    (``sandbox=False``: a ``trust: code`` policy runs without its sandbox, ``--unsandboxed``)."""
    policy = campaign.policy
    source = PolicySource(
        kind=policy.kind.value,
        path=None if policy.path is None else str(policy.path),
        options=dict(policy.options),
        trust=policy.trust.value,
        sandbox=sandbox,
    )
    return WorkerConfig(
        backend=campaign.scenario.backend,
        params=dict(campaign.scenario.params),
        policy=source,
        batch=effective_batch(campaign),
    )


def _policy_sha256(campaign: Campaign) -> str | None:
    """The certified checkpoint's digest; ``None`` when it cannot be read (preflight says why)."""
    from harness.errors import HarnessError
    from harness.verdict import policy_subject

    try:
        return str(policy_subject(campaign).sha256)
    except (HarnessError, OSError):
        return None


def _tasks(campaign: Campaign) -> tuple[RolloutTask, ...]:
    return tuple(RolloutTask(int(s.index), int(s.seed), dict(s.params)) for s in campaign.plan())


def _open_run_dir(campaign: Campaign, out_dir: Path, resume: bool, policy_sha256: str) -> RunDir:
    if resume:
        return RunDir.open_for_resume(
            out_dir,
            campaign_digest=campaign.digest,
            policy_sha256=policy_sha256,
            rules_sha256=file_sha256(Path(campaign.specs.file)),
        )
    return RunDir.create(
        out_dir,
        campaign_source=Path(campaign.source),
        campaign_digest=campaign.digest,
        campaign_content=campaign.model_dump(mode="json"),
        policy_sha256=policy_sha256,
        rules_source=Path(campaign.specs.file),
    )


class _Sink:
    """Where results land in the driver: verified, archived (or listed as failed), displayed.

    ``records`` holds the completed rollouts, ``policy_failed`` the rollouts the policy failed
    (archived with their partial traces, a violation of every rule), ``failed`` the incomplete
    ones (an infrastructure fault: no trace, in no requirement's count).
    """

    def __init__(self, run: RunDir, verifier: StreamingVerifier, progress: Progress | None) -> None:
        self.run = run
        self.verifier = verifier
        self.progress = progress
        self.records: dict[int, TraceRecord] = {}
        self.policy_failed: dict[int, TraceRecord] = {}
        self.failed: dict[int, RolloutResult] = {}
        self.outcomes: dict[int, str] = {}  # of the completed rollouts

    def load_archived(self, tasks: Sequence[RolloutTask], samples: int) -> None:
        """Verify the traces a resumed run directory already holds (they are not run again,
        the policy-failed ones neither: a policy's failure is never retried); a trace holds at
        most ``samples`` rows (``harness.traces.max_samples``)."""
        seeds = {t.index: t.seed for t in tasks}
        archived = self.run.archived(tasks)
        for name in self.run.keep_only(archived):
            self.run.log(f"removed {name}: the journal does not vouch for it")
        for index, record in sorted(archived.items()):
            trace = self.run.read_trace(record, samples=samples)
            if record.failure is not None:
                self.verifier.add(
                    RolloutResult(
                        index, seeds[index], RolloutStatus.POLICY_FAILED, trace, record.failure
                    )
                )
                self.policy_failed[index] = record
                continue
            result = RolloutResult(index, seeds[index], RolloutStatus.OK, trace=trace)
            if self.verifier.add(result).complete:
                self.records[index] = record
                self.outcomes[index] = trace_outcome(trace)

    def on_result(self, result: RolloutResult) -> None:
        if result.index in self.records or result.index in self.policy_failed:
            return  # a duplicate of an archived rollout
        if result.complete:
            result = self.verifier.add(result)
        if result.complete:
            self.records[result.index] = self.run.persist(result)
            self.outcomes[result.index] = trace_outcome(result.trace)  # type: ignore[arg-type]
            self.failed.pop(result.index, None)
            self.run.log(
                f"rollout {result.index} seed {result.seed} ok (attempt {result.attempts})"
            )
        elif result.status is RolloutStatus.POLICY_FAILED:
            self.policy_failed[result.index] = self.run.persist(result)
            self.verifier.add(result)
            self.failed.pop(result.index, None)
            self.run.log(f"rollout {result.index} seed {result.seed} policy failed: {result.error}")
        else:
            self.failed[result.index] = result
            self.run.log(
                f"rollout {result.index} seed {result.seed} {result.status.value}: {result.error}"
            )
        if self.progress is not None:
            self.progress.update(result, self.verifier.progress())

    def holds(self, index: int) -> bool:
        """Whether rollout ``index`` has a result (complete, policy-failed or incomplete)."""
        return index in self.records or index in self.policy_failed or index in self.failed


def run_campaign(
    campaign: Campaign,
    *,
    executor: Executor,
    out_dir: Path,
    key: Path | None = None,
    resume: bool = False,
    progress: Progress | None = None,
    sandbox: bool = True,
    registry: Path | None = None,
) -> RunResult:
    """Run ``campaign`` into ``out_dir`` and sign its verdict.

    Args:
        campaign: a loaded ``harness.campaign.Campaign``.
        executor: ``InProcessExecutor()`` or ``RayExecutor(workers=...)``.
        out_dir: the run directory (created, or continued when ``resume``).
        key: Ed25519 private key (PEM) to sign with; ``None`` uses the per-user default key.
        resume: continue a run directory, running only the rollouts it does not hold.
        progress: a display to report to.
        sandbox: run a ``trust: code`` policy in its sandbox (``False`` is ``--unsandboxed``,
            which the verdict records).
        registry: the run registry the run is registered in before its first rollout
            (``harness.verdict``); ``None``: beside the signing key (``<stem>.runs.jsonl``).

    Raises:
        CampaignError: the rule file, the backend and the campaign disagree (nothing runs).
        KeyFileError: ``key`` is not a usable private key (nothing runs).
        VerificationError: the run registry cannot be used: a link, or a broken chain
            (nothing runs).
        PolicyError: the policy cannot be loaded, or its sandbox cannot be made (nothing runs).
        ExecutionError: the run directory cannot be used or written (another process holds
            it, it is read-only or full), or no worker could start.
    """

    t0 = time.perf_counter()
    ruleset = campaign.load_rules()
    config = worker_config(campaign, sandbox=sandbox)
    bound = config.policy.path is not None or config.policy.kind == "callable"
    if bound:
        # workers check that the checkpoint or package they load is the one certified
        config = replace(config, policy=replace(config.policy, sha256=_policy_sha256(campaign)))
    executor.prepare(config)  # inside the caller's `with executor:`, workers start meanwhile
    checked = preflight(campaign, ruleset, config, key, executor)
    if bound:
        config = replace(config, policy=replace(config.policy, sha256=checked.policy_sha256))
    run = _open_run_dir(campaign, Path(out_dir), resume, checked.policy_sha256)
    try:
        for warning in checked.warnings:
            run.log(f"warning: {warning}")
            logging.getLogger("harness.certification").warning("warning: %s", warning)
        signer = register_for_run(
            campaign,
            run,
            key=key,
            registry=registry,
            policy_sha256=checked.policy_sha256,
            resume=resume,
        )
        return _execute(
            campaign,
            ruleset,
            config,
            run,
            executor,
            signer,
            resume,
            progress,
            t0,
            population=checked.population,
            env_code=checked.env_code,
        )
    except OSError as err:
        where = f"{err.filename}: " if err.filename else ""
        raise ExecutionError(
            f"cannot write the run directory {run.path} ({where}{err.strerror or err}); the run "
            "stopped without a verdict; the traces archived so far are kept and --resume "
            "continues once it is writable"
        ) from err
    finally:
        run.close()


def _execute(
    campaign: Campaign,
    ruleset: RuleSet,
    config: WorkerConfig,
    run: RunDir,
    executor: Executor,
    signer: RunSigner,
    resume: bool,
    progress: Progress | None,
    t0: float,
    *,
    population: ScenarioPopulation | None = None,
    env_code: EnvCode | None = None,
) -> RunResult:
    tasks = _tasks(campaign)
    verifier = StreamingVerifier(ruleset)
    sink = _Sink(run, verifier, progress)
    if resume:
        sink.load_archived(tasks, max_samples(campaign.scenario.params))
    judged = campaign.model_copy(update={"requirements": judged_requirements(campaign)})
    seq = SequentialState.of(judged, verifier, sink)
    halt = _Halt(sink.on_result, campaign.execution.on_incomplete == "stop")
    todo = tuple(t for t in tasks if not sink.holds(t.index))  # a policy failure never reruns
    if seq is not None and seq.stop.is_set():
        todo = ()  # a resumed sequential run that was already settled
    units = cut_units(todo, config.batch)
    archived = len(sink.records) + len(sink.policy_failed)
    run.log(
        f"{'resume' if resume else 'start'}: campaign {campaign.name} digest {campaign.digest}; "
        f"{len(tasks)} planned, {archived} archived, {len(todo)} to run in "
        f"{len(units)} units of up to {config.batch} on executor {executor.name}"
    )
    for note in (*campaign.deprecations, *ruleset.deprecations):
        run.log(f"deprecated: {note}")
    if progress is not None:
        progress.start(total=len(tasks), done=archived, rules=verifier.progress())
    try:
        executor.run(
            config,
            units,
            retries=campaign.execution.retries,
            timeout_s=campaign.execution.rollout_timeout_s,
            on_result=seq.on_result if seq is not None else halt.on_result,
            log=run.log,
            **({"stop": seq.stop} if seq is not None else halt.stop_kwargs()),
        )
    finally:
        if progress is not None:
            progress.stop()
    design = None
    if seq is not None:
        seq.trim(run, sink.records, sink.failed, sink.policy_failed)
        design = seq.record(sink.failed)
        tasks = tasks[: seq.stopping_time] if seq.stop.is_set() else tasks
    halt.list_not_run(tasks, sink, run)
    missing = [t.index for t in tasks if not sink.holds(t.index)]
    if missing:
        raise ExecutionError(f"the executor returned no result for rollouts {missing}")
    result = _finish(
        campaign,
        ruleset,
        run,
        verifier,
        sink,
        signer,
        len(todo) if seq is None else seq.delivered,
        t0,
        design,
        sandboxed=config.policy.sandbox,
        population=population,
        env_code=env_code,
    )
    from harness.report import write_run_report

    # after the verdict is signed; a failure is logged, never raised
    write_run_report(run, signer.key)
    return result


class _Halt:
    """``execution.on_incomplete: stop``: the first incomplete rollout ends the run (one the
    policy failed is a result, not incomplete: the run goes on).

    The executor is told to stop (rollouts under way are abandoned); every planned rollout
    without a result is then listed as incomplete ("stopped: ..."), so the verdict still covers
    the whole plan (INCONCLUSIVE, or NOT_CERTIFIED when even passes for all of them could not
    rescue a requirement).
    """

    def __init__(self, sink: Callable[[RolloutResult], None], active: bool) -> None:
        self._sink = sink
        self.stop = threading.Event() if active else None
        self.first: int | None = None

    def stop_kwargs(self) -> dict[str, threading.Event]:
        return {} if self.stop is None else {"stop": self.stop}

    def on_result(self, result: RolloutResult) -> None:
        self._sink(result)
        if self.stop is not None and result.incomplete and not self.stop.is_set():
            self.first = result.index
            self.stop.set()

    def list_not_run(self, tasks: Sequence[RolloutTask], sink: _Sink, run: RunDir) -> None:
        if self.stop is None or not self.stop.is_set():
            return
        reason = (
            f"the campaign stopped when rollout {self.first} did not complete "
            "(execution.on_incomplete: stop)"
        )
        skipped = [t for t in tasks if not sink.holds(t.index)]
        for t in skipped:
            sink.failed[t.index] = RolloutResult(
                t.index, t.seed, RolloutStatus.STOPPED, error=reason
            )
        run.log(f"stopped: rollout {self.first} did not complete; {len(skipped)} left unfinished")


def _finish(
    campaign: Campaign,
    ruleset: RuleSet,
    run: RunDir,
    verifier: StreamingVerifier,
    sink: _Sink,
    signer: RunSigner,
    ran: int,
    t0: float,
    design: DesignRecord | None = None,
    *,
    sandboxed: bool = True,
    population: ScenarioPopulation | None = None,
    env_code: EnvCode | None = None,
) -> RunResult:
    from harness.certification._signing import (
        confidence_of_requirements,
        counts_of,
        metrics_document,
        metrics_report,
        sign_run,
    )

    records, failed = sink.records, sink.failed
    matrix = verifier.matrix()
    judged = judged_requirements(campaign)
    confidence = confidence_of_requirements(judged)
    report = metrics_report(ruleset, matrix, confidence, judged)
    incomplete = tuple(failed[i] for i in sorted(failed))
    policy_failed = tuple(sink.policy_failed[i] for i in sorted(sink.policy_failed))
    outcomes = outcome_counts(
        (sink.outcomes[i] for i in records),
        incomplete=len(incomplete),
        policy_failed=len(policy_failed),
    )
    metrics_doc = metrics_document(ruleset, report, outcomes)
    signed = sign_run(
        campaign=campaign,
        ruleset=ruleset,
        run=run,
        metrics_doc=metrics_doc,
        counts=counts_of(matrix, campaign.requirements),
        records=records,
        incomplete=incomplete,
        key=None,
        batch=effective_batch(campaign),
        design=design,
        sandboxed=sandboxed,
        policy_failed=policy_failed,
        population=population,
        signer=signer,
        env_code=env_code,
    )
    record_run_outcome(run, signer, signed.outcome)
    if signed.registry is not None and (note := spent_note(signed.registry)):
        run.log(f"held at {signed.outcome.name}: {note}")
    planned = len(records) + len(policy_failed) + len(incomplete)
    run.write_status(
        planned=planned,
        completed=len(records),
        incomplete=incomplete,
        outcome=signed.outcome.value,
        policy_failed=policy_failed,
    )
    if signed.new_key is not None:
        run.log(f"created the per-user signing key {signed.new_key}")
    failures = f"{len(policy_failed)} policy failed, " if policy_failed else ""
    run.log(
        f"done: {len(records)} completed, {failures}{len(incomplete)} incomplete; outcome "
        f"{signed.outcome.name}; ran {ran} rollouts in this invocation"
    )
    return RunResult(
        run_dir=run.path,
        outcome=signed.outcome,
        requirements=signed.results,
        metrics=report,
        planned=planned,
        completed=len(records),
        incomplete=incomplete,
        ran=ran,
        verdict_path=signed.verdict_path,
        new_key=signed.new_key,
        elapsed_s=time.perf_counter() - t0,
        verifier_busy_s=verifier.busy_s,
        outcomes=outcomes,
        policy_failed=policy_failed,
        population=signed.population,
        registry=signed.registry,
        registry_note=None if signed.registry is None else spent_note(signed.registry),
    )
