"""The trajectory panels drawn in parts (one per process) and joined: the figure's bytes."""

from __future__ import annotations

from pathlib import Path

import pytest

from harness.report import _figures as F
from harness.report._load import load_run

pytestmark = pytest.mark.pybullet


def _draw(run: Path, panels: frozenset[int] | None, salt: str = "s") -> tuple[str, dict[str, int]]:
    view = load_run(run)
    return F.trajectories(view.complete, view.ruleset.rules, view.arena, salt=salt, panels=panels)


def test_parts_joined_are_the_whole_figure(pair_runs: tuple[Path, Path], edge_run: Path) -> None:
    for run in (*pair_runs, edge_run):
        n = len(load_run(run).ruleset.rules)
        assert n >= 2
        assert load_run(run).arena is not None
        whole = _draw(run, None)
        for cut in range(1, n):
            first, rest = frozenset(range(cut)), frozenset(range(cut, n))
            joined = F.join_panels([(_draw(run, first), first), (_draw(run, rest), rest)])
            assert joined == whole
        assert F.join_panels([(_draw(run, frozenset()), frozenset())]) is None  # none drawn


def test_parts_that_disagree_are_not_joined(pair_runs: tuple[Path, Path]) -> None:
    run = pair_runs[0]
    n = len(load_run(run).ruleset.rules)
    first, rest = frozenset({0}), frozenset(range(1, n))
    other = F.join_panels([(_draw(run, first), first), (_draw(run, rest, salt="t"), rest)])
    assert other is None  # another salt: other clip ids
    assert F.join_panels([(_draw(run, first), first)]) is None  # a panel missing
