"""Traces summarised while a run goes on: used only for the signed bytes, the same page."""

from __future__ import annotations

import dataclasses
import shutil
from pathlib import Path

import pytest

from harness.report._follow import Summaries
from harness.report._load import load_run, points_per_path
from harness.report._write import _build
from tests.harness.report.conftest import statement

pytestmark = pytest.mark.pybullet


def _summaries(run: Path) -> Summaries:
    entries = statement(run)["traces"]["entries"]
    summaries = Summaries(run, points_per_path(len(entries)))
    assert summaries.poll() == len(entries) == len(list((run / "traces").iterdir()))
    assert summaries.poll() == 0  # each file once
    return summaries


def _copy(run: Path, tmp_path: Path) -> tuple[Path, Summaries, int]:
    """A copy of ``run`` to alter, its summaries, and its planned rollout count."""
    copy = tmp_path / "copy"
    shutil.copytree(run, copy)
    return copy, _summaries(copy), len(statement(copy)["traces"]["entries"])


def test_the_page_from_summaries_is_the_page_from_the_archive(edge_run: Path) -> None:
    summaries = _summaries(edge_run)
    assert _build(edge_run, None, summaries)[0] == _build(edge_run, None)[0]


def test_a_summary_is_taken_only_for_its_bytes_rule_file_and_path_budget(edge_run: Path) -> None:
    summaries = _summaries(edge_run)
    view = load_run(edge_run)
    entry = statement(edge_run)["traces"]["entries"][0]
    tid, sha, per_path = entry["trace_id"], entry["sha256"], summaries.per_path
    made = summaries.get(tid, sha, view.complete[0].index, view.complete[0].seed, per_path)
    assert made is not None
    assert made.trace_id == tid
    assert made.rho == view.complete[0].rho
    assert made.seed == view.complete[0].seed
    assert summaries.get(tid, "0" * 64, 0, None, per_path) is None  # other bytes signed
    assert summaries.get(tid, sha, 0, None, per_path + 1) is None  # another path budget
    assert summaries.get("rollout-99999", sha, 0, None, per_path) is None


def test_the_report_reads_again_only_what_was_not_summarised_with_this_rule_file(
    edge_run: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from harness.report import _load
    from harness.report._parallel import ENV

    monkeypatch.setenv(ENV, "0")  # one process: every summary made is counted here
    made: list[str] = []
    real = _load.summarise
    monkeypatch.setattr(_load, "summarise", lambda t, *a: made.append(t.trace_id) or real(t, *a))
    copy = tmp_path / "copy"
    shutil.copytree(edge_run, copy)
    summaries = _summaries(copy)
    made.clear()
    _build(copy, None, summaries)
    assert made == []
    rules = copy / "rules.yaml"
    rules.write_text(rules.read_text() + "\n")  # another rule file: nothing taken
    _build(copy, None, summaries)
    assert sorted(made) == sorted(e["trace_id"] for e in statement(copy)["traces"]["entries"])


def test_figures_drawn_before_the_verdict_are_the_pages_and_are_used(
    pair_runs: tuple[Path, Path], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from harness.report import _page

    copy, summaries, planned = _copy(pair_runs[0], tmp_path)
    assert not summaries.draw_early(planned + 1)  # a rollout still running: nothing drawn
    assert summaries.draw_early(planned)
    page = _build(copy, None)[0]

    monkeypatch.setattr(_page, "figures", _not_again)
    assert _build(copy, None, summaries)[0] == page


def test_figures_drawn_before_the_verdict_are_dropped_for_another_run(
    pair_runs: tuple[Path, Path], tmp_path: Path
) -> None:
    copy, summaries, planned = _copy(pair_runs[0], tmp_path)
    doc = (copy / "campaign.json").read_text()
    assert '"name": "left"' in doc
    (copy / "campaign.json").write_text(doc.replace('"name": "left"', '"name": "other"', 1))
    assert summaries.draw_early(planned)  # drawn under another campaign name ...
    view = load_run(copy)
    assert summaries.early_figures(view) is None  # ... so not this run's
    assert _build(copy, None, summaries)[0] == _build(copy, None)[0]


def _not_again(*args: object, **kwargs: object) -> None:
    raise AssertionError("figure drawn again")


def _draw_ahead(summaries: Summaries, planned: int) -> int:
    """Draw, as while a rollout still runs, every figure of one rollout the page would show."""
    drawn = 0
    while summaries.draw_next(planned + 1):
        drawn += 1
    assert not summaries.draw_next(planned)  # every rollout in: the rest is draw_early's
    return drawn


def test_figures_of_one_rollout_drawn_while_rollouts_run_are_the_pages(
    pair_runs: tuple[Path, Path], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from harness.report import _page

    copy, summaries, planned = _copy(pair_runs[0], tmp_path)
    page = _build(copy, None)[0]
    rules = len(load_run(copy).ruleset.rules)
    assert _draw_ahead(summaries, planned) == planned + rules  # every detail, each worst
    monkeypatch.setattr(_page, "_detail", _not_again)
    monkeypatch.setattr(_page, "_worst", _not_again)
    assert summaries.draw_early(planned)  # only the trajectories and histograms are left
    assert _build(copy, None, summaries)[0] == page


def test_figures_drawn_ahead_serve_a_run_whose_early_figures_were_never_drawn(
    pair_runs: tuple[Path, Path], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from harness.report import _page

    copy, summaries, planned = _copy(pair_runs[0], tmp_path)
    page = _build(copy, None)[0]
    _draw_ahead(summaries, planned)  # a rollout that never completes: no early figures
    monkeypatch.setattr(_page, "_detail", _not_again)
    monkeypatch.setattr(_page, "_worst", _not_again)
    assert _build(copy, None, summaries)[0] == page


def test_figures_drawn_ahead_are_taken_only_for_the_signed_bytes_and_campaign(
    pair_runs: tuple[Path, Path], tmp_path: Path
) -> None:
    copy, summaries, planned = _copy(pair_runs[0], tmp_path)
    _draw_ahead(summaries, planned)
    view = load_run(copy)
    before = summaries.drawn_before(view)
    assert before is not None
    worst = view.complete[0]
    assert before("details", worst.index, worst) is not None
    other = dataclasses.replace(worst, trace_id="rollout-99999")
    assert before("details", worst.index, other) is None  # not a trace it was drawn from
    assert (
        before("details", worst.index + 1, dataclasses.replace(worst, index=worst.index + 1))
        is None
    )
    doc = (copy / "campaign.json").read_text()
    (copy / "campaign.json").write_text(doc.replace('"name": "left"', '"name": "other"', 1))
    summaries.early = None
    assert summaries.draw_early(planned)  # campaign.json read again: another name ...
    assert summaries.drawn_before(view) is None  # ... so nothing drawn ahead is this run's
