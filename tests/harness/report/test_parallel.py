"""The report's two halves: one in a forked child where that is safe, the same result anyway."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap

import pytest

from harness.report._parallel import ENV, both


def _run(code: str, **env: str) -> str:
    """Run ``code`` in a fresh single-threaded interpreter; returns its stdout."""
    done = subprocess.run(
        [sys.executable, "-c", textwrap.dedent(code)],
        capture_output=True,
        text=True,
        check=True,
        env={**os.environ, **env},
        timeout=120,
    )
    return done.stdout.strip()


PIDS = """
    import os
    from harness.report._parallel import both
    here, there = both(os.getpid, os.getpid)
    print("forked" if here != there else "serial", here == os.getpid())
"""


@pytest.mark.skipif(not hasattr(os, "fork") or len(os.sched_getaffinity(0)) < 2, reason="1 core")
def test_the_second_half_runs_in_a_forked_child_when_it_can() -> None:
    assert _run(PIDS) == "forked True"


def test_no_fork_when_turned_off_or_with_a_second_thread() -> None:
    assert _run(PIDS, **{ENV: "0"}) == "serial True"
    threaded = (  # a second thread alive until the end, however slow the imports are
        "import threading\n"
        "hold = threading.Event()\n"
        "threading.Thread(target=hold.wait, daemon=True).start()\n"
    )
    assert _run(threaded + textwrap.dedent(PIDS)) == "serial True"


def test_a_failing_child_half_raises_its_own_error_here() -> None:
    code = """
        from harness.report._parallel import both
        calls = []
        def there():
            calls.append(1)
            raise ValueError("trace rollout-00003: bad sample")
        try:
            both(lambda: 1, there)
        except ValueError as err:
            print(len(calls), err)
    """
    # the child tried once and died quietly; the parent ran it again and raised its error
    assert _run(code) == "1 trace rollout-00003: bad sample"


def test_results_come_back_whole_and_in_order() -> None:
    big = list(range(200_000))  # more than a pipe's buffer
    assert both(lambda: "a", lambda: big) == ("a", big)


def test_a_child_that_hangs_is_killed_and_its_half_done_here() -> None:
    code = """
        import os, time
        from harness.report import _parallel
        _parallel.PATIENCE_S = 1.0
        parent = os.getpid()
        def there():
            if os.getpid() != parent:
                time.sleep(600)  # a child stuck on a lock it inherited
            return "done here"
        t0 = time.monotonic()
        print(_parallel.both(lambda: 1, there), round(time.monotonic() - t0) < 30)
    """
    assert _run(code) == "(1, 'done here') True"
