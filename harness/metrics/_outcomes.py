"""How each rollout ended (goal / collision / timeout / error), counted for ``metrics.json``.

A completed rollout's outcome is the ``outcome`` its trace's meta records (the rollout runner
copies the backend's ``info["outcome"]``); traces written elsewhere (CSV files, older
archives) fall back to their last sample's ``goal_reached`` / ``collided`` signals. A rollout
that never completed counts as ``error`` whatever the executor's reason (``error``,
``crashed``, ``timeout`` of the worker): it has no trace. ``unknown`` counts completed traces
that say neither.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from enum import Enum
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from harness.traces import Trace

__all__ = ["RolloutOutcome", "outcome_counts", "trace_outcome"]


class RolloutOutcome(Enum):
    """How one rollout ended."""

    GOAL = "goal"  #: reached the goal
    COLLISION = "collision"  #: hit an obstacle or wall
    TIMEOUT = "timeout"  #: ran out of steps (the episode's budget, not the worker's clock)
    ERROR = "error"  #: did not complete (no trace)
    UNKNOWN = "unknown"  #: completed, but the trace records no outcome


def _from_signals(signals: Mapping[str, object]) -> RolloutOutcome:
    import numpy as np

    def last(name: str) -> float | None:
        values = signals.get(name)
        if values is None:
            return None
        arr = np.asarray(values, dtype=np.float64)
        return float(arr[-1]) if arr.size else None

    if (last("collided") or 0.0) > 0.5:
        return RolloutOutcome.COLLISION
    if (last("goal_reached") or 0.0) > 0.5:
        return RolloutOutcome.GOAL
    return RolloutOutcome.UNKNOWN


def trace_outcome(trace: Trace) -> RolloutOutcome:
    """The outcome a trace records (meta first, then its last sample's flags).

    >>> import numpy as np
    >>> from harness.traces import Trace
    >>> trace_outcome(Trace("a", {"x": np.zeros(2)}, meta={"outcome": "collision"})).value
    'collision'
    >>> trace_outcome(Trace("b", {"goal_reached": np.array([0.0, 1.0])})).value
    'goal'
    """
    recorded = trace.meta.get("outcome")
    if isinstance(recorded, str):
        try:
            found = RolloutOutcome(recorded)
        except ValueError:
            found = RolloutOutcome.UNKNOWN
        if found not in (RolloutOutcome.ERROR, RolloutOutcome.UNKNOWN):
            return found
    return _from_signals(trace.signals)


def outcome_counts(outcomes: Iterable[RolloutOutcome], *, incomplete: int = 0) -> dict[str, int]:
    """Counts of every outcome (all keys present, in enum order); ``incomplete`` adds errors.

    >>> outcome_counts([RolloutOutcome.GOAL, RolloutOutcome.GOAL], incomplete=1)
    {'goal': 2, 'collision': 0, 'timeout': 0, 'error': 1, 'unknown': 0}
    """
    counts = {o.value: 0 for o in RolloutOutcome}
    for outcome in outcomes:
        counts[outcome.value] += 1
    counts[RolloutOutcome.ERROR.value] += int(incomplete)
    return counts
