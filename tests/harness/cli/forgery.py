"""Tools of a forger with the signing key: edit a signed statement, rebuild a run's records.

Each forgery the verifier must reject is made with the harness's own functions, so what the
tests forge is exactly what a holder of the key could sign (digests recomputed, files rebuilt).
"""

from __future__ import annotations

import base64
import hashlib
import json
from collections.abc import Callable, Mapping
from dataclasses import replace
from pathlib import Path
from typing import Any

from harness._files import atomic_write_json, canonical_json, file_sha256
from harness.campaign import Requirement
from harness.certification._signing import counts_of, metrics_document, metrics_report
from harness.execution import TraceRecord, manifest_doc, status_doc
from harness.metrics import evaluate
from harness.rules import load_rules
from harness.traces import Trace, read_parquet, write_parquet
from harness.verdict import (
    SignedTrace,
    decide,
    sign_statement,
    trace_manifest_digest,
    write_verdict,
)

Statement = dict[str, Any]


def statement_of(verdict: Path) -> Statement:
    envelope = json.loads(verdict.read_text())
    return json.loads(base64.b64decode(envelope["payload"]))  # type: ignore[no-any-return]


def write_parquet_v2(trace: Trace, path: Path) -> None:
    """A trace file as rover.trace format version 2 wrote it: the scenario parameters as JSON
    text in ``meta["params"]``."""
    import pyarrow.parquet as pq

    from harness.traces import PARQUET_METADATA_KEY

    write_parquet(trace, path)
    table = pq.read_table(path)
    doc = json.loads(table.schema.metadata[PARQUET_METADATA_KEY])
    params = doc.pop("params")
    doc["version"] = 2
    doc["meta"]["params"] = json.dumps(params, sort_keys=True)
    pq.write_table(table.replace_schema_metadata({PARQUET_METADATA_KEY: json.dumps(doc)}), path)


def outcome_status(run_dir: Path) -> int:
    """The exit status ``run`` must have given for the outcome its verdict records."""
    from harness.verdict import Outcome, exit_status

    return exit_status(Outcome(statement_of(run_dir / "verdict.json")["predicate"]["outcome"]))


def resign(verdict: Path, key: Any, edit: Callable[[Statement], None]) -> Statement:
    """Edit the statement of ``verdict`` and sign it again with ``key``, in place."""
    st = statement_of(verdict)
    edit(st)
    write_verdict(verdict, sign_statement(st, key))
    return st


def redecide(p: Mapping[str, Any], counts: Mapping[str, tuple[int, int]], incomplete: int) -> None:
    """Requirements and outcome of predicate ``p`` recomputed for ``counts`` (as a signer would)."""
    reqs = [
        Requirement(rule=r["rule"], min_satisfaction=r["threshold"], confidence=r["confidence"])
        for r in p["requirements"]
    ]
    results, outcome = decide(reqs, counts, incomplete=incomplete)
    p["requirements"][:] = [r.model_dump(mode="json") for r in results]  # type: ignore[index]
    p["outcome"] = outcome.value  # type: ignore[index]


def rebuild(
    run: Path,
    key: Any,
    traces: Mapping[int, Trace],
    write: Callable[[Trace, Path], None] = write_parquet,
) -> Statement:
    """Make ``run`` hold exactly ``traces`` (index -> trace) and re-sign everything to match:
    trace files (written by ``write``) and journal, metrics.json, manifest.json, status.json,
    the verdict."""
    folder = run / "traces"
    for old in folder.iterdir():
        old.unlink()
    records = []
    journal = []
    for index, trace in sorted(traces.items()):
        path = folder / f"{trace.trace_id}.parquet"
        write(trace, path)
        record = TraceRecord(
            index=index,
            seed=int(trace.meta["seed"]),
            trace_id=trace.trace_id,
            file=f"traces/{path.name}",
            sha256=file_sha256(path),
            digest=trace.digest(),
        )
        records.append(record)
        journal.append(record.line())
    (run / "journal.jsonl").write_bytes(b"".join(journal))
    st = statement_of(run / "verdict.json")
    p = st["predicate"]
    ruleset = load_rules(run / "rules.yaml").with_weights(p["rules"]["weights"])
    matrix = evaluate(ruleset, [traces[i] for i in sorted(traces)])
    confidence = max(r["confidence"] for r in p["requirements"])
    doc = metrics_document(ruleset, metrics_report(ruleset, matrix, confidence))
    atomic_write_json(run / "metrics.json", doc)
    atomic_write_json(run / "manifest.json", manifest_doc(records))
    entries = [SignedTrace(index=r.index, trace_id=r.trace_id, sha256=r.sha256) for r in records]
    p["traces"]["entries"] = [e.model_dump() for e in entries]
    p["traces"]["digest"]["sha256"] = trace_manifest_digest(entries)
    p["rollouts"]["complete"] = len(records)
    p["metrics"] = {
        "digest": {"sha256": file_sha256(run / "metrics.json")},
        "report": json.loads((run / "metrics.json").read_text()),
    }
    redecide(p, counts_of(matrix), len(p["rollouts"]["incomplete"]))
    status = status_doc(
        planned=len(records), completed=len(records), incomplete=(), outcome=p["outcome"]
    )
    atomic_write_json(run / "status.json", status)
    write_verdict(run / "verdict.json", sign_statement(st, key))
    return st


def archived(run: Path) -> dict[int, Trace]:
    entries = statement_of(run / "verdict.json")["predicate"]["traces"]["entries"]
    return {e["index"]: read_parquet(run / "traces" / f"{e['trace_id']}.parquet") for e in entries}


def relabel(trace: Trace, like: Trace) -> Trace:
    """``trace``'s signals under ``like``'s id, seed, index and parameters (a relabelled copy)."""
    return replace(like, signals=dict(trace.signals), dt=trace.dt, units=trace.units)


def set_campaign_content(p: dict[str, Any], content: Mapping[str, Any]) -> None:
    p["campaign"]["content"] = dict(content)
    p["campaign"]["digest"]["sha256"] = hashlib.sha256(canonical_json(content)).hexdigest()
