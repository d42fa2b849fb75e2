"""After a driver that started Ray is SIGKILLed, the next start kills what Ray left behind."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from harness.execution._ray_cleanup import _start_time, cleanup_stale_ray, state_dir

pytestmark = pytest.mark.ray

DRIVER = """
import time
from harness.execution import RayExecutor
import ray
executor = RayExecutor(workers=1)
executor._connect(ray, print)
print("up", flush=True)
time.sleep(300)
"""


def test_the_processes_a_killed_drivers_ray_left_are_killed_by_the_next_start(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("XDG_STATE_HOME", str(tmp_path / "state"))
    env = {**os.environ, "XDG_STATE_HOME": str(tmp_path / "state")}
    with subprocess.Popen(
        [sys.executable, "-c", DRIVER], stdout=subprocess.PIPE, env=env, cwd=Path.cwd()
    ) as driver:
        assert driver.stdout is not None
        while (line := driver.stdout.readline()) not in (b"up\n", b""):
            pass
        assert line == b"up\n"
        record = state_dir() / f"{driver.pid}.json"
        assert cleanup_stale_ray() == []  # its driver is alive: nothing is touched
        processes = json.loads(record.read_text())["processes"]
        driver.send_signal(signal.SIGKILL)
        driver.wait(timeout=10)
    time.sleep(2)
    left = [pid for pid, started in processes if _start_time(pid) == started]
    assert left, "Ray left nothing behind this time: the fault did not reproduce"

    import ray

    from harness.execution import RayExecutor

    lines: list[str] = []
    executor = RayExecutor(workers=1)
    assert executor._connect(ray, lines.append)  # the next run's local start
    try:
        assert not record.exists()
        assert any(line.startswith(f"killed {len(left)} processes a killed run") for line in lines)
        time.sleep(0.5)
        assert [pid for pid in left if _start_time(pid) is not None] == []
    finally:
        ray.shutdown()
        assert executor.embedded is not None
        executor.embedded.forget()


def test_the_manual_cleanup_command_runs() -> None:
    done = subprocess.run(
        [sys.executable, "-m", "harness.execution._ray_cleanup"],
        capture_output=True,
        text=True,
        check=True,
    )
    assert done.stdout.strip() in ("nothing to clean up",) or done.stdout.startswith("killed ")
