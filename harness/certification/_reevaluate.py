"""Re-evaluate a run from its archive: the hook ``harness.verdict.verify_run_dir`` calls.

The run computed its metrics trace by trace as rollouts arrived; this recomputes them from
scratch, in one batch, from the archived Parquet files and the rule file the verdict vouches
for, and lists every place where the two disagree: the rule file, a trace's seed, the metrics
document, a requirement's counts, the outcome.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

from harness.errors import HarnessError
from harness.execution._archive import (
    RunDir,
    TraceRecord,
    campaign_doc,
    manifest_doc,
    render_json,
    status_doc,
)

if TYPE_CHECKING:
    from harness.verdict import VerifiedStatement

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
    run_dir: Path, statement: VerifiedStatement, digests: Mapping[int, str]
) -> list[str]:
    """Check the run directory's own records byte for byte against the verdict.

    ``campaign.json``, ``manifest.json`` and ``status.json`` are regenerated from the signed
    statement (and the archived traces' data ``digests`` by index) and compared with the files;
    ``campaign.yaml`` is checked by its sha256. (``verify_run_dir`` checks the traces and the
    metrics file; ``run.log`` and ``journal.jsonl`` are logs, not vouched for.)
    """
    from harness.verdict import Outcome

    run = Path(run_dir)
    predicate = statement.predicate
    reasons: list[str] = []
    source = run / RunDir.CAMPAIGN_YAML
    want = predicate["campaign"]["source"]["sha256"]
    if not source.is_file() or hashlib.sha256(source.read_bytes()).hexdigest() != want:
        reasons.append(f"{source}: missing, or its sha256 is not the verdict's campaign source")
    seeds = predicate["sampling"]["seeds"]
    records = [
        TraceRecord(
            t.index,
            seeds[t.index] if 0 <= t.index < len(seeds) else -1,
            t.trace_id,
            f"{RunDir.TRACES}/{t.trace_id}.parquet",
            t.sha256,
            digests.get(t.index, ""),
        )
        for t in statement.traces
    ]
    incomplete = [(r.index, r.seed, r.reason) for r in statement.incomplete]
    expected = {
        RunDir.CAMPAIGN_JSON: campaign_doc(
            statement.campaign_digest, statement.campaign, statement.subjects[0].sha256
        ),
        RunDir.MANIFEST: manifest_doc(records),
        RunDir.STATUS: status_doc(
            planned=len(records) + len(incomplete),
            completed=len(records),
            incomplete=incomplete,
            outcome=Outcome(statement.outcome).value,
        ),
    }
    for name, doc in expected.items():
        path = run / name
        try:
            raw = path.read_bytes()
        except OSError as err:
            reasons.append(f"{path}: cannot read it: {err.strerror}")
            continue
        if raw != render_json(doc):
            reasons.append(f"{path}: differs from what the verdict implies it must hold")
    return reasons


def reevaluate_run(run_dir: Path, statement: VerifiedStatement) -> list[str]:
    """Recompute every rule on every archived trace; return the mismatches (empty: all agree).

    Args:
        run_dir: the run directory (its trace files' hashes were already checked).
        statement: the verified statement (``harness.verdict.VerifiedStatement``).
    """
    from harness.campaign import Requirement
    from harness.certification._signing import (
        confidence_of_requirements,
        counts_of,
        metrics_document,
        metrics_report,
    )
    from harness.metrics import evaluate
    from harness.rules import load_rules
    from harness.traces import read_parquet
    from harness.verdict import decide, trace_path

    predicate = statement.predicate
    reasons: list[str] = []
    rules_path = Path(run_dir) / RunDir.RULES
    try:
        rules_bytes = rules_path.read_bytes()
    except OSError as err:
        return [*reasons, f"{rules_path}: cannot read the archived rule file: {err.strerror}"]
    want = predicate["rules"]["digest"]["sha256"]
    if hashlib.sha256(rules_bytes).hexdigest() != want:
        return [*reasons, f"{rules_path}: sha256 is not the rule file's the verdict names ({want})"]
    ruleset = load_rules(rules_path).with_weights(dict(predicate["rules"]["weights"]))
    seeds = predicate["sampling"]["seeds"]
    traces = []
    for record in sorted(statement.traces, key=lambda t: t.index):
        trace = read_parquet(trace_path(run_dir, record.trace_id))
        seed = trace.meta.get("seed")
        planned = seeds[record.index] if 0 <= record.index < len(seeds) else None
        if seed != planned:
            reasons.append(
                f"trace {record.trace_id!r}: recorded seed {seed}, but the plan gives rollout "
                f"{record.index} the seed {planned}"
            )
        traces.append(trace)
    reasons += archive_files(
        run_dir,
        statement,
        {
            r.index: t.digest()
            for r, t in zip(sorted(statement.traces, key=lambda t: t.index), traces, strict=True)
        },
    )
    requirements = [Requirement(r.rule, r.threshold, r.confidence) for r in statement.requirements]
    try:
        matrix = evaluate(ruleset, traces)
        confidence = confidence_of_requirements(requirements)
        doc = metrics_document(ruleset, metrics_report(ruleset, matrix, confidence))
    except HarnessError as err:
        return [*reasons, f"the archived traces cannot be evaluated: {err}"]
    recomputed = json.loads(json.dumps(doc, allow_nan=False))
    for diff in _differences(recomputed, dict(statement.metrics)):
        reasons.append(f"metrics differ at {diff}")
    counts = counts_of(matrix)
    results, outcome = decide(requirements, counts, incomplete=len(statement.incomplete))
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
