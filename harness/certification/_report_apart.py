"""The end of a campaign: ``report.html``, drawn by a child process started with the rollouts.

The report holds every rollout's decimated path and violation samples while it draws (about 110
MB more at 1,000 rollouts, linear in the rollouts); written by the driver, that was the
driver's peak memory. And before it draws a figure, the report imports jinja2, pyarrow, the
verdict's checks and scipy.special, and compiles its templates (CPU a new process pays). So for
a run of :data:`APART_FROM` planned rollouts or more, :meth:`ReportJob.start` starts a child
process when the rollouts start; at the lowest priority (:func:`_yield_cpu`: the rollouts come
first) it does those imports, summarises each trace as it is archived and, between traces,
draws the figures of one rollout the page would show so far (``harness.report._follow``); once
every planned trace is in, it takes back the run's priority and draws the rest while the driver
signs, then waits. :meth:`ReportJob.finish` (after the verdict is signed) tells it to go: it
reads the archive the driver signed, as ``rover-harness report`` does, and the driver logs what
it answered. A smaller run's report is written in the driver (no process to start). A failure
is logged, never fatal: the verdict is signed, and ``rover-harness report`` can try again. A
run that stops before its verdict ends the child (an error: the job is dropped; a kill: the
child's input closes and it leaves), and nothing is written.
"""

from __future__ import annotations

import contextlib
import os
import select
import subprocess
import sys
import weakref
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from harness.execution import RunDir
    from harness.report import Summaries

__all__ = ["APART_FROM", "ReportJob", "child"]

#: Planned rollouts from which the report is drawn by a child process started with them.
APART_FROM = 50

#: What the driver writes to the waiting child once the verdict is signed.
GO = "go"

#: How often the waiting child looks for new trace files (seconds).
POLL_S = 0.05

#: The child's niceness until the last trace is in, where it does not wait in the idle
#: scheduling class (:func:`_yield_cpu`). Ray starts its workers at niceness 15
#: (``RAY_worker_niceness``), so anything less nice takes the CPU from them.
NICE = 19

_CHILD = "from harness.certification._report_apart import child; child()"
_RETRY = "(rebuild it with: rover-harness report)"


def _warm() -> None:
    """Import and compile what drawing the report needs (``harness.report.warm_up``)."""
    try:
        from harness.report import warm_up

        warm_up()
    except Exception:  # only a head start: write_report says what is wrong
        pass


def _may_return(base: int) -> bool:
    """Whether this process may lower its niceness back to ``base`` (root with
    ``CAP_SYS_NICE``, or an ``RLIMIT_NICE`` that allows it): the same test Linux makes to
    leave ``SCHED_IDLE``. Tried one step above ``base`` and back."""
    try:
        os.setpriority(os.PRIO_PROCESS, 0, base + 1)
    except OSError:
        return False
    try:
        os.setpriority(os.PRIO_PROCESS, 0, base)
    except OSError:
        return False  # left one step nicer: _yield_cpu goes further anyway
    return True


def _yield_cpu() -> int | None:
    """Run only where the rollouts leave a core idle, while they run: Linux's ``SCHED_IDLE``
    class where this process may leave it again once they are over, else niceness
    :data:`NICE` (a niceness alone still takes a share of a core from Ray's workers, which
    run at 15; the idle class, which cannot be left without privilege, could starve the page
    on a machine busy with other work). Returns the niceness to go back to, ``None`` where
    there is none to change."""
    if not hasattr(os, "getpriority"):
        return None
    base = os.getpriority(os.PRIO_PROCESS, 0)
    if hasattr(os, "SCHED_IDLE") and _may_return(base):
        try:
            os.sched_setscheduler(0, os.SCHED_IDLE, os.sched_param(0))
            return base
        except OSError:
            pass
    os.setpriority(os.PRIO_PROCESS, 0, max(base, NICE))
    return base


def _take_cpu(base: int | None) -> None:
    """Back to the run's priority once the rollouts are over, where allowed (leaving
    ``SCHED_IDLE`` or lowering a niceness needs privilege, or an ``RLIMIT_NICE`` that allows
    it: otherwise the rest is drawn at the lower priority, on the cores the rollouts left)."""
    if base is None:
        return
    with contextlib.suppress(AttributeError, OSError):
        if os.sched_getscheduler(0) == os.SCHED_IDLE:
            os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    with contextlib.suppress(OSError):
        os.setpriority(os.PRIO_PROCESS, 0, base)


def _follow(run_dir: Path, planned: int, base: int | None) -> Summaries | None:
    """Summarise the run's traces as they are archived, and draw the figures of the rollouts
    the page would show so far, until the driver writes a line. Once every planned trace is
    summarised the rollouts are over: back to the run's priority (``base``) to draw the rest
    while the driver signs."""
    try:
        from harness.report import Summaries
    except ImportError:
        return None
    summaries = Summaries.for_plan(run_dir, planned)
    busy = taken = False
    try:
        while not select.select([sys.stdin], [], [], 0.0 if busy else POLL_S)[0]:
            summaries.poll()
            if not taken and len(summaries) >= planned:
                _take_cpu(base)  # the workers are done: the figures left are the tail
                taken = True
            busy = summaries.draw_next(planned)
            summaries.draw_early(planned)
    except Exception:  # only a head start: the report reads what was not summarised
        pass
    return summaries


def child() -> None:
    """The child's main: ``python -c _CHILD RUN_DIR KEY PLANNED``; prints one line for the
    log."""
    from harness.errors import HarnessError

    run_dir, key = Path(sys.argv[1]), Path(sys.argv[2]) if sys.argv[2] else None
    base = _yield_cpu()
    _warm()
    summaries = _follow(run_dir, int(sys.argv[3]), base) if os.name == "posix" else None
    if sys.stdin.readline().strip() != GO:
        return  # the run ended without a verdict
    _take_cpu(base)
    from harness.report import write_report

    try:
        path = write_report(run_dir, key=key, summaries=summaries)
    except (HarnessError, ImportError, OSError) as err:
        print(f"report.html not written: {err} {_RETRY}")
    else:
        print(f"wrote {path.name}")
    sys.stdout.flush()
    os._exit(0)  # the page is written: skip the interpreter's teardown


def _end(proc: subprocess.Popen[str]) -> None:
    """End a child that was never told to go (the run stopped before its verdict)."""
    if proc.returncode is None:
        proc.kill()
        proc.communicate()


class ReportJob:
    """The report of one run: a child started with the rollouts, or the driver at the end."""

    def __init__(self, run: RunDir, key: Path | None, proc: subprocess.Popen[str] | None):
        self._run, self._key, self._proc = run, key, proc
        self._start_error: str | None = None
        if proc is not None:
            weakref.finalize(self, _end, proc)

    @classmethod
    def start(cls, run: RunDir, key: Path | None, planned: int) -> ReportJob:
        """Start the child for a run of ``planned`` rollouts (from :data:`APART_FROM` on)."""
        if planned < APART_FROM:
            return cls(run, key, None)
        argv = [sys.executable, "-c", _CHILD, str(run.path), "" if key is None else str(key)]
        argv.append(str(planned))
        try:
            proc = subprocess.Popen(
                argv,
                stdin=subprocess.PIPE,
                stdout=subprocess.PIPE,
                stderr=subprocess.PIPE,
                text=True,
            )
        except OSError as err:
            job = cls(run, key, None)
            job._start_error = str(err)
            return job
        return cls(run, key, proc)

    def finish(self) -> None:
        """Write ``RUN_DIR/report.html`` now that the verdict is signed; log the outcome."""
        if self._start_error is not None:
            self._run.log(f"report.html not written: {self._start_error} {_RETRY}")
            return
        if self._proc is None:
            from harness.report import write_run_report

            write_run_report(self._run, self._key)
            return
        try:
            out, err = self._proc.communicate(f"{GO}\n", timeout=3600)
        except (OSError, subprocess.SubprocessError) as exc:
            self._proc.kill()
            self._proc.wait()
            self._run.log(f"report.html not written: {exc} {_RETRY}")
            return
        lines = out.strip().splitlines()
        if self._proc.returncode != 0 or not lines:
            reason = (err.strip().splitlines() or [f"exit status {self._proc.returncode}"])[-1]
            self._run.log(f"report.html not written: {reason} {_RETRY}")
            return
        self._run.log(lines[-1])
