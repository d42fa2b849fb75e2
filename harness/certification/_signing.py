"""The end of a run: decide the outcome, write metrics and manifest, sign the verdict."""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, NamedTuple

from harness import _runfolder as runfolder
from harness._files import atomic_write_json, file_sha256, read_regular
from harness.execution import RolloutResult, RunDir, TraceRecord, incomplete_reason

if TYPE_CHECKING:
    from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey

    from harness.campaign import Campaign, Requirement
    from harness.metrics import MetricsReport, RobustnessMatrix
    from harness.rules import RuleSet
    from harness.verdict import DesignRecord, Outcome, RequirementResult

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


def metrics_report(
    ruleset: RuleSet,
    matrix: RobustnessMatrix,
    confidence: float,
    requirements: Sequence[Requirement] | None = None,
) -> MetricsReport | None:
    """The metrics report of a robustness matrix, its rules tagged required or informative by
    ``requirements`` when given; ``None`` when it has no rows and no policy-failed rollout."""
    from harness.metrics import compute_metrics

    if len(matrix.trace_ids) + len(matrix.policy_failed) == 0:
        return None
    tags = None
    if requirements is not None:
        tags = {r.rule: (float(r.min_satisfaction), float(r.confidence)) for r in requirements}
    return compute_metrics(ruleset, matrix, confidence=confidence, requirements=tags)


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


def counts_of(matrix: RobustnessMatrix) -> dict[str, tuple[int, int]]:
    """Rule id -> (satisfied, complete + policy-failed) from a robustness matrix."""
    return matrix.counts()


def _signing_key(key: Path | None) -> tuple[Ed25519PrivateKey, Path | None]:
    from harness.verdict import default_key_path, load_or_create_default_key, load_private_key

    if key is not None:
        return load_private_key(key), None
    loaded = load_or_create_default_key()
    return loaded.key, (default_key_path() if loaded.created else None)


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
) -> Signed:
    """Decide, write ``metrics.json`` and ``manifest.json``, and sign ``verdict.json``.

    ``policy_failed`` holds the records of the rollouts the policy failed (their partial
    traces, listed in the manifest and signed in the statement's ``rollouts.policy_failed``).

    ``design`` is a sequential run's record (``certification._sequential``): the requirements
    are then decided from it, and it goes into the verdict. ``sandboxed`` is false when a
    ``trust: code`` policy ran under ``--unsandboxed``.
    """
    from harness.verdict import (
        IncompleteRollout,
        PolicyFailedRollout,
        SignedTrace,
        build_statement,
        decide,
        find_earlier_runs,
        policy_subject,
        sign_statement,
        write_verdict,
    )

    results, outcome = decide(
        campaign.requirements, counts, incomplete=len(incomplete), design=design
    )
    metrics_path = run.path / runfolder.METRICS
    atomic_write_json(metrics_path, metrics_doc)
    ordered = [records[i] for i in sorted(records)]
    run.write_manifest([*ordered, *policy_failed])
    private_key, new_key = _signing_key(key)
    subject = policy_subject(campaign)
    statement = build_statement(
        campaign,
        results=results,
        outcome=outcome,
        metrics=json.loads(read_regular(metrics_path)),
        metrics_sha256=file_sha256(metrics_path),
        traces=[SignedTrace(index=r.index, trace_id=r.trace_id, sha256=r.sha256) for r in ordered],
        incomplete=[
            IncompleteRollout(index=r.index, seed=r.seed, reason=incomplete_reason(r))
            for r in incomplete
        ],
        policy_failed=[
            PolicyFailedRollout(
                index=r.index,
                seed=r.seed,
                trace_id=r.trace_id,
                sha256=r.sha256,
                reason=r.failure or "",
            )
            for r in policy_failed
        ],
        rules_bytes=read_regular(run.path / runfolder.RULES),
        campaign_bytes=read_regular(run.path / runfolder.CAMPAIGN_YAML),
        policy=subject,
        batch=batch,
        earlier_runs=find_earlier_runs(run.path, campaign.name, subject.sha256),
        design=design,
        sandboxed=sandboxed,
    )
    verdict = write_verdict(run.path / runfolder.VERDICT, sign_statement(statement, private_key))
    return Signed(outcome, tuple(results), verdict, new_key)
