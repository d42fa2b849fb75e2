"""Thin a path for drawing without losing a violating segment.

A path of ``n`` samples is cut to about ``max_points`` by keeping every k-th sample, plus the
first and last, plus both ends of every change of any rule's violation mask. Between two kept
samples no mask changes, so the decimated segment ``kept[j] -> kept[j+1]`` is violating exactly
when sample ``kept[j]`` is: every violating run, however short (one sample), keeps a segment
of its own.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import numpy.typing as npt

__all__ = ["decimate"]


def decimate(
    n: int, masks: Sequence[npt.NDArray[np.bool_]], max_points: int
) -> npt.NDArray[np.intp]:
    """Indices (sorted, unique) of the samples to keep.

    Args:
        n: samples in the path.
        masks: per rule, ``n`` booleans (True: violating at that sample).
        max_points: points wanted when no mask changes often (at least 2).

    >>> m = np.zeros(1000, dtype=bool); m[500] = True
    >>> keep = decimate(1000, [m], 10)
    >>> 500 in keep and 501 in keep, len(keep) < 20, int(keep[0]), int(keep[-1])
    (True, True, 0, 999)
    """
    if n <= 0:
        return np.zeros(0, dtype=np.intp)
    stride = max(1, int(np.ceil(n / max(2, max_points))))
    keep = [np.arange(0, n, stride), np.array([n - 1])]
    for mask in masks:
        changes = np.flatnonzero(mask[1:] != mask[:-1])  # mask[i] != mask[i+1]
        keep += [changes, changes + 1]
    return np.unique(np.concatenate(keep)).astype(np.intp)
