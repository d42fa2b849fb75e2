"""After a driver that started Ray is SIGKILLed, the next start kills what Ray left behind."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from harness.execution._ray_cleanup import _start_time, cleanup_stale_ray, state_dir
from tests.harness.execution.conftest import wait_until

pytestmark = pytest.mark.ray

DRIVER = """
import time
import ray
from harness.execution._ray_start import RayConnection
RayConnection(None, 1, ()).open(ray, print)
print("up", flush=True)
time.sleep(300)
"""


def _names(processes: list[list[int]]) -> dict[int, str]:
    """The executable names of those recorded processes that are still alive."""
    alive = {}
    for pid, started in processes:
        try:
            argv = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
        except OSError:
            continue  # gone
        if _start_time(pid) == started:
            alive[pid] = Path(argv[0].decode(errors="replace")).name
    return alive


def test_the_processes_a_killed_drivers_ray_left_are_killed_by_the_next_start(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import ray

    from harness.execution._ray_start import RayConnection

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
        driver.wait(timeout=60)
    # the GCS and the raylet die with their driver; the agents Ray started are left
    wait_until(
        lambda: not {"gcs_server", "raylet"} & set(_names(processes).values()),
        "the killed driver's GCS and raylet exit",
    )
    left = [pid for pid, started in processes if _start_time(pid) == started]
    assert left, "Ray left nothing behind this time: the fault did not reproduce"

    lines: list[str] = []
    connection = RayConnection(None, 1, ())
    assert connection.open(ray, lines.append)  # the next run's local start
    try:
        assert not record.exists()
        assert any(line.startswith(f"killed {len(left)} processes a killed run") for line in lines)
        wait_until(
            lambda: all(_start_time(pid) is None for pid in left), "the leftovers are killed"
        )
    finally:
        connection.close(ray)


def test_the_manual_cleanup_command_runs() -> None:
    done = subprocess.run(
        [sys.executable, "-m", "harness.execution._ray_cleanup"],
        capture_output=True,
        text=True,
        check=True,
    )
    assert done.stdout.strip() in ("nothing to clean up",) or done.stdout.startswith("killed ")
