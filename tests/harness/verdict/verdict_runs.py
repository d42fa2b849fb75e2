"""Build a real signed run folder: campaign, rule file, Parquet traces, metrics, verdict."""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey

from harness._files import atomic_write_json
from harness.campaign import Campaign, load_campaign
from harness.execution import TraceRecord as ArchiveRecord
from harness.execution import campaign_doc, manifest_doc, status_doc
from harness.metrics import evaluate
from harness.rules import load_rules
from harness.traces import Trace, write_parquet
from harness.verdict import (
    Environment,
    SignedTrace,
    build_statement,
    decide,
    file_sha256,
    sign_statement,
    trace_path,
    write_verdict,
)

RULES = """\
schema: 1
scenario: unit
defaults:
  bands:
    trv: {red_below: -0.2, yellow_above: -0.01}
    lrv: {red_below: -0.5, yellow_above: -0.1}
    avrv: {red_below: -0.5, yellow_above: -0.1}
  thresholds: {min_satisfaction: 0.5, edge_case_ratio: 2.0, rare_violation_rate: 0.05}
rules:
  - id: slow
    name: Slow
    description: speed stays below 1
    formula: G(speed < 1.0)
    signals: {speed: m/s}
"""

CAMPAIGN = """\
schema: 1
name: unit-cert
policy: {kind: torchscript, path: policy.pt}
scenario: {backend: unit/slow, params: {}}
sampling: {rollouts: 6, seed: 7}
specs: {file: rules.yaml}
requirements:
  - {rule: slow, min_satisfaction: 0.5, confidence: 0.9}
"""

ENV = Environment(
    python="3.11.0",
    implementation="cpython",
    platform="Linux",
    machine="x86_64",
    packages={"numpy": "2.0.0", "torch": None},
)


def write_run_files(folder: Path, campaign: Campaign, records: list[SignedTrace], outcome: str):
    """campaign.json, manifest.json and status.json as a run writes them (no incomplete)."""
    policy = file_sha256(folder / "policy.pt")
    atomic_write_json(
        folder / "campaign.json",
        campaign_doc(campaign.digest, campaign.model_dump(mode="json"), policy),
    )
    rows = [
        ArchiveRecord(
            index=r.index,
            seed=r.index,
            trace_id=r.trace_id,
            file=f"traces/{r.trace_id}.parquet",
            sha256=r.sha256,
            digest="",
        )
        for r in records
    ]
    atomic_write_json(folder / "manifest.json", manifest_doc(rows))
    doc = status_doc(planned=len(records), completed=len(records), incomplete=(), outcome=outcome)
    atomic_write_json(folder / "status.json", doc)


@dataclass(frozen=True)
class Run:
    path: Path
    campaign: Campaign
    key: Ed25519PrivateKey
    envelope: dict[str, object]


def make_run(folder: Path, key: Ed25519PrivateKey) -> Run:
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "rules.yaml").write_text(RULES, encoding="utf-8")
    (folder / "policy.pt").write_bytes(b"not really torchscript, but hashed all the same")
    (folder / "campaign.yaml").write_text(CAMPAIGN, encoding="utf-8")
    campaign = load_campaign(folder / "campaign.yaml")
    ruleset = load_rules(folder / "rules.yaml")
    campaign.check_against(ruleset)
    (folder / "traces").mkdir()
    traces, records = [], []
    for spec in campaign.plan():
        rng = np.random.default_rng(spec.seed)
        speed = rng.uniform(0.0, 0.9, 20)
        speed[10] += 1.0 if spec.index % 3 == 0 else 0.0  # every third rollout speeds
        trace = Trace(f"rollout-{spec.index:05d}", {"speed": speed}, dt=0.1)
        path = trace_path(folder, trace.trace_id)
        write_parquet(trace, path)
        traces.append(trace)
        records.append(
            SignedTrace(index=spec.index, trace_id=trace.trace_id, sha256=file_sha256(path))
        )
    matrix = evaluate(ruleset, traces)
    k = int(matrix.satisfied[:, 0].sum())
    metrics = {"format": "unit", "rules": {"slow": {"satisfied": k, "n": len(traces)}}}
    (folder / "metrics.json").write_text(json.dumps(metrics, indent=1), encoding="utf-8")
    results, outcome = decide(campaign.requirements, {"slow": (k, len(traces))}, incomplete=0)
    statement = build_statement(
        campaign,
        results=results,
        outcome=outcome,
        metrics=metrics,
        metrics_sha256=hashlib.sha256((folder / "metrics.json").read_bytes()).hexdigest(),
        traces=records,
        batch=1,
        environment=ENV,
    )
    envelope = sign_statement(statement, key)
    write_verdict(folder / "verdict.json", envelope)
    write_run_files(folder, campaign, records, outcome.value)
    return Run(folder, campaign, key, envelope.model_dump(mode="json"))
