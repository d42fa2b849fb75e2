"""Re-evaluate a run from its archive: the hook ``harness.verdict.verify_run_dir`` calls.

The run computed its metrics trace by trace as rollouts arrived; this recomputes them from
scratch, in one batch, from the archived Parquet files and the rule file the verdict vouches
for, and lists every place where the two disagree: the rule file, a trace's seed, the metrics
document, a requirement's counts, the outcome.
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from harness import _runfolder as runfolder
from harness._files import file_sha256, read_regular, render_json
from harness.errors import HarnessError
from harness.execution import (
    Attachment,
    TraceRecord,
    attachments_of,
    campaign_doc,
    manifest_doc,
    status_doc,
)

if TYPE_CHECKING:
    from harness.traces import Trace
    from harness.verdict import PolicyFailedRollout, SignedTrace, VerifiedStatement

__all__ = ["reevaluate_run"]


def _differences(got: Any, want: Any, path: str = "", limit: int = 5) -> list[str]:
    """Key paths where two JSON documents differ (at most ``limit``)."""
    if isinstance(got, Mapping) and isinstance(want, Mapping):
        out: list[str] = []
        for key in sorted(set(got) | set(want), key=str):
            where = f"{path}.{key}" if path else str(key)
            if key not in got or key not in want:
                out.append(f"{where} (present on one side only)")
            else:
                out.extend(_differences(got[key], want[key], where, limit))
            if len(out) >= limit:
                break
        return out[:limit]
    if isinstance(got, list) and isinstance(want, list) and len(got) == len(want):
        out = []
        for i, (g, w) in enumerate(zip(got, want, strict=True)):
            out.extend(_differences(g, w, f"{path}[{i}]", limit))
            if len(out) >= limit:
                break
        return out[:limit]
    return [] if got == want else [f"{path}: archive gives {got!r:.60}, verdict says {want!r:.60}"]


def archive_files(
    run_dir: Path,
    statement: VerifiedStatement,
    digests: Mapping[int, str],
    attachments: Mapping[int, Mapping[str, Attachment]] | None = None,
) -> list[str]:
    """Check the run directory's own records byte for byte against the verdict.

    ``campaign.json``, ``manifest.json`` and ``status.json`` are regenerated from the signed
    statement (and the archived traces' data ``digests`` and the ``attachments`` their meta
    vouches for, by index) and compared with the files;
    ``campaign.yaml`` is checked by its sha256. (``verify_run_dir`` checks the traces and the
    metrics file; ``run.log`` and ``journal.jsonl`` are logs, not vouched for.)
    """
    run = Path(run_dir)
    predicate = statement.predicate
    reasons: list[str] = []
    source = run / runfolder.CAMPAIGN_YAML
    want = predicate.campaign.source.sha256
    try:
        found = file_sha256(source)
    except OSError:
        found = None
    if found != want:
        reasons.append(f"{source}: missing, or its sha256 is not the verdict's campaign source")
    seeds = predicate.sampling.seeds
    records = [
        TraceRecord(
            index=t.index,
            seed=seeds[t.index] if 0 <= t.index < len(seeds) else -1,
            trace_id=t.trace_id,
            file=runfolder.trace_file(t.trace_id),
            sha256=t.sha256,
            digest=digests.get(t.index, ""),
            attachments=dict((attachments or {}).get(t.index, {})),
            attempts=t.attempts,
        )
        for t in statement.traces
    ]
    records += [
        TraceRecord(
            index=r.index,
            seed=r.seed,
            trace_id=r.trace_id,
            file=runfolder.trace_file(r.trace_id),
            sha256=r.sha256,
            digest=digests.get(r.index, ""),
            failure=r.reason,
            attempts=r.attempts,
        )
        for r in statement.policy_failed
    ]
    incomplete = [(r.index, r.seed, r.reason) for r in statement.incomplete]
    failed = [(r.index, r.seed, r.reason) for r in statement.policy_failed]
    expected = {
        runfolder.CAMPAIGN_JSON: campaign_doc(
            predicate.campaign.digest.sha256,
            predicate.campaign.content,
            statement.subjects[0].sha256,
        ),
        runfolder.MANIFEST: manifest_doc(records),
        runfolder.STATUS: status_doc(
            planned=len(records) + len(incomplete),
            completed=len(records) - len(failed),
            incomplete=incomplete,
            outcome=statement.outcome.value,
            policy_failed=failed,
        ),
    }
    for name, doc in expected.items():
        path = run / name
        try:
            raw = read_regular(path)
        except OSError as err:
            reasons.append(f"{path}: cannot read it: {err.strerror}")
            continue
        accepted = {render_json(doc)}
        if name == runfolder.MANIFEST:  # a run written before manifests listed unsigned files
            accepted.add(render_json(manifest_doc(records, unsigned=())))
        if raw not in accepted:
            reasons.append(f"{path}: differs from what the verdict implies it must hold")
    return reasons


def planned_rollouts(
    run_dir: Path,
    statement: VerifiedStatement,
    records: Sequence[SignedTrace | PolicyFailedRollout],
    traces: Sequence[Trace],
) -> list[str]:
    """Each archived trace must be the rollout its index plans (seed, index and scenario
    parameters in its meta)."""
    from harness.verdict import rederive_campaign

    plan = {
        s.index: s
        for s in rederive_campaign(statement, Path(run_dir) / runfolder.CAMPAIGN_YAML).plan()
    }
    reasons: list[str] = []
    for record, trace in zip(records, traces, strict=True):
        spec = plan.get(record.index)
        if spec is None:
            reasons.append(f"trace {record.trace_id!r}: rollout {record.index} is not planned")
            continue
        params = _params_json(spec.params)
        recorded = (trace.meta.get("index"), trace.meta.get("seed"), _params_json(trace.params))
        if recorded != (spec.index, spec.seed, params):
            reasons.append(
                f"trace {record.trace_id!r}: records rollout {recorded[0]} seed {recorded[1]} "
                f"params {recorded[2]}, but the plan gives rollout {spec.index} the seed "
                f"{spec.seed} and params {params}"
            )
    return reasons


def _repeats(
    indexed: Iterable[tuple[int, Trace]],
) -> Iterator[tuple[int, int, bool]]:
    """``(index, earlier index, same recorded scenario)`` for each trace, in plan order, whose
    signal data is bit-identical to an earlier one's."""
    first: dict[str, tuple[int, str]] = {}
    for index, trace in sorted(indexed, key=lambda pair: pair[0]):
        data, params = trace.digest(), _params_json(trace.params)
        if data in first:
            yield index, first[data][0], first[data][1] == params
        first.setdefault(data, (index, params))


def copied_rollouts(indexed: Iterable[tuple[int, Trace]]) -> list[str]:
    """Reasons to reject: a rollout whose signal data is bit-identical to an earlier one's
    although their recorded scenarios (parameters) differ. Under a deterministic simulator a
    different goal gives different signals; the same data under another scenario is a copy."""
    return [
        f"rollout {index} holds the same signal data as rollout {earlier}, whose recorded "
        "scenario differs: a copied trace"
        for index, earlier, same in _repeats(indexed)
        if not same
    ]


def identical_rollouts(run_dir: Path, statement: VerifiedStatement) -> list[str]:
    """Notes for archived rollouts whose signals are bit-identical to an earlier one's under
    the same recorded scenario.

    Not a reason to reject: two seeds can draw the same scenario (the shipped TurtleBot3
    campaigns draw goals on a 0.1 m grid, so 100 rollouts share a goal now and then, and a
    deterministic policy then drives the same path). ``verify --replay`` tells such a repeat
    from a copy; the same data under different scenarios is rejected (:func:`copied_rollouts`).
    """
    from harness.traces import max_samples
    from harness.verdict import read_trace

    samples = max_samples(statement.predicate.scenario.params)
    indexed = [
        (r.index, read_trace(run_dir, r.trace_id, samples=samples)) for r in statement.traces
    ]
    return [
        f"rollout {index} holds the same signal data as rollout {earlier} under the same "
        "recorded scenario (the same scenario drawn twice, or a copied trace: --replay tells "
        "them apart)"
        for index, earlier, same in _repeats(indexed)
        if same
    ]


def _params_json(params: Mapping[str, object]) -> str:
    """Scenario parameters as canonical JSON text: what a plan and a trace must agree on."""
    return json.dumps(
        {k: list(v) if isinstance(v, tuple) else v for k, v in params.items()}, sort_keys=True
    )


def reevaluate_run(run_dir: Path, statement: VerifiedStatement) -> list[str]:
    """Recompute every rule on every archived trace; return the mismatches (empty: all agree).

    Args:
        run_dir: the run directory (its trace files' hashes were already checked).
        statement: the verified statement (``harness.verdict.VerifiedStatement``).
    """
    from harness.certification._sequential import rewalk
    from harness.certification._signing import (
        confidence_of_requirements,
        counts_of,
        metrics_document,
        metrics_report,
    )
    from harness.metrics import evaluate, outcome_counts, trace_outcome
    from harness.rules import load_rules
    from harness.traces import max_samples
    from harness.verdict import decide, hold_for_spent_error, read_trace

    predicate = statement.predicate
    rules_path = Path(run_dir) / runfolder.RULES
    try:
        rules_sha256 = file_sha256(rules_path)
    except OSError as err:
        return [f"{rules_path}: cannot read the archived rule file: {err.strerror}"]
    want = predicate.rules.digest.sha256
    if rules_sha256 != want:
        return [f"{rules_path}: sha256 is not the rule file's the verdict names ({want})"]
    ruleset = load_rules(rules_path).with_weights(predicate.rules.weights)
    ordered = sorted(statement.traces, key=lambda t: t.index)
    samples = max_samples(predicate.scenario.params)
    traces = [read_trace(run_dir, r.trace_id, samples=samples) for r in ordered]
    failed = statement.policy_failed  # partial traces: checked, never evaluated
    archived = sorted(statement.archived, key=lambda t: t.index)
    by_id = {t.trace_id: t for t in traces}
    everything = [
        by_id.get(r.trace_id) or read_trace(run_dir, r.trace_id, samples=samples) for r in archived
    ]
    reasons = planned_rollouts(run_dir, statement, archived, everything)
    reasons += copied_rollouts((r.index, t) for r, t in zip(ordered, traces, strict=True))
    try:
        attached = {
            r.index: attachments_of(t.meta, f"trace {r.trace_id!r}")
            for r, t in zip(ordered, traces, strict=True)
        }
    except HarnessError as err:
        return [*reasons, f"the archived traces' attachments cannot be read: {err}"]
    reasons += archive_files(
        run_dir,
        statement,
        {r.index: t.digest() for r, t in zip(archived, everything, strict=True)},
        attached,
    )
    requirements = [r.requirement for r in statement.requirements]
    unknown = [r.name for r in requirements if not set(r.rule_ids(ruleset.ids)) <= set(ruleset.ids)]
    if unknown:
        return [*reasons, f"requirement {unknown[0]!r} names a rule the archived rule file lacks"]
    outcomes = None
    if "outcomes" in predicate.metrics.report:  # runs written before outcome counts have none
        outcomes = outcome_counts(
            (trace_outcome(t) for t in traces),
            incomplete=len(statement.incomplete),
            policy_failed=len(failed),
        )
    try:
        matrix = evaluate(ruleset, traces)._replace(policy_failed=tuple(r.trace_id for r in failed))
        rules = predicate.metrics.report.get("rules")
        tags = [m for m in rules.values() if isinstance(m, dict)] if isinstance(rules, dict) else []
        tagged = any("role" in m for m in tags)  # runs written before the tags have none
        # a run written before joint tags: its rules only in joint requirements are informative
        joint_tagged = any("joint" in (m.get("requirement") or {}) for m in tags)
        report = metrics_report(
            ruleset,
            matrix,
            confidence_of_requirements(requirements),
            requirements,
            tag=tagged,
            tag_joint=joint_tagged,
        )
        doc = metrics_document(ruleset, report, outcomes)
    except HarnessError as err:
        return [*reasons, f"the archived traces cannot be evaluated: {err}"]
    recomputed = json.loads(json.dumps(doc, allow_nan=False))
    for diff in _differences(recomputed, predicate.metrics.report):
        reasons.append(f"metrics differ at {diff}")
    if predicate.design is not None:
        reasons += rewalk(requirements, matrix, statement)
    results, outcome = decide(
        requirements,
        counts_of(matrix, requirements),
        incomplete=len(statement.incomplete),
        design=predicate.design,
    )
    # the registry's spending rule, as the run applied it (the statement's registry block)
    results, outcome = hold_for_spent_error(results, predicate.registry, len(statement.incomplete))
    for got, recorded in zip(results, statement.requirements, strict=True):
        if (got.k, got.n) != (recorded.k, recorded.n):
            reasons.append(
                f"requirement {got.rule!r}: the archive gives {got.k}/{got.n} satisfied, the "
                f"verdict records {recorded.k}/{recorded.n}"
            )
    if outcome is not statement.outcome:
        reasons.append(
            f"outcome: the archive gives {outcome.value}, the verdict says "
            f"{statement.outcome.value}"
        )
    return reasons
