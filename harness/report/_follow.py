"""Summaries of a run's traces made while the run is still going: the report's head start.

While rollouts still run, the figures of one rollout that the page would show so far (a
rule's worst, a detail figure) are drawn ahead (:meth:`Summaries.draw_next`), each kept with
the SHA-256 of the trace it was drawn from. Once every planned trace is summarised (the
driver is then computing the metrics and signing), the other figures are drawn too
(:meth:`Summaries.draw_early`); the page takes them only if the signed run is exactly what
they were drawn from (:meth:`Summaries.early_figures`: the same campaign name and scenario,
rule file, path budget, and trace ids, plan rows and SHA-256s), and only if the whole traces
the detail figures read still have the bytes summarised. Failing that, it takes a figure
drawn ahead only for the signed SHA-256 of its trace (:meth:`Summaries.drawn_before`).

A report child (``harness.certification._report_apart``) waits for the verdict while the
rollouts run; meanwhile it reads each trace file that appears in the run folder and keeps its
summary (:func:`harness.report._load.summarise`) with the SHA-256 of the very bytes it
parsed. Once the verdict is signed, :func:`harness.report._load.load_run_beside` takes a
summary only for a trace whose signed entry lists that SHA-256, for the rule file and the
points per path the summary was made with; any other trace (changed, missing, made by another
rule file) is read again as ``rover-harness report`` would. So the page never shows anything
but the signed bytes, and nothing here is written to disk or trusted as evidence.
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

from harness import _runfolder as runfolder
from harness._files import MAX_TRACE_BYTES, file_sha256, read_regular

if TYPE_CHECKING:
    from harness.report._load import RolloutView, RunView
    from harness.report._page import Drawn
    from harness.rules import RuleSet

__all__ = ["EarlyFigures", "Summaries"]

Basis = tuple[object, ...]

#: From which share of the planned rollouts in the figures of one rollout are drawn ahead:
#: before it, the rollouts the page would show change too often (at 1,000 rollouts, 57
#: detail figures drawn for the 12 shown when drawn from the first trace on; from a quarter
#: on, about 12 ln 4, 17 more).
AHEAD_FROM = 0.25


@dataclass(frozen=True)
class EarlyFigures:
    """Figures drawn before the verdict, and what they were drawn from."""

    basis: Basis
    figures: Mapping[str, Any]


def _basis(
    name: str,
    scenario: Mapping[str, Any],
    rules_sha256: str | None,
    per_path: int,
    rows: Iterable[tuple[str, int, str | None]],
) -> Basis:
    """What a run's figures depend on (equal bases, equal figures)."""
    params = json.dumps(scenario.get("params", {}), sort_keys=True, default=str)
    return (name, str(scenario.get("backend", "")), params, rules_sha256, per_path, tuple(rows))


class Summaries:
    """Trace id -> (file SHA-256, summary), for one run folder, rule file and path budget.

    Args:
        run_dir: the run folder being written.
        per_path: the points per path the final report will keep
            (``points_per_path(planned rollouts)``).
    """

    def __init__(self, run_dir: Path, per_path: int) -> None:
        self.run_dir = Path(run_dir)
        self.per_path = per_path
        self.rules_sha256: str | None = None
        self.early: EarlyFigures | None = None
        self._ruleset: RuleSet | None = None
        self._seen: set[str] = set()
        self._done: dict[str, tuple[str, RolloutView]] = {}
        self._scene: tuple[str, dict[str, Any], Any] | None = None
        self._journal = -1  # the journal's size at the last look into the folder
        self._ahead = -1  # summaries made when draw_next last found nothing left to draw
        #: (kind, name, trace id, plan row) -> (the trace's SHA-256, the figure's value)
        self._drawn: dict[tuple[str, Any, str, int], tuple[str, Any]] = {}

    @classmethod
    def for_plan(cls, run_dir: Path, planned: int) -> Summaries:
        """For a run of ``planned`` rollouts (the points per path its report will keep)."""
        from harness.report._load import points_per_path

        return cls(run_dir, points_per_path(planned))

    def __len__(self) -> int:
        return len(self._done)

    def poll(self) -> int:
        """Summarise the trace files that appeared since the last call; returns how many.

        A file that cannot be read or summarised is skipped (the final report reads it again
        and says what is wrong with it).
        """
        from harness.errors import HarnessError
        from harness.report._load import body_formula, summarise
        from harness.rules import load_rules
        from harness.traces import read_parquet

        folder = self.run_dir / runfolder.TRACES
        try:  # a trace is archived before its journal line: no new line, no new trace
            grown = os.stat(self.run_dir / runfolder.JOURNAL).st_size
        except OSError:
            grown = -1
        if grown == self._journal and grown >= 0:
            return 0
        try:
            if self._ruleset is None:
                raw = read_regular(self.run_dir / runfolder.RULES)
                self._ruleset = load_rules(self.run_dir / runfolder.RULES)
                self.rules_sha256 = hashlib.sha256(raw).hexdigest()
                self._bodies = {r.id: body_formula(r) for r in self._ruleset.rules}
            ruleset = self._ruleset
            names = [e.name for e in os.scandir(folder) if e.name.endswith(runfolder.TRACE_SUFFIX)]
        except (OSError, HarnessError):
            return 0
        self._journal = grown
        made = 0
        for name in sorted(set(names) - self._seen):
            self._seen.add(name)
            path = folder / name
            try:
                data = read_regular(path, max_bytes=MAX_TRACE_BYTES)
                trace = read_parquet(path, data=data)
                index = int(trace.meta.get("index", -1) or 0)
                seed = int(trace.meta.get("seed") or 0)
                view = summarise(trace, index, seed, ruleset, self._bodies, self.per_path)
            except (OSError, HarnessError, ValueError, TypeError):
                continue
            self._done[trace.trace_id] = (hashlib.sha256(data).hexdigest(), view)
            made += 1
        return made

    def get(
        self, trace_id: str, sha256: str, index: int, seed: int | None, per_path: int
    ) -> RolloutView | None:
        """The summary of trace ``trace_id`` if it was made from bytes of SHA-256 ``sha256``
        with ``per_path`` points per path, as plan row ``index`` (``seed``: the plan's seed,
        ``None`` to keep the trace's own)."""
        found = self._done.get(trace_id)
        if found is None or found[0] != sha256 or per_path != self.per_path:
            return None
        view = found[1]
        return replace(view, index=index, seed=view.seed if seed is None else seed)

    def _context(self) -> tuple[str, dict[str, Any], Any] | None:
        """The campaign's name, scenario and arena (``campaign.json``), read once; ``None``
        while it cannot be read."""
        from harness.report._arena import arena_for

        if self._scene is None:
            try:
                doc = json.loads(read_regular(self.run_dir / runfolder.CAMPAIGN_JSON))["campaign"]
                name, scenario = str(doc["name"]), dict(doc["scenario"])
            except (OSError, ValueError, KeyError, TypeError):
                return None
            backend, params = str(scenario.get("backend", "")), dict(scenario.get("params", {}))
            self._scene = (name, scenario, arena_for(backend, params))
        return self._scene

    def _view(self, arena: Any) -> RunView:
        """The run as summarised so far (no verdict yet: what the figures need)."""
        from harness.report._load import RunView

        assert self._ruleset is not None
        views = sorted((view for _, view in self._done.values()), key=lambda v: v.index)
        return RunView(
            path=self.run_dir,
            statement={},
            keyid="",
            metrics_doc={},
            metrics=None,
            ruleset=self._ruleset,
            rollouts=tuple(views),
            arena=arena,
        )

    def draw_next(self, planned: int) -> bool:
        """While rollouts still run, draw one figure of one rollout (a rule's worst, or a
        detail) that the page would show if the run ended now and that is not drawn yet;
        returns whether one was. A later rollout may take its place on the page: then it is
        only not used; so none is drawn before :data:`AHEAD_FROM` of the ``planned`` traces
        are summarised. Each is kept for the SHA-256 of the trace it was drawn from."""
        from harness.errors import HarnessError
        from harness.report._page import figure_jobs

        if not planned * AHEAD_FROM <= len(self._done) < planned or self._ruleset is None:
            return False
        if self._ahead == len(self._done):
            return False  # nothing new since everything the page would show was drawn
        scene = self._context()
        if scene is None:
            return False
        name, _, arena = scene
        jobs = [
            (rollout, kind, what, job)
            for _, kind, what, rollout, job in figure_jobs(self._view(arena), name)
            if rollout is not None and rollout.trace_id is not None
        ]
        # the likeliest to stay on the page first: the most violating details, then the worst
        jobs.sort(key=lambda j: (j[1] != "details", min(j[0].rho.values(), default=0.0)))
        for rollout, kind, what, job in jobs:
            tid, index = rollout.trace_id or "", rollout.index
            if (kind, what, tid, index) in self._drawn:
                continue
            sha = self._done[tid][0]
            try:
                value = job()[2]
                if file_sha256(self._trace(tid)) != sha:
                    sha = ""  # a trace changed since it was summarised: never taken
            except (OSError, HarnessError):
                return False
            self._drawn[(kind, what, tid, index)] = (sha, value)
            return True
        self._ahead = len(self._done)
        return False

    def _before(self, signed: Mapping[str, str | None]) -> Drawn:
        """Figures of one rollout drawn before, for the trace SHA-256s ``signed``."""

        def before(kind: str, what: Any, rollout: RolloutView) -> Any:
            tid = rollout.trace_id or ""
            found = self._drawn.get((kind, what, tid, rollout.index))
            if found is None or found[0] != signed.get(tid):
                return None
            return found[1]

        return before

    def draw_early(self, planned: int) -> bool:
        """Draw the figures once ``planned`` traces are summarised (as the signed run will
        show them, if it holds just those); returns whether they are drawn."""
        from harness.errors import HarnessError
        from harness.report._load import worst_rollouts
        from harness.report._page import detail_rollouts, figures

        if self.early is not None or len(self._done) < planned or self._ruleset is None:
            return self.early is not None
        scene, self._scene = self._scene, None  # read again: what the basis names
        if self._context() != scene:
            self._drawn.clear()  # drawn for another campaign name or scenario
        scene = self._context()
        if scene is None:
            return False
        name, scenario, arena = scene
        run = self._view(arena)
        try:
            shas = {tid: sha for tid, (sha, _) in self._done.items()}
            drawn = figures(run, name, self._before(shas))
            used = (*worst_rollouts(run).values(), *detail_rollouts(run))
            read = {r.trace_id or "" for r in used}
            if any(file_sha256(self._trace(tid)) != self._done[tid][0] for tid in read):
                return False  # a trace changed since it was summarised
        except (OSError, HarnessError):
            return False
        views = run.rollouts
        rows = ((v.trace_id or "", v.index, self._done[v.trace_id or ""][0]) for v in views)
        basis = _basis(name, scenario, self.rules_sha256, self.per_path, rows)
        self.early = EarlyFigures(basis, drawn)
        return True

    def _signed(self, run: RunView) -> tuple[Basis, dict[str, str | None]]:
        """The basis of the signed ``run``'s figures, and its trace id -> signed SHA-256."""
        from harness.report._load import points_per_path

        entries = run.predicate.get("traces", {}).get("entries", [])
        signed = {str(e["trace_id"]): str(e.get("sha256")) for e in entries}
        rows = ((r.trace_id or "", r.index, signed.get(r.trace_id or "")) for r in run.complete)
        rules = file_sha256(run.path / runfolder.RULES)
        scenario = dict(run.predicate.get("scenario", {}))
        per_path = points_per_path(len(entries))
        return _basis(run.name, scenario, rules, per_path, rows), dict(signed)

    def early_figures(self, run: RunView) -> Mapping[str, Any] | None:
        """The figures drawn early, if the signed ``run`` is what they were drawn from."""
        if self.early is None:
            return None
        basis, _ = self._signed(run)
        return self.early.figures if basis == self.early.basis else None

    def drawn_before(self, run: RunView) -> Drawn | None:
        """Figures of one rollout drawn while the run went on that the signed ``run`` may
        take: drawn under its campaign name and scenario, rule file and path budget, each
        from a trace of the signed SHA-256 at the same plan row; ``None`` if none may be."""
        if self._scene is None or not self._drawn:
            return None
        basis, signed = self._signed(run)
        name, scenario, _ = self._scene
        ours = _basis(name, scenario, self.rules_sha256, self.per_path, ())
        if basis[:-1] != ours[:-1]:  # everything but the rows
            return None
        return self._before(signed)

    def _trace(self, trace_id: str) -> Path:
        return self.run_dir / runfolder.trace_file(trace_id)
