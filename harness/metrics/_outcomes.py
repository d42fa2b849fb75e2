"""How each rollout ended (goal / collision / timeout / error, or the env's own names), counted
for ``metrics.json``.

A completed rollout's outcome is the ``outcome`` its trace's meta records (the rollout runner
copies the backend's ``info["outcome"]``): ``goal``, ``collision``, ``timeout``, or any other
name the env gives (:data:`OUTCOME_NAME`: lower-case letters, digits and ``_``, up to 40, such as
``finished`` or ``overheated``). Traces that record none of these (``running``, CSV files, older
archives) fall back to their last sample's ``goal_reached`` / ``collided`` signals. A rollout
that never completed counts as ``error`` whatever the executor's reason (``error``,
``crashed``, ``timeout`` of the worker): it has no trace. ``unknown`` counts completed traces
that say neither. A rollout its policy failed counts as ``policy_failed``, a key present only
when there is one (so the counts of a run without any read as before).
"""

from __future__ import annotations

import re
from collections.abc import Iterable
from enum import Enum
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from harness.traces import Trace

__all__ = ["OUTCOME_NAME", "RolloutOutcome", "outcome_counts", "trace_outcome"]


class RolloutOutcome(Enum):
    """How one rollout ended."""

    GOAL = "goal"  #: reached the goal
    COLLISION = "collision"  #: hit an obstacle or wall
    TIMEOUT = "timeout"  #: ran out of steps (the episode's budget, not the worker's clock)
    ERROR = "error"  #: did not complete (no trace)
    UNKNOWN = "unknown"  #: completed, but the trace records no outcome
    POLICY_FAILED = "policy_failed"  #: the policy failed (raised, malformed, late, died)


#: An outcome name a trace's meta may record (the env's ``info["outcome"]``).
OUTCOME_NAME = r"^[a-z][a-z0-9_]{0,39}$"

#: Names a trace's meta cannot claim: the episode did not end, or what the harness itself says.
_NOT_RECORDED = frozenset({"running", "error", "unknown", "policy_failed"})


def trace_outcome(trace: Trace) -> str:
    """The outcome a trace records (meta first, then its last sample's flags).

    >>> import numpy as np
    >>> from harness.traces import Trace
    >>> trace_outcome(Trace("a", {"x": np.zeros(2)}, meta={"outcome": "collision"}))
    'collision'
    >>> trace_outcome(Trace("b", {"x": np.zeros(2)}, meta={"outcome": "overheated"}))
    'overheated'
    >>> trace_outcome(Trace("c", {"goal_reached": np.array([0.0, 1.0])}))
    'goal'
    """
    import numpy as np

    recorded = trace.meta.get("outcome")
    if (
        isinstance(recorded, str)
        and re.fullmatch(OUTCOME_NAME, recorded)
        and recorded not in _NOT_RECORDED
    ):
        return recorded

    def last_set(name: str) -> bool:
        values = np.asarray(trace.signals.get(name, ()), dtype=np.float64)
        return bool(values.size and values[-1] > 0.5)

    if last_set("collided"):
        return RolloutOutcome.COLLISION.value
    return RolloutOutcome.GOAL.value if last_set("goal_reached") else RolloutOutcome.UNKNOWN.value


def outcome_counts(
    outcomes: Iterable[RolloutOutcome | str], *, incomplete: int = 0, policy_failed: int = 0
) -> dict[str, int]:
    """Counts of every outcome: goal, collision, timeout, then the env's own names (sorted, only
    those seen), then error, unknown and ``policy_failed`` (only when not 0); ``incomplete``
    adds errors.

    >>> outcome_counts([RolloutOutcome.GOAL, "goal"], incomplete=1)
    {'goal': 2, 'collision': 0, 'timeout': 0, 'error': 1, 'unknown': 0}
    >>> outcome_counts(["overheated", "goal"])
    {'goal': 1, 'collision': 0, 'timeout': 0, 'overheated': 1, 'error': 0, 'unknown': 0}
    >>> outcome_counts([], policy_failed=2)["policy_failed"]
    2
    """
    names = [o.value if isinstance(o, RolloutOutcome) else str(o) for o in outcomes]
    fixed = [o.value for o in RolloutOutcome]
    counts = dict.fromkeys(fixed[:3], 0)
    counts.update(dict.fromkeys(sorted(set(names) - set(fixed)), 0))
    counts.update(dict.fromkeys(fixed[3:], 0))
    for name in names:
        counts[name] += 1
    counts[RolloutOutcome.ERROR.value] += int(incomplete)
    counts[RolloutOutcome.POLICY_FAILED.value] += int(policy_failed)
    if not counts[RolloutOutcome.POLICY_FAILED.value]:
        del counts[RolloutOutcome.POLICY_FAILED.value]
    return counts
