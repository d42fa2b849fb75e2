"""A hand-written controller, certified as a ``callable`` policy.

rover-harness calls it with a batch: ``obs`` has shape ``(K, 3)``, one row per cart, and it
returns ``K`` actions.
"""

from __future__ import annotations

import numpy as np


def brake_to_target(obs: np.ndarray) -> np.ndarray:
    """Push towards the target, and against the motion once the cart would overshoot it."""
    error, velocity = obs[:, 0], obs[:, 1]
    want = -1.5 * error - 2.0 * velocity  # a PD law on the position error
    return np.where(want > 0.05, 2, np.where(want < -0.05, 0, 1)).astype(np.int64)
