"""A large run's report is written by a child process; the driver logs its answer."""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import pytest

from harness.verdict import generate_keypair

pytestmark = pytest.mark.pybullet


@pytest.mark.parametrize("in_the_way", [False, True])
def test_the_child_writes_the_report_or_says_why_not(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, in_the_way: bool
) -> None:
    from harness.campaign import load_campaign
    from harness.certification import _report_apart, run_campaign
    from harness.execution import InProcessExecutor
    from tests.harness.execution.conftest import write_campaign

    monkeypatch.setattr(_report_apart, "APART_FROM", 1)  # two rollouts count as large here
    key = generate_keypair(tmp_path / "keys").private_path
    out = tmp_path / "run"
    if in_the_way:
        (out / "report.html").mkdir(parents=True)
    campaign = load_campaign(write_campaign(tmp_path, rollouts=2))
    result = run_campaign(campaign, executor=InProcessExecutor(), out_dir=out, key=key)
    assert result.completed == 2
    log = (out / "run.log").read_text().splitlines()
    if in_the_way:
        assert "report.html not written" in log[-1]
        assert "not a regular file" in log[-1]
    else:
        assert log[-1].endswith("wrote report.html")
        assert "verified" in (out / "report.html").read_text()


class _Folder:
    """What a ReportJob uses of a RunDir: its path and its log."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.lines: list[str] = []

    def log(self, line: str) -> None:
        self.lines.append(line)


def test_a_child_never_told_to_go_is_ended_without_writing(tmp_path: Path) -> None:
    import gc

    from harness.certification._report_apart import ReportJob

    job = ReportJob.start(_Folder(tmp_path), None, planned=10_000)  # type: ignore[arg-type]
    proc = job._proc
    assert proc is not None
    assert proc.poll() is None  # waiting for the verdict, summarising what appears
    del job  # the run stopped before its verdict (an error): its input closes
    gc.collect()
    assert proc.wait(timeout=60) != 0  # killed: nothing to finish
    assert not (tmp_path / "report.html").exists()


def test_a_child_told_to_go_on_a_folder_without_a_verdict_says_why(tmp_path: Path) -> None:
    from harness.certification._report_apart import ReportJob

    folder = _Folder(tmp_path)
    ReportJob.start(folder, None, planned=10_000).finish()  # type: ignore[arg-type]
    assert folder.lines == [
        f"report.html not written: {tmp_path / 'verdict.json'}: missing; is {tmp_path} a "
        "finished run directory? (rebuild it with: rover-harness report)"
    ]


def test_the_waiting_child_yields_the_cpu_to_the_rollouts(tmp_path: Path) -> None:
    import time

    from harness.certification._report_apart import NICE, ReportJob

    job = ReportJob.start(_Folder(tmp_path), None, planned=10_000)  # type: ignore[arg-type]
    assert job._proc is not None
    pid, ours = job._proc.pid, os.getpriority(os.PRIO_PROCESS, 0)

    def yielded() -> bool:  # below Ray's workers (niceness 15): idle class, else niceness 19
        if hasattr(os, "SCHED_IDLE") and os.sched_getscheduler(pid) == os.SCHED_IDLE:
            return True
        return os.getpriority(os.PRIO_PROCESS, pid) == max(ours, NICE)

    deadline = time.monotonic() + 60
    while not yielded() and time.monotonic() < deadline:
        time.sleep(0.05)
    assert yielded()


def _may_return() -> bool:
    from harness.certification._report_apart import _may_return

    return hasattr(os, "SCHED_IDLE") and _may_return(os.getpriority(os.PRIO_PROCESS, 0))


@pytest.mark.skipif(not _may_return(), reason="no privilege to take the CPU back")
def test_the_child_takes_the_cpu_back_once_every_planned_trace_is_in(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import time

    from harness.campaign import load_campaign
    from harness.certification import _report_apart, run_campaign
    from harness.certification._report_apart import ReportJob
    from harness.execution import InProcessExecutor
    from tests.harness.execution.conftest import write_campaign

    monkeypatch.setattr(_report_apart, "APART_FROM", 1)  # two rollouts count as large here
    out = tmp_path / "run"
    campaign = load_campaign(write_campaign(tmp_path, rollouts=2))
    run_campaign(campaign, executor=InProcessExecutor(), out_dir=out, key=None)
    folder = _Folder(out)
    job = ReportJob.start(folder, None, planned=2)  # type: ignore[arg-type]
    assert job._proc is not None
    pid, deadline = job._proc.pid, time.monotonic() + 120
    while os.sched_getscheduler(pid) != os.SCHED_OTHER and time.monotonic() < deadline:
        time.sleep(0.05)  # idle class first, back once it has summarised both traces
    assert os.sched_getscheduler(pid) == os.SCHED_OTHER
    assert os.getpriority(os.PRIO_PROCESS, pid) == os.getpriority(os.PRIO_PROCESS, 0)
    job.finish()
    assert folder.lines == ["wrote report.html"]


_WAIT_AND_TAKE = """
import os
from harness.certification._report_apart import _take_cpu, _yield_cpu
base = _yield_cpu()
idle = os.sched_getscheduler(0) == os.SCHED_IDLE
_take_cpu(base)
print(idle, os.getpriority(os.PRIO_PROCESS, 0))
"""


@pytest.mark.skipif(
    not _may_return() or shutil.which("setpriv") is None, reason="needs root and setpriv"
)
def test_a_child_that_may_not_take_the_cpu_back_waits_at_niceness_19_not_idle() -> None:
    """Without CAP_SYS_NICE (RLIMIT_NICE 0) the idle class could never be left: niceness 19."""
    import subprocess
    import sys

    from harness.certification._report_apart import NICE

    drop = ["setpriv", "--bounding-set=-sys_nice", "--inh-caps=-sys_nice"]
    done = subprocess.run(
        [*drop, sys.executable, "-c", _WAIT_AND_TAKE],
        capture_output=True, text=True, timeout=120, check=True,
    )  # fmt: skip
    base = os.getpriority(os.PRIO_PROCESS, 0)
    assert done.stdout.split() == ["False", str(max(base, NICE))], done.stderr
    done = subprocess.run(
        [sys.executable, "-c", _WAIT_AND_TAKE],
        capture_output=True, text=True, timeout=120, check=True,
    )  # fmt: skip
    assert done.stdout.split() == ["True", str(base)], done.stderr
