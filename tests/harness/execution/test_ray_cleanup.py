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
print("up", ray.get_runtime_context().get_node_id(), flush=True)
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
        while not (line := driver.stdout.readline()).startswith(b"up ") and line:
            pass
        node = line.split()[1].decode()
        record = state_dir() / f"{driver.pid}.json"
        # a process of that node started after the record was written (a worker coming up)
        late = subprocess.Popen(
            [sys.executable, "-c", "import time; time.sleep(300)", f"--node-id={node}"]
        )
        assert cleanup_stale_ray() == []  # its driver is alive: nothing is touched
        processes = json.loads(record.read_text())["processes"]
        assert late.pid not in [pid for pid, _ in processes]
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
        said = [line for line in lines if " processes a killed run's Ray instance left" in line]
        assert len(said) == 1
        assert f"{late.pid}]" in said[0] or f"{late.pid}," in said[0]
        wait_until(
            lambda: all(_start_time(pid) is None for pid in left), "the leftovers are killed"
        )
        assert late.wait(timeout=60) == -signal.SIGKILL  # found by its node id
    finally:
        connection.close(ray)
        late.kill()
        late.wait()


def test_the_manual_cleanup_command_runs() -> None:
    done = subprocess.run(
        [sys.executable, "-m", "harness.execution._ray_cleanup"],
        capture_output=True,
        text=True,
        check=True,
    )
    assert done.stdout.strip() in ("nothing to clean up",) or done.stdout.startswith("killed ")
