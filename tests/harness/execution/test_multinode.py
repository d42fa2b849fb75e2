"""``rover-harness run --address`` on a real two-node Ray cluster whose second node is killed.

Two ``ray start`` processes (a head and a second node, each its own raylet with its own CPU),
started as a cluster operator would; the campaign is submitted with ``--address``; the second
node is killed (its whole process group) once rollouts have been archived. The verdict must be
the one a local in-process run of the same campaign signs: same traces, same outcome.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from harness.verdict import generate_keypair
from tests.harness.cli.forgery import outcome_status
from tests.harness.execution.conftest import write_campaign

pytestmark = [pytest.mark.ray, pytest.mark.pybullet, pytest.mark.slow]

ROOT = Path(__file__).resolve().parents[3]
RAY = str(Path(sys.executable).with_name("ray"))
SECOND_IP = "127.0.0.2"


def _kill_node_processes_in(temp: Path) -> None:
    """Kill what is left of the cluster: every process whose command line names its temp dir."""
    for proc_dir in Path("/proc").iterdir():
        if not proc_dir.name.isdigit():
            continue
        try:
            cmdline = (proc_dir / "cmdline").read_bytes()
        except OSError:
            continue
        if str(temp).encode() in cmdline:
            with contextlib.suppress(OSError):
                os.kill(int(proc_dir.name), signal.SIGKILL)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _env() -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k != "RAY_ADDRESS"}
    env["PYTHONPATH"] = str(ROOT)  # workers import the test policies from the checkout
    env["RAY_USAGE_STATS_ENABLED"] = "0"
    return env


def _start(args: list[str], log: Path) -> subprocess.Popen[bytes]:
    with log.open("wb") as fh:
        return subprocess.Popen(
            [RAY, "start", "--block", "--disable-usage-stats", *args],
            stdout=fh,
            stderr=subprocess.STDOUT,
            env=_env(),
            cwd=ROOT,
            start_new_session=True,  # its own process group: raylet, workers and all
        )


def _kill(proc: subprocess.Popen[bytes], node_ip: str | None = None) -> None:
    """SIGKILL ``ray start`` and its process group, and every process started for ``node_ip``.

    Ray puts some of a node's processes (the raylet among them) in sessions of their own, so
    the process group alone does not take a node down; their command lines name the node's IP.
    """
    if node_ip is not None:
        for proc_dir in Path("/proc").iterdir():
            if not proc_dir.name.isdigit():
                continue
            try:
                cmdline = (proc_dir / "cmdline").read_bytes().replace(b"\0", b" ")
            except OSError:
                continue
            if f"={node_ip}".encode() in cmdline or f"{node_ip}:".encode() in cmdline:
                with contextlib.suppress(OSError):
                    os.kill(int(proc_dir.name), signal.SIGKILL)
    if proc.poll() is None:
        with contextlib.suppress(OSError):
            os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)


def _nodes_alive(address: str, want: int, deadline_s: float = 90.0) -> None:
    code = (
        "import ray, sys\n"
        f"ray.init(address={address!r}, logging_level='ERROR')\n"
        "print(sum(1 for n in ray.nodes() if n['Alive']))\n"
    )
    end = time.monotonic() + deadline_s
    while time.monotonic() < end:
        out = subprocess.run(
            [sys.executable, "-c", code], capture_output=True, text=True, env=_env(), timeout=60
        )
        if out.returncode == 0 and out.stdout.strip().endswith(str(want)):
            return
        time.sleep(1.0)
    raise AssertionError(f"the cluster at {address} never had {want} live nodes")


@pytest.fixture
def cluster(tmp_path: Path) -> Iterator[tuple[str, subprocess.Popen[bytes]]]:
    # two loopback addresses: Ray tells nodes apart by IP, so two raylets on one IP confuse
    # actor creation (the second node's actors crash in core_worker.cc); Linux routes 127/8
    port = _free_port()
    address = f"127.0.0.1:{port}"
    temp = Path("/tmp") / f"rv{os.getpid()}{port}"  # short: Ray's socket paths are limited
    head = _start(
        ["--head", f"--port={port}", "--num-cpus=1", "--include-dashboard=false",
         f"--temp-dir={temp}", "--node-ip-address=127.0.0.1"],
        tmp_path / "head.log",
    )  # fmt: skip
    second = None
    try:
        _nodes_alive(address, 1)
        second = _start(
            [f"--address={address}", "--num-cpus=1", f"--node-ip-address={SECOND_IP}"],
            tmp_path / "node2.log",
        )
        _nodes_alive(address, 2)
        yield address, second
    finally:
        if second is not None:
            _kill(second, SECOND_IP)
        _kill(head)
        _kill_node_processes_in(temp)
        shutil.rmtree(temp, ignore_errors=True)


def _manifest(run_dir: Path) -> list[tuple[int, str]]:
    return [
        (e["index"], e["sha256"])
        for e in json.loads((run_dir / "manifest.json").read_text())["traces"]
    ]


def test_a_campaign_on_a_cluster_that_loses_a_node_signs_the_local_verdict(
    tmp_path: Path, cluster: tuple[str, subprocess.Popen[bytes]]
) -> None:
    address, second = cluster
    campaign = write_campaign(
        tmp_path, policy="slow_turn_left", rollouts=16, max_steps=200, batch=1, timeout_s=120
    )
    key = generate_keypair(tmp_path / "keys").private_path
    base = [sys.executable, "-P", "-m", "harness", "run", str(campaign)]
    base += ["--key", str(key), "--quiet"]

    local = subprocess.run(
        [*base, "--executor", "inprocess", "--out", str(tmp_path / "local")],
        capture_output=True, text=True, env=_env(), cwd=tmp_path, timeout=300,
    )  # fmt: skip
    assert local.returncode == outcome_status(tmp_path / "local"), local.stderr

    out = tmp_path / "cluster"
    driver = subprocess.Popen(
        [*base, "--address", address, "--workers", "2", "--out", str(out)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=_env(), cwd=tmp_path,
    )  # fmt: skip
    journal, run_log = out / "journal.jsonl", out / "run.log"
    end = time.monotonic() + 180
    while time.monotonic() < end and driver.poll() is None:
        both_up = run_log.is_file() and "worker 1 ready" in run_log.read_text()
        if both_up and journal.is_file() and journal.read_text().count("\n") >= 1:
            break
        time.sleep(0.05)
    assert driver.poll() is None, "the campaign ended before the node could be killed"
    _kill(second, SECOND_IP)  # mid-run: rollouts archived, others running on both nodes
    _stdout, stderr = driver.communicate(timeout=300)
    assert driver.returncode == local.returncode, stderr.decode()
    assert _manifest(out) == _manifest(tmp_path / "local")
    assert (
        json.loads((out / "status.json").read_text())["outcome"]
        == json.loads((tmp_path / "local" / "status.json").read_text())["outcome"]
    )
    log = (out / "run.log").read_text()
    assert f"joined the Ray cluster at {address}" in log
    assert "retry" in log or "died" in log or "lost" in log, log  # the node's unit ran again
