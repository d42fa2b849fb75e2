"""The end of a run: decide the outcome, write metrics and manifest, sign the verdict."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, NamedTuple, cast

from harness import _runfolder as runfolder
from harness._files import load_json
from harness.execution import RolloutResult, RunDir, TraceRecord, incomplete_reason

if TYPE_CHECKING:
    from harness.campaign import Campaign, PopulationRecord, Requirement, ScenarioPopulation
    from harness.certification._registration import RunSigner
    from harness.metrics import MetricsReport, RobustnessMatrix
    from harness.registry import EnvCode
    from harness.rules import RuleSet
    from harness.verdict import (
        DesignRecord,
        IncompleteCause,
        Outcome,
        RegistryRecord,
        RequirementResult,
    )

__all__ = [
    "Signed",
    "confidence_of_requirements",
    "counts_of",
    "metrics_document",
    "metrics_report",
    "sign_run",
]


class Signed(NamedTuple):
    """What signing produced."""

    outcome: Outcome
    results: tuple[RequirementResult, ...]
    verdict_path: Path
    new_key: Path | None  # the per-user default key, when this run created it
    population: PopulationRecord | None  # what the claim is about, as signed
    registry: RegistryRecord | None = None  # the statement's registry block


def metrics_report(
    ruleset: RuleSet,
    matrix: RobustnessMatrix,
    confidence: float,
    requirements: Sequence[Requirement] = (),
    *,
    tag: bool = True,
    tag_joint: bool = True,
) -> MetricsReport | None:
    """The metrics report of a robustness matrix, with the joint satisfaction of each joint
    requirement, its rules tagged required or informative by ``requirements`` (unless ``tag``
    is false: a run recorded before rules were tagged; a rule only in joint requirements is
    informative when ``tag_joint`` is false: a run recorded before those were tagged);
    ``None`` when it has no rows and no policy-failed rollout."""
    from harness.metrics import RequirementTag, compute_metrics

    if len(matrix.trace_ids) + len(matrix.policy_failed) == 0:
        return None
    joint = {r.name: r.rule_ids(ruleset.ids) for r in requirements if r.joint}
    tags: dict[str, RequirementTag] | None = None
    if tag and requirements:  # no requirements (eval, tools): the rules are left untagged
        tags = {}
        # a rule's own requirement first; a rule only in joint ones: the first joint one
        deciding = [r for r in requirements if tag_joint or not r.joint]
        for r in sorted(deciding, key=lambda r: r.joint):
            theta, confidence = float(r.min_satisfaction), float(r.confidence)
            for rule_id in r.rule_ids(ruleset.ids):
                joint_name = r.name if r.joint else None
                tags.setdefault(
                    rule_id,
                    RequirementTag(threshold=theta, confidence=confidence, joint=joint_name),
                )
    return compute_metrics(ruleset, matrix, confidence=confidence, joint=joint, requirements=tags)


def metrics_document(
    ruleset: RuleSet, report: MetricsReport | None, outcomes: Mapping[str, int] | None = None
) -> dict[str, Any]:
    """What ``metrics.json`` holds: the report's JSON, or without one (no rollout completed) a
    document with no rules, and the rollouts' outcome counts (``harness.metrics.outcome_counts``)
    when given."""
    from harness.metrics import METRICS_FORMAT, METRICS_VERSION

    if report is None:
        doc = {
            "format": METRICS_FORMAT,
            "version": METRICS_VERSION,
            "n_traces": 0,
            "rules": {},
            "rules_digest": ruleset.digest,
            "note": "no rollout completed",
        }
        return doc if outcomes is None else {**doc, "outcomes": dict(outcomes)}
    if outcomes is not None:
        report = report.model_copy(update={"outcomes": dict(outcomes)})
    return report.model_dump(mode="json")


def confidence_of_requirements(requirements: Sequence[Requirement]) -> float:
    """The confidence the metrics report uses: the strictest requirement's."""
    return max((float(r.confidence) for r in requirements), default=0.95)


def counts_of(
    matrix: RobustnessMatrix, requirements: Sequence[Requirement] = ()
) -> dict[str, tuple[int, int]]:
    """Rule id, and a joint requirement's name -> (satisfied, complete + policy-failed) from a
    robustness matrix (the counts ``harness.verdict.decide`` takes)."""
    counts = matrix.counts()
    for r in requirements:
        if r.joint:
            counts[r.name] = matrix.joint_counts(r.rule_ids(matrix.rule_ids))
    return counts


def sign_run(
    *,
    campaign: Campaign,
    ruleset: RuleSet,
    run: RunDir,
    metrics_doc: Mapping[str, Any],
    counts: Mapping[str, tuple[int, int]],
    records: Mapping[int, TraceRecord],
    incomplete: Sequence[RolloutResult],
    key: Path | None,
    batch: int,
    design: DesignRecord | None = None,
    sandboxed: bool = True,
    policy_failed: Sequence[TraceRecord] = (),
    population: ScenarioPopulation | None = None,
    signer: RunSigner | None = None,
    env_code: EnvCode | None = None,
) -> Signed:
    """Decide, write ``metrics.json`` and ``manifest.json``, and sign ``verdict.json``.

    ``policy_failed`` holds the records of the rollouts the policy failed (their partial
    traces, listed in the manifest and signed in the statement's ``rollouts.policy_failed``).

    ``design`` is a sequential run's record (``certification._sequential``): the requirements
    are then decided from it, and it goes into the verdict. ``sandboxed`` is false when a
    ``trust: code`` policy ran under ``--unsandboxed``. ``population`` is what the backend
    declared at pre-flight (``None``: nothing). ``signer`` holds the key and the run's
    registration (``_registration``): the requirements are judged at ``1 − α / R`` and held
    undecided once the claim's error is spent by the registered runs; without one (tools that
    sign outside a run) ``key`` signs and the statement has no registry block.
    ``env_code`` binds a backend outside the harness (``harness.registry.env_code``, as the
    pre-flight found it).
    """
    from harness.verdict import (
        IncompleteRollout,
        PolicyFailedRollout,
        SignedTrace,
        build_statement,
        decide,
        hold_for_spent_error,
        judged_requirements,
        policy_subject,
        read_registry,
        registry_record,
        sign_statement,
    )

    results, outcome = decide(
        judged_requirements(campaign), counts, incomplete=len(incomplete), design=design
    )
    record = None
    if signer is not None:
        registration = signer.registration
        chain = read_registry(registration.path, signer.private_key.public_key())
        record = registry_record(chain, registration, campaign)
        results, outcome = hold_for_spent_error(results, record, len(incomplete))
    run.folder.write_json(runfolder.METRICS, metrics_doc)
    ordered = [records[i] for i in sorted(records)]
    run.write_manifest([*ordered, *policy_failed])
    if signer is None:
        from harness.certification._registration import signing_key

        private_key, new_key = signing_key(key)
    else:
        private_key, new_key = signer.private_key, signer.new_key
    subject = policy_subject(campaign)
    statement = build_statement(
        campaign,
        results=results,
        outcome=outcome,
        metrics=load_json(run.folder.read(runfolder.METRICS)),
        metrics_sha256=run.folder.sha256(runfolder.METRICS),
        traces=[
            SignedTrace(index=r.index, trace_id=r.trace_id, sha256=r.sha256, attempts=r.attempts)
            for r in ordered
        ],
        incomplete=[
            IncompleteRollout(
                index=r.index,
                seed=r.seed,
                reason=incomplete_reason(r),
                cause=cast("IncompleteCause", r.status.value),  # an incomplete status
                attempts=r.attempts,
            )
            for r in incomplete
        ],
        policy_failed=[
            PolicyFailedRollout(
                index=r.index,
                seed=r.seed,
                trace_id=r.trace_id,
                sha256=r.sha256,
                reason=r.failure or "",
                attempts=r.attempts,
            )
            for r in policy_failed
        ],
        rules_bytes=run.folder.read(runfolder.RULES),
        campaign_bytes=run.folder.read(runfolder.CAMPAIGN_YAML),
        policy=subject,
        batch=batch,
        registry=record,
        design=design,
        sandboxed=sandboxed,
        population=population,
        env_code=env_code,
    )
    envelope = sign_statement(statement, private_key)
    verdict = run.folder.write_json(runfolder.VERDICT, envelope.model_dump(mode="json"))
    return Signed(outcome, tuple(results), verdict, new_key, statement.predicate.population, record)
