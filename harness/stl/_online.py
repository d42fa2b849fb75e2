"""Online monitoring: feed samples one by one (or in blocks), get robustness as it is determined.

Delay: the value at ``t`` is determined ``formula.horizon`` (``H``) samples later. With the
default ``block=1`` the update for sample ``t`` returns the robustness at ``t - H`` (``None``
for ``t < H``), computed by the incremental evaluator of :mod:`harness.stl._incremental`: the
formula compiled into per-node step closures over small deques (sliding min/max, running
since), a few microseconds per update. :meth:`OnlineMonitor.finish` returns the last ``H``
values with windows truncated at the trace's end, so the outputs, concatenated, equal the
offline robustness trace.

An outer unbounded ``always`` is not determined before the trace ends, so ``G(body)`` is
monitored as its body with a running minimum on top (``OnlineMonitor.running_min``): each
value is ``min(rho(body, 0..t - H))`` with ``H`` the body's horizon, the rule's robustness over
the determined part of the trace; the last one equals ``rho(G(body), 0)`` on the whole trace.

With ``block=K`` (or when a ``block=1`` monitor is fed by :meth:`OnlineMonitor.update_block`
from its first sample on) samples are buffered and evaluated as numpy blocks: each core node
becomes a *stream* that keeps a short buffer of its children's values and turns newly available
child values into its own with the offline per-node function
(:func:`harness.stl._offline.combine`) applied to slices of the buffers. A value at ``t`` is
computed only once every child value it depends on is final. ``update`` then returns the oldest
determined value not yet returned, or ``None``, so values still arrive in order, up to
``H + K - 1`` samples late; :meth:`OnlineMonitor.update_block` takes a whole block at once.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Mapping
from typing import NoReturn

import numpy as np
from numpy.typing import NDArray

from harness.errors import MissingSignalError, NonFiniteSignalError, SpecError, TraceError
from harness.stl import _ast as syntax
from harness.stl import _desugar, _incremental, _offline
from harness.stl import _windows as windows
from harness.stl._formula import Formula

__all__ = ["OnlineMonitor"]

F64 = NDArray[np.float64]
_EMPTY = np.empty(0)


class _Stream:
    """The values of one core node over a window of time ``[base, base + len(vals))``."""

    __slots__ = ("base", "kids", "lookback", "node", "state", "unbounded_past", "vals")

    def __init__(self, node: syntax.Node) -> None:
        self.node = node
        self.kids = [_Stream(kid) for kid in _offline.children(node)]
        self.vals: F64 = _EMPTY
        self.base = 0
        lookback = 0
        self.unbounded_past = False
        if isinstance(node, syntax.Prev):
            lookback = 1
        elif isinstance(node, syntax.Historically | syntax.Since):
            lo, hi = _offline.bounds(node.interval)
            self.unbounded_past = math.isinf(hi)
            lookback = lo if self.unbounded_past else int(hi)
        self.lookback = lookback
        # the running value of an unbounded past operator before the buffered window
        self.state = math.inf if isinstance(node, syntax.Historically) else -math.inf

    @property
    def done(self) -> int:
        return self.base + int(self.vals.shape[0])

    def get(self, lo: int, hi: int, width: int) -> F64:
        """A copy of the values for ``[lo, hi)``, padded with zeros to ``width`` (never read).

        A copy, because :func:`~harness.stl._offline.combine` may overwrite its inputs.
        """
        part = self.vals[lo - self.base : hi - self.base]
        if part.shape[0] >= width:
            return part[:width].copy()
        return np.concatenate([part, np.zeros(width - part.shape[0])])

    def trim(self, keep_from: int) -> None:
        if keep_from > self.base:
            self.vals = self.vals[keep_from - self.base :]
            self.base = keep_from

    def _target(self, n: int, final: bool) -> int:
        """How far this node's values are determined once the children have advanced."""
        if final:
            return n
        node = self.node
        c = [min(kid.done, n) for kid in self.kids]
        match node:
            case syntax.Always(_, iv):
                return c[0] - int(_offline.bounds(iv)[1])
            case syntax.Until(_, _, iv, _):
                return min(c) - int(_offline.bounds(iv)[1])
            case syntax.Historically(_, iv):
                return c[0] + _offline.bounds(iv)[0]
            case syntax.Since(_, _, iv):
                return min(c[0], c[1] + _offline.bounds(iv)[0])
            case syntax.Next():
                return c[0] - 1
            case syntax.Prev():
                return c[0] + 1
        return min(c)

    def advance(self, block: _offline.Context, n: int, final: bool) -> None:
        """Extend the values with everything the samples ``< n`` determine."""
        if not self.kids:
            if block.shape[1]:
                new = _offline.combine(self.node, (), block)[0]
                self.vals = np.concatenate([self.vals, new]) if self.vals.size else new
            return
        for kid in self.kids:
            kid.advance(block, n, final)
        d0, d1 = self.done, self._target(n, final)
        if d1 <= d0:
            return
        start = max(0, d0 - self.lookback)
        future = isinstance(self.node, syntax.Always | syntax.Until | syntax.Next)
        end = min(min(kid.done for kid in self.kids), n) if future else d1
        slices = [kid.get(start, min(kid.done, end), end - start) for kid in self.kids]
        lead = 0
        if self.unbounded_past:
            lead = 1  # one virtual sample standing for everything before `start`
            slices = [np.concatenate([[self.state], s]) for s in slices]
        ctx = _offline.Context(env={}, shape=(1, end - start + lead), offset=start)
        out = _offline.combine(self.node, [s.reshape(1, -1) for s in slices], ctx)[0]
        new = out[d0 - start + lead : d1 - start + lead]
        self.vals = np.concatenate([self.vals, new]) if self.vals.size else new.copy()
        if self.unbounded_past:
            self._carry(slices, start, d1)
        for kid in self.kids:
            kid.trim(max(0, d1 - self.lookback))

    def _carry(self, slices: list[F64], start: int, d1: int) -> None:
        """Fold the samples that leave the buffer into the running state."""
        lo = _offline.bounds(self.node.interval)[0]  # type: ignore[union-attr]
        upto = d1 - lo - start + 1  # prepended state + samples of times [start, d1 - lo)
        if upto <= 1:
            return
        if isinstance(self.node, syntax.Historically):
            self.state = float(slices[0][:upto].min())
        else:  # since: the scan r = max(q, min(p, r_prev)), index 0 holding the old state
            p, q = slices[0][:upto].reshape(1, -1), slices[1][:upto].reshape(1, -1)
            self.state = float(windows.clamp_scan_prefix(q, p)[0, -1])


class OnlineMonitor:
    """Monitor a past-time or bounded-future formula sample by sample (rtamt's online contract).

    Args:
        formula: a formula with intervals in samples and a finite ``horizon``, or
            ``G(body)`` (an outer unbounded ``always``) with a finite-horizon body.
        block: evaluate this many buffered samples at a time (see the module docstring).

    Attributes:
        horizon: the delay in samples (the body's horizon for ``G(body)``).
        running_min: whether the formula is ``G(body)``: the values are then the running
            minimum of the body's values, ``min(rho(body, 0..t - horizon))``: the robustness
            of the rule over the part of the trace whose body values are determined. It never
            increases, bounds the rule's robustness from above (a negative value is a
            definite violation), and the last value returned (by ``finish``) is the rule's
            robustness on the whole trace.

    >>> from harness.stl import parse
    >>> m = OnlineMonitor(parse("F[0:1] x > 2"))
    >>> [m.update({"x": v}) for v in (1.0, 3.0, 0.0)], m.finish()
    ([None, 1.0, 1.0], [-2.0])
    """

    def __init__(self, formula: Formula, *, block: int = 1) -> None:
        formula._check_unit()
        core = formula.core
        self.running_min = (
            isinstance(core, syntax.Always)
            and (core.interval is None or (core.interval.lo == 0 and not core.interval.bounded))
            and math.isfinite(_desugar.future_reach(core.arg))
        )
        body = core.arg if isinstance(core, syntax.Always) and self.running_min else core
        reach = _desugar.future_reach(body)
        if math.isinf(reach):
            raise SpecError(
                "this formula cannot be monitored online: an unbounded future operator "
                "(always/eventually/until without an upper bound) below the outermost "
                "'always' is not determined until the trace ends. Monitor a bounded version "
                "(an outer 'G(body)' is fine: the running minimum of its body is reported)",
                text=formula.text,
                source=formula.source,
            )
        if block < 1:
            raise ValueError(f"block must be >= 1, got {block}")
        self.formula = formula
        self._body = body
        self.horizon = int(reach)
        self.block = block
        self._names = sorted(formula.signals)
        self.reset()

    def reset(self) -> None:
        """Forget every sample: the next update is sample 0."""
        self._root = _Stream(self._body)
        self._low = math.inf  # the running minimum so far (running_min mode)
        self._pending: dict[str, list[float]] = {name: [] for name in self._names}
        self._n_pending = 0
        self._n = 0  # samples evaluated
        self._seen = 0  # samples received
        self._emitted = 0  # values moved to the queue
        self._queue: deque[float] = deque()
        self._finished = False
        # block=1: "fresh" until the first sample picks the engine: "steps" (incremental, on
        # update) or "blocks" (vectorised, when update_block comes first); block>1: "blocks"
        self._engine = "fresh" if self.block == 1 else "blocks"
        self._prog: _incremental.Program | None = None
        self._slots: tuple[tuple[int, str], ...] = tuple(enumerate(self._names))

    def _check_open(self) -> None:
        if self._finished:
            raise TraceError("the monitor has finished this trace; call reset() to start anew")

    def update(self, sample: Mapping[str, float]) -> float | None:
        """Add the next sample; return a newly determined robustness value or ``None``.

        With ``block=1`` this is the robustness at ``t - horizon`` for sample ``t``.
        """
        prog = self._prog
        if prog is None:
            return self._update_blocks(sample)
        cur = prog.cur
        t = self._seen
        inf = math.inf
        try:
            for i, name in self._slots:
                value = float(sample[name])
                if not -inf < value < inf:
                    raise ValueError
                cur[i] = value
        except (KeyError, TypeError, ValueError):
            self._bad_sample(sample, t)
        self._seen = t + 1
        try:
            return prog.step()
        except ArithmeticError as err:  # a predicate's expression is not finite
            self._term_failure(t, err)

    def _bad_sample(self, sample: Mapping[str, float], t: int) -> NoReturn:
        for name in self._names:
            if name not in sample:
                present = ", ".join(sorted(map(str, sample))) or "none"
                raise MissingSignalError(
                    f"sample {t} lacks signal {name!r} which the formula needs; "
                    f"signals present: {present}"
                )
            try:
                value = float(sample[name])
            except (TypeError, ValueError) as err:
                raise TraceError(
                    f"signal {name!r} at sample {t} is not a number: {sample[name]!r}"
                ) from err
            if not math.isfinite(value):
                raise NonFiniteSignalError(
                    f"signal {name!r} holds {value!r} at sample {t}; every sample must be finite"
                )
        raise TraceError(f"sample {t} could not be read")  # pragma: no cover

    def _term_failure(self, t: int, err: ArithmeticError) -> NoReturn:
        """Close the monitor (its state is half-updated) and say which expression failed."""
        prog = self._prog
        assert prog is not None
        self._prog = None
        self._finished = True
        env = {
            name: np.array([[value]], dtype=np.float64)
            for name, value in zip(self._names, prog.cur, strict=True)
        }
        ctx = _offline.Context(env=env, shape=(1, 1), offset=t)
        todo = [self.formula.core]
        while todo:
            node = todo.pop()
            if isinstance(node, syntax.Compare):
                _offline.combine(node, (), ctx)  # raises NonFiniteSignalError with the place
            todo.extend(_offline.children(node))
        raise NonFiniteSignalError(
            f"an expression of the formula is not finite at sample {t}"
        ) from err  # pragma: no cover

    def _update_blocks(self, sample: Mapping[str, float]) -> float | None:
        self._check_open()
        if self._engine == "fresh":  # the first sample came by update: the incremental engine
            self._engine = "steps"
            self._prog = _incremental.compile_program(
                self._body, self._names, running_min=self.running_min
            )
            return self.update(sample)
        t = self._seen
        inf = math.inf
        values: list[float] = []
        try:  # the same reading, and on failure the same diagnosis, as the step engine's
            for name in self._names:
                value = float(sample[name])
                if not -inf < value < inf:
                    raise ValueError
                values.append(value)
        except (KeyError, TypeError, ValueError):
            self._bad_sample(sample, t)
        for name, value in zip(self._names, values, strict=True):
            self._pending[name].append(value)
        self._seen += 1
        self._n_pending += 1
        if self._n_pending >= self.block:
            self._process(final=False)
        if self._queue and (self.block > 1 or t >= self.horizon):
            return self._queue.popleft()
        return None

    def update_block(self, signals: Mapping[str, object]) -> F64:
        """Add a block of samples (arrays of one length); return every value now determined.

        With ``block=1`` and nothing queued, that is exactly what ``update`` would have returned
        for those samples one by one, without the ``None``: the robustness at ``t - horizon``
        for each sample ``t`` of the block with ``t >= horizon``.
        """
        self._check_open()
        env, n = _offline.prepare_signals(signals, self._names, None)
        if self._engine == "fresh":
            self._engine = "blocks"
        prog = self._prog
        if prog is not None:  # the incremental engine is running: step through the block
            columns = [env[name].tolist() for name in self._names]
            cur, step = prog.cur, prog.step
            got: list[float] = []
            for row in zip(*columns, strict=True):
                cur[:] = row
                t = self._seen
                self._seen = t + 1
                try:
                    value = step()
                except ArithmeticError as err:
                    self._term_failure(t, err)
                if value is not None:
                    got.append(value)
            return np.array(got, dtype=np.float64)
        for name in self._names:
            self._pending[name].extend(env[name].tolist())
        self._seen += n
        self._n_pending += n
        self._process(final=False)
        out = np.array(self._queue, dtype=np.float64)
        self._queue.clear()
        return out

    def finish(self) -> list[float]:
        """End the trace: the values not yet returned, with windows truncated at its end."""
        self._check_open()
        self._finished = True
        prog = self._prog
        if prog is not None:
            self._prog = None
            return prog.flush()
        if self._engine == "fresh":
            return []
        self._process(final=True)
        out = list(self._queue)
        self._queue.clear()
        return out

    def _process(self, final: bool) -> None:
        count = self._n_pending
        env = {
            name: np.asarray(values, dtype=np.float64).reshape(1, count)
            for name, values in self._pending.items()
        }
        for values in self._pending.values():
            values.clear()
        self._n_pending = 0
        n = self._n + count
        ctx = _offline.Context(env=env, shape=(1, count), offset=self._n)
        self._n = n
        if n == 0:
            return
        root = self._root
        root.advance(ctx, n, final)
        upto = min(root.done, n)
        if upto > self._emitted:
            new = root.get(self._emitted, upto, upto - self._emitted)
            if self.running_min:
                new = np.minimum.accumulate(np.concatenate([[self._low], new]))[1:]
                self._low = float(new[-1])
            self._queue.extend(new.tolist())
            self._emitted = upto
            root.trim(upto)
