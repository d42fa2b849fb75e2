"""Summaries of a run's traces made while the run is still going: the report's head start.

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
import os
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING

from harness import _runfolder as layout
from harness._files import MAX_TRACE_BYTES, read_regular

if TYPE_CHECKING:
    from harness.report._load import RolloutView

__all__ = ["Summaries"]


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
        self._seen: set[str] = set()
        self._done: dict[str, tuple[str, RolloutView]] = {}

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

        folder = self.run_dir / layout.TRACES
        try:
            if self.rules_sha256 is None:
                raw = read_regular(self.run_dir / layout.RULES)
                ruleset = load_rules(self.run_dir / layout.RULES)
                self.rules_sha256 = hashlib.sha256(raw).hexdigest()
                self._ruleset = ruleset
                self._bodies = {r.id: body_formula(r) for r in ruleset.rules}
            names = [e.name for e in os.scandir(folder) if e.name.endswith(layout.TRACE_SUFFIX)]
        except (OSError, HarnessError):
            return 0
        made = 0
        for name in sorted(set(names) - self._seen):
            self._seen.add(name)
            path = folder / name
            try:
                data = read_regular(path, max_bytes=MAX_TRACE_BYTES)
                trace = read_parquet(path, data=data)
                seed = int(trace.meta.get("seed") or 0)
                view = summarise(trace, -1, seed, self._ruleset, self._bodies, self.per_path)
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
