"""The report's figures (harness/report/_figures.py) as a reader sees them: the text in each
SVG (titles, axis labels, rule ids), every path and violating segment drawn, the numbers
shown equal to the run's files, and the same bytes again."""

from __future__ import annotations

import re
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

from harness.report import _figures as draw
from harness.report._load import load_run
from tests.harness.report.conftest import read_json

pytestmark = pytest.mark.pybullet

SVG = "{http://www.w3.org/2000/svg}"


def _texts(svg: str) -> list[str]:
    return [t.text or "" for t in ET.fromstring(svg).iter(f"{SVG}text")]


def _moves(svg: str, gid: str) -> int:
    """Polylines drawn in group ``gid`` (one move each)."""
    group = ET.fromstring(svg).find(f".//{SVG}g[@id='{gid}']")
    if group is None:
        return 0
    return sum(len(re.findall(r"M ", p.get("d", ""))) for p in group.iter(f"{SVG}path"))


def test_every_panel_draws_every_path_and_its_rules_segments(
    pair_runs: tuple[Path, Path], edge_run: Path
) -> None:
    for run in (*pair_runs, edge_run):
        view = load_run(run)
        rules = view.ruleset.rules
        drawn = [r for r in view.complete if r.path is not None and len(r.path) > 1]
        svg, counts = draw.trajectories(view.complete, rules, view.arena, salt="t")
        for rule in rules:
            assert _moves(svg, f"paths-{rule.id}") == len(drawn)
            segments = sum(
                len(draw.segments(r.path, r.violating[rule.id]))
                for r in drawn
                if r.path is not None
            )
            assert counts[rule.id] == segments == _moves(svg, f"violations-{rule.id}")
            assert rule.name in _texts(svg)
        assert sum(counts.values()) > 0  # something is violated in these runs
        assert draw.trajectories(view.complete, rules, view.arena, salt="t") == (svg, counts)


def test_a_histogram_names_its_rule_axes_and_infinite_values(edge_run: Path) -> None:
    view = load_run(edge_run)
    metrics = read_json(edge_run / "metrics.json")["rules"]
    for rule in view.ruleset.rules:
        svg = draw.histogram([r.rho[rule.id] for r in view.complete], rule, salt="h")
        texts = _texts(svg)
        assert {rule.name, "robustness", "rollouts"} <= set(texts)
        pos, neg = metrics[rule.id]["n_pos_infinite"], metrics[rule.id]["n_neg_infinite"]
        if pos or neg:
            assert f"+inf {pos}, \u2212inf {neg}" in texts
        else:
            assert not any("inf" in t for t in texts)


def test_the_worst_rollout_figure_shows_each_signal_and_its_threshold(edge_run: Path) -> None:
    from harness.report._load import evaluate_rule, intervals
    from harness.stl import thresholds

    view = load_run(edge_run)
    shaded_any = False
    for rule in view.ruleset.rules:
        rollout, trace = view.worst[rule.id]
        assert rollout.rho[rule.id] == min(r.rho[rule.id] for r in view.complete)
        spans = rollout.intervals[rule.id]
        assert len(spans) == len(intervals(evaluate_rule(rule, trace).violating))
        svg = draw.signals_of_worst(rule, trace, spans, thresholds(rule.formula), salt="w")
        texts = _texts(svg)
        assert f"{rule.name}: {rollout.trace_id}" in texts
        assert "time (s)" in texts
        red = [e for e in ET.fromstring(svg).iter(f"{SVG}path") if "#d62728" in e.get("style", "")]
        assert len(red) == len(spans) * len(rule.formula.signals)
        shaded_any |= bool(spans)
    assert shaded_any
    assert "yaw_rate (rad/s)" in _texts(
        draw.signals_of_worst(view.ruleset["no_sharp_turns"], trace, [], {}, salt="w")
    )


def test_the_satisfaction_figure_writes_each_runs_rate(pair_runs: tuple[Path, Path]) -> None:
    a, b = (load_run(r) for r in pair_runs)
    rules = a.ruleset.ids
    sides = [("A", a.metrics.rules, draw.PATH), ("B", b.metrics.rules, draw.SECOND)]  # type: ignore[union-attr]
    svg = draw.satisfaction(rules, sides, salt="s")
    texts = _texts(svg)
    for run in pair_runs:
        for rid, m in read_json(run / "metrics.json")["rules"].items():
            assert f"{100 * m['satisfaction']:.1f} %" in texts
            assert rid in texts
    assert {"A", "B", "satisfaction (with confidence interval)"} <= set(texts)
