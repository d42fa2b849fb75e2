"""Robustness of one formula over many traces at once.

Traces are sorted by length and stacked into 2-D blocks of similar length (within a factor of
two, so padding at most doubles the work); each block is one vectorised evaluation in which
every row keeps its own end of trace (see ``Context.valid``).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
from numpy.typing import NDArray

from harness.stl import _offline
from harness.stl._formula import Formula

__all__ = ["robustness_batch", "satisfied_batch"]

_MAX_BLOCK_ELEMENTS = 1 << 22


def _signals_and_id(trace: object, index: int) -> tuple[Mapping[str, object], str]:
    """Accept a mapping of signals or any object with ``.signals`` (and ``.trace_id``)."""
    if isinstance(trace, Mapping):
        return trace, f"#{index}"
    signals = getattr(trace, "signals", None)
    if not isinstance(signals, Mapping):
        raise TypeError(
            f"trace #{index} must be a mapping of signal arrays or have a .signals mapping, "
            f"got {type(trace).__name__}"
        )
    tid = getattr(trace, "trace_id", None)
    return signals, str(tid) if tid is not None else f"#{index}"


def _collect(
    traces: Sequence[object], names: list[str]
) -> tuple[
    list[list[NDArray[np.float64]]], list[str], list[Mapping[str, object]], NDArray[np.int64]
]:
    """Per trace: its signal arrays (in ``names`` order), id and length; shapes checked.

    Finiteness is checked later on whole blocks (one pass instead of one per trace); the
    per-trace checks fall back to :func:`_offline.prepare_signals` for the error message.
    """
    arrays: list[list[NDArray[np.float64]]] = []
    ids: list[str] = []
    raw: list[Mapping[str, object]] = []
    lengths = np.empty(len(traces), dtype=np.int64)
    for i, trace in enumerate(traces):
        signals, tid = _signals_and_id(trace, i)
        try:
            arrs = [np.asarray(signals[name], dtype=np.float64) for name in names]
        except (KeyError, TypeError, ValueError):
            arrs = []
        n = arrs[0].shape[0] if arrs and arrs[0].ndim == 1 else -1
        if not names or not arrs or n < 1 or any(x.ndim != 1 or x.shape[0] != n for x in arrs):
            env, n = _offline.prepare_signals(signals, names, tid)  # raises, or no signals needed
            arrs = [env[name] for name in names]
        arrays.append(arrs)
        ids.append(tid)
        raw.append(signals)
        lengths[i] = n
    return arrays, ids, raw, lengths


def _batch(formula: Formula, traces: Sequence[object], boolean: bool) -> NDArray[np.float64]:
    if len(traces) == 0:
        return np.empty(0)
    formula._check_unit()
    names = sorted(formula.signals)
    arrays, ids, raw, lengths = _collect(traces, names)
    out = np.empty(len(traces))
    order = np.argsort(lengths, kind="stable")
    start = 0
    while start < len(order):
        shortest = int(lengths[order[start]])
        stop = start + 1
        while (
            stop < len(order)
            and lengths[order[stop]] <= 2 * shortest
            and (stop - start + 1) * int(lengths[order[stop]]) <= _MAX_BLOCK_ELEMENTS
        ):
            stop += 1
        rows = order[start:stop]
        stacked = _stack([arrays[r] for r in rows], lengths[rows], names)
        for name, block in stacked.items():
            if not np.isfinite(block).all():
                bad = int(rows[int(np.argmax(~np.isfinite(block).all(axis=1)))])
                _offline.prepare_signals(raw[bad], [name], ids[bad])  # raises with the details
        out[rows] = _evaluate(formula, stacked, lengths[rows], [ids[r] for r in rows], boolean)
        start = stop
    return out


def _stack(
    arrays: list[list[NDArray[np.float64]]], lengths: NDArray[np.int64], names: list[str]
) -> dict[str, NDArray[np.float64]]:
    """One ``(rows, max_length)`` array per signal; samples past a row's end are 0."""
    width = int(lengths.max())
    stacked: dict[str, NDArray[np.float64]] = {}
    for j, name in enumerate(names):
        if int(lengths.min()) == width:
            stacked[name] = np.stack([arrs[j] for arrs in arrays])
            continue
        block = np.zeros((len(arrays), width))
        for row, arrs in enumerate(arrays):
            block[row, : arrs[j].shape[0]] = arrs[j]
        stacked[name] = block
    return stacked


def _evaluate(
    formula: Formula,
    stacked: dict[str, NDArray[np.float64]],
    lengths: NDArray[np.int64],
    ids: list[str],
    boolean: bool,
) -> NDArray[np.float64]:
    width = int(lengths.max())
    shape = (int(lengths.shape[0]), width)
    ragged = bool(lengths.min() != width)
    valid = np.arange(width)[None, :] < lengths[:, None] if ragged else None
    ctx = _offline.Context(env=stacked, shape=shape, valid=valid, boolean=boolean, trace_ids=ids)
    result: NDArray[np.float64] = _offline.evaluate(formula.core, ctx)[:, 0]
    return result


def robustness_batch(formula: Formula, traces: Sequence[object]) -> NDArray[np.float64]:
    """The robustness at ``t = 0`` of ``formula`` on each trace (traces may differ in length).

    ``traces`` holds mappings of signal name -> samples, or objects with a ``signals``
    mapping (and optionally ``trace_id``, used in error messages; else ``#index``).

    >>> from harness.stl import parse
    >>> robustness_batch(parse("F (x > 1)"), [{"x": [0, 3]}, {"x": [1, 1, 0.5]}]).tolist()
    [2.0, 0.0]
    """
    return _batch(formula, traces, boolean=False)


def satisfied_batch(formula: Formula, traces: Sequence[object]) -> NDArray[np.bool_]:
    """The Boolean verdict at ``t = 0`` of ``formula`` on each trace."""
    return _batch(formula, traces, boolean=True) > 0
