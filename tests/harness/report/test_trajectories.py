"""The trajectory panels (harness/report/_figures.py, written by harness/report/_svg.py): one
panel per rule, every complete rollout's path in each, the rule's violating segments in red
as many as the masks give, the same bytes again."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

from harness.report import _figures as F
from harness.report import _svg as S
from harness.report._load import load_run

pytestmark = pytest.mark.pybullet

_NS = {"s": "http://www.w3.org/2000/svg"}


def _panels(svg: str) -> list[ET.Element]:
    root = ET.fromstring(svg)
    return [g for g in root.iter("{http://www.w3.org/2000/svg}g") if g.get("id", "")[:5] == "axes_"]


def _stroked(panel: ET.Element, colour: str) -> list[ET.Element]:
    return [
        p
        for g in panel.findall(f".//s:g[@stroke='{colour}']", _NS)
        for p in g.findall("s:path", _NS)
    ]


def test_every_panel_draws_every_path_and_its_rules_segments(
    pair_runs: tuple[Path, Path], edge_run: Path
) -> None:
    for run in (*pair_runs, edge_run):
        view = load_run(run)
        rules = view.ruleset.rules
        drawn = [r for r in view.complete if r.path is not None and len(r.path) > 1]
        svg, counts = F.trajectories(view.complete, rules, view.arena, salt="t")
        panels = _panels(svg)
        assert len(panels) == len(rules)
        for panel, rule in zip(panels, rules, strict=True):
            assert len(_stroked(panel, F.PATH)) == len(drawn)
            segments = sum(
                len(F._segments(r.path, r.violating[rule.id])) for r in drawn if r.path is not None
            )
            assert counts[rule.id] == segments == len(_stroked(panel, F.VIOLATION))
            titles = [t.text for t in panel.iter("{http://www.w3.org/2000/svg}text")]
            assert rule.name in titles
        assert sum(counts.values()) > 0  # something is violated in these runs
        assert F.trajectories(view.complete, rules, view.arena, salt="t") == (svg, counts)


def test_equal_panels_share_their_path_data(pair_runs: tuple[Path, Path]) -> None:
    view = load_run(pair_runs[0])
    svg, _ = F.trajectories(view.complete, view.ruleset.rules, view.arena, salt="t")
    first, *others = ([p.get("d") for p in _stroked(panel, F.PATH)] for panel in _panels(svg))
    assert others
    assert all(d == first for d in others)  # drawn relative to each panel's corner


def test_simplify_keeps_every_point_within_its_tolerance() -> None:
    rng = np.random.default_rng(7)
    walk = np.cumsum(rng.normal(0.0, 0.3, (5000, 2)), axis=0)
    kept = S.simplify(walk)
    assert len(kept) < len(walk)
    assert kept[0].tolist() == walk[0].tolist()
    assert kept[-1].tolist() == walk[-1].tolist()
    # every dropped point lies within the passes' total tolerance of the drawn line
    segs_a, segs_b = kept[:-1], kept[1:]
    d = segs_b - segs_a
    length2 = np.maximum((d * d).sum(axis=1), 1e-300)
    for p in walk[::7]:
        t = np.clip(((p - segs_a) * d).sum(axis=1) / length2, 0.0, 1.0)
        nearest = np.hypot(*(segs_a + t[:, None] * d - p).T).min()
        assert nearest <= S.SIMPLIFY_TOLERANCE * S.SIMPLIFY_PASSES + 1e-9


def test_simplifying_many_paths_at_once_is_simplifying_each() -> None:
    rng = np.random.default_rng(3)
    paths = [np.cumsum(rng.normal(0.0, 0.2, (n, 2)), axis=0) for n in (0, 1, 2, 3, 50, 7, 400)]
    together = S.simplify_all(paths)
    assert len(together) == len(paths)
    for alone, path in zip(together, paths, strict=True):
        assert alone.tolist() == S.simplify(path).tolist()
