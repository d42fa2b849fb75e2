"""Reading a run for the report (harness/report/_load.py): each rollout's robustness and
verdict per rule are the plain evaluators' on its archived trace, and the metrics' counts."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from harness.report._load import evaluate_rule, intervals, load_run, read_full_trace
from tests.harness.report.conftest import read_json, statement

pytestmark = pytest.mark.pybullet


def test_each_rollouts_values_are_those_of_its_trace(edge_run: Path) -> None:
    view = load_run(edge_run)
    metrics = read_json(edge_run / "metrics.json")["rules"]
    assert len(view.complete) == 2
    assert len(view.incomplete) == 0
    assert [r.outcome for r in view.policy_failed] == ["policy failed"] * 2  # bad actions
    for rule in view.ruleset.rules:
        satisfied = 0
        for rollout in view.complete:
            trace = read_full_trace(view, rollout)
            f = rule.formula.in_samples(trace.dt) if trace.dt else rule.formula
            rho = f.robustness(trace.signals)
            assert np.float64(rollout.rho[rule.id]).tobytes() == np.float64(rho).tobytes()
            assert rollout.satisfied[rule.id] == f.satisfied(trace.signals)
            mask = evaluate_rule(rule, trace).violating
            starts = [trace.signals["t"][a] for a, _ in intervals(mask)]
            assert [start for start, _ in rollout.intervals[rule.id]] == starts
            satisfied += rollout.satisfied[rule.id]
        assert satisfied == metrics[rule.id]["satisfied"]


def test_a_page_reads_each_archived_trace_once(
    edge_run: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import harness.traces
    from harness.report import build_report

    read = harness.traces.read_parquet
    names: list[str] = []

    def counted(path: Path, data: bytes | None = None, **limits: int) -> harness.traces.Trace:
        names.append(Path(path).name)
        return read(path, data, **limits)

    monkeypatch.setattr(harness.traces, "read_parquet", counted)
    build_report(edge_run)
    entries = statement(edge_run)["traces"]["entries"]
    archived = sorted(f"{e['trace_id']}.parquet" for e in entries)  # not the partial traces
    assert len(archived) == 2
    assert sorted(names) == archived
