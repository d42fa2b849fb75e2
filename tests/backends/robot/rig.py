"""A test rig for the real-robot backends: isolated middleware, robots to drive, a driver.

Nothing here is mocked: every robot speaks real DDS (its own domain id, localhost discovery)
or real Zenoh (peers on loopback, explicit tcp/127.0.0.1 endpoints, no scouting).

- :class:`SimProcess` runs ``rover-harness robot sim`` (PyBullet physics) in a subprocess.
- :class:`ScriptedRobot` is a robot in this process: a unicycle integrating the ``cmd_vel`` it
  receives, publishing odometry and a scan the test shapes (NaN, 460 samples, out-of-order
  stamps, silence), and recording every command with its arrival time.
"""

from __future__ import annotations

import json
import math
import os
import random
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np

from harness.verdict import Outcome, exit_status

REPO = Path(__file__).resolve().parents[3]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@contextmanager
def isolated_dds() -> Iterator[int]:
    """A random ROS domain id and localhost-only discovery, in os.environ (children inherit)."""
    saved = {k: os.environ.get(k) for k in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE")}
    domain = random.SystemRandom().randint(1, 101)
    os.environ["ROS_DOMAIN_ID"] = str(domain)
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    try:
        yield domain
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


class Wiring:
    """How the driver and the robot of one test reach each other."""

    def __init__(self, transport: str) -> None:
        self.transport = transport
        self.port = free_port()
        self.robot_mode = "peer"  # Zenoh: "router" to be the robot's zenoh-bridge-ros2dds

    def driver_params(self) -> dict[str, object]:
        """Scenario parameters for the env (the driver side)."""
        if self.transport == "ros2":
            return {"domain_id": int(os.environ["ROS_DOMAIN_ID"])}
        return {"mode": "peer", "connect": [f"tcp/127.0.0.1:{self.port}"], "multicast": False}

    def robot_params(self) -> dict[str, object]:
        if self.transport == "ros2":
            return {"domain_id": int(os.environ["ROS_DOMAIN_ID"])}
        listen = [f"tcp/127.0.0.1:{self.port}"]
        return {"mode": self.robot_mode, "listen": listen, "multicast": False}

    def sim_args(self) -> list[str]:
        if self.transport == "ros2":
            return ["--transport", "ros2", "--domain-id", os.environ["ROS_DOMAIN_ID"]]
        return ["--transport", "zenoh", "--listen", f"tcp/127.0.0.1:{self.port}", "--no-multicast"]

    def set_args(self) -> list[str]:
        """``--set`` options giving a campaign this wiring."""
        out: list[str] = []
        for k, v in self.driver_params().items():
            value = json.dumps(v) if isinstance(v, list | bool) else str(v)
            out += ["--set", f"scenario.params.{k}={value}"]
        return out


class SimProcess:
    """``rover-harness robot sim`` in a subprocess, logging every command it receives."""

    def __init__(self, wiring: Wiring, tmp: Path, *args: str, ns: str = "tb3") -> None:
        self.cmd_log = tmp / f"sim-{wiring.transport}-cmds.jsonl"
        self.stderr = (tmp / f"sim-{wiring.transport}.err").open("w+")
        cmd = [sys.executable, "-m", "harness", "robot", "sim", *wiring.sim_args()]
        cmd += ["--ns", ns, "--layout", "empty", "--cmd-log", str(self.cmd_log), *args]
        self.proc = subprocess.Popen(cmd, cwd=REPO, stderr=self.stderr, stdout=subprocess.DEVNULL)
        end = time.monotonic() + 60
        while "publishing odom" not in self.err():
            if self.proc.poll() is not None or time.monotonic() > end:
                self.stop()
                raise RuntimeError(f"robot sim did not start:\n{self.err()}")
            time.sleep(0.1)

    def err(self) -> str:
        self.stderr.flush()
        return Path(self.stderr.name).read_text()

    def log(self) -> list[dict[str, Any]]:
        if not self.cmd_log.exists():
            return []
        return [json.loads(line) for line in self.cmd_log.read_text().splitlines() if line]

    def commands(self) -> list[dict[str, Any]]:
        return [e for e in self.log() if "v" in e]

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self.stderr.close()


def wait_for(predicate: Any, timeout: float, what: str) -> None:
    end = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > end:
            raise AssertionError(f"timed out after {timeout} s waiting for {what}")
        time.sleep(0.01)


class ScriptedRobot:
    """A robot in this process on the real middleware, shaped by the test.

    Attributes the test may change at any time: ``ranges`` and ``angle_min`` (the scan),
    ``publishing`` (False: silence, the link is lost), ``still`` (False: reports a velocity
    whatever the command, like a robot being pushed), ``pose`` (teleport: the odometry jumps).
    """

    def __init__(
        self,
        wiring: Wiring,
        ns: str = "tb3",
        *,
        scan_samples: int = 360,
        odom_hz: float = 50.0,
        scan_hz: float = 10.0,
        stamped: bool = True,
        clock_rate: float | None = None,
    ) -> None:
        from backends.robot import Codec, Topic
        from backends.robot.sim import make_link

        self.Topic = Topic
        self.codec = Codec(stamped=stamped)
        self.ranges = np.full(scan_samples, 2.0)
        self.angle_min = 0.0  # of the scans published
        self.publishing = True
        self.still = True
        self.pose = [0.0, 0.0, 0.0]
        self.cmd = (0.0, 0.0)
        self.commands: list[tuple[float, float, float]] = []  # (arrival monotonic, v, w)
        self.lock = threading.Lock()
        self.clock_rate = clock_rate  # publish /clock at this many sim seconds per second
        publishes = (Topic.ODOM, Topic.SCAN) + ((Topic.CLOCK,) if clock_rate else ())
        self.link = make_link(wiring.transport, ns, publishes, wiring.robot_params(), stamped)
        self.link.open((Topic.CMD_VEL,), self._on_cmd)
        self._halt = threading.Event()
        self._odom_dt, self._scan_dt = 1.0 / odom_hz, 1.0 / scan_hz
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _on_cmd(self, topic: Any, data: bytes) -> None:
        v, w = self.codec.decode_cmd(data)
        with self.lock:
            self.cmd = (v, w)
            self.commands.append((time.monotonic(), v, w))

    def publish_odom(
        self, x: float, y: float, yaw: float, v: float, w: float, stamp: float
    ) -> None:
        self.link.send(self.Topic.ODOM, self.codec.encode_odom(x, y, yaw, v, w, stamp))

    def _run(self) -> None:
        last = next_scan = begun = time.monotonic()
        while not self._halt.wait(self._odom_dt):
            now = time.monotonic()
            if self.clock_rate:
                self.link.send(
                    self.Topic.CLOCK, self.codec.encode_clock((now - begun) * self.clock_rate)
                )
            with self.lock:
                v, w = self.cmd if self.still else (0.1, 0.0)
                x, y, yaw = self.pose
                x += v * math.cos(yaw) * (now - last)
                y += v * math.sin(yaw) * (now - last)
                yaw += w * (now - last)
                self.pose = [x, y, yaw]
            last = now
            if not self.publishing:
                continue
            self.publish_odom(x, y, yaw, v, w, time.time())
            if now >= next_scan:
                next_scan += self._scan_dt
                scan = self.codec.encode_scan(self.ranges, time.time(), angle_min=self.angle_min)
                self.link.send(self.Topic.SCAN, scan)

    def last_command(self) -> tuple[float, float] | None:
        with self.lock:
            return None if not self.commands else self.commands[-1][1:]

    def wait_command(self, cmd: tuple[float, float], since: float, timeout: float = 2.0) -> float:
        """Arrival time of the first command equal to ``cmd`` received after ``since``."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            with self.lock:
                for t, v, w in self.commands:
                    if t >= since and (v, w) == cmd:
                        return t
            time.sleep(0.005)
        raise AssertionError(f"the robot did not receive {cmd} within {timeout} s")

    def close(self) -> None:
        self._halt.set()
        self._thread.join(2.0)
        self.link.close()


def make_env(wiring: Wiring, ns: str = "tb3", **params: object) -> Any:
    from harness.registry import make_env as registry_make_env

    return registry_make_env(
        f"{wiring.transport}/turtlebot3-nav",
        {
            "namespace": ns,
            "reset": "none",
            "connect_timeout_s": 15.0,
            **wiring.driver_params(),
            **params,
        },
    )


def write_campaign(
    path: Path, transport: str, params: Mapping[str, object], rollouts: int, policy: str = "pre"
) -> Path:
    """A small campaign of the shipped policy against ``<transport>/turtlebot3-nav``."""
    import yaml

    doc = {
        "schema": 1,
        "name": f"robot_{transport}",
        "policy": {
            "kind": "sb3",
            "algo": "PPO",
            "path": str(REPO / "models" / f"turtlebot3_{policy}.zip"),
            "deterministic": True,
        },
        "scenario": {"backend": f"{transport}/turtlebot3-nav", "params": dict(params)},
        "sampling": {"rollouts": rollouts, "seed": 7, "strategy": "random"},
        "specs": {"file": str(REPO / "specs" / "turtlebot3.yaml")},
        "requirements": [{"rule": "dont_linger_near_obstacle", "min_satisfaction": 0.1}],
        "execution": {"workers": 1, "batch": 1, "retries": 0, "rollout_timeout_s": 120},
    }
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


# ---------------------------------------------------------------- end-to-end checks
def run_cli(
    campaign: Path, out: Path, key: Path, *extra: str, timeout: float = 240
) -> subprocess.CompletedProcess[str]:
    """``rover-harness run`` in a subprocess (in-process executor: the driver drives)."""
    cmd = [sys.executable, "-m", "harness", "run", str(campaign), "--executor", "inprocess"]
    cmd += ["--out", str(out), "--key", str(key), "--quiet", *extra]
    return subprocess.run(
        cmd, cwd=REPO, capture_output=True, text=True, timeout=timeout, check=False
    )


def status(out: Path) -> dict[str, Any]:
    return dict(json.loads((out / "status.json").read_text()))


def pybullet_units() -> dict[str, str]:
    from harness.registry import make_env as registry_make_env

    env = registry_make_env("pybullet/turtlebot3-nav", {"layout": "empty"})
    try:
        return dict(env.unwrapped.signal_units)  # type: ignore[attr-defined]
    finally:
        env.close()


def check_campaign_end_to_end(wiring: Wiring, tmp: Path, key: Path, *, bag_dir: bool) -> None:
    """The shipped pre policy, 3 rollouts of 25 steps, traces like PyBullet's, and each
    rollout's rosbag2 archived beside its trace: read back, verified, and caught when changed.

    ``bag_dir``: the env also keeps its bags there (else in a temporary folder it removes, so
    the archived bag can only have come with the rollout's result).
    """
    from harness.traces import read_parquet

    sim = SimProcess(wiring, tmp)
    try:
        params: dict[str, object] = {
            "namespace": "tb3",
            "reset": "none",
            "max_steps": 25,
            "stale_s": 1.0,  # the machine running the tests is shared: no false link losses
        }
        if bag_dir:
            params["bag_dir"] = str(tmp / "bags")
        link = wiring.driver_params()
        if wiring.transport == "zenoh":
            link["mode"] = "client"  # as the shipped campaign connects to a robot's bridge
        campaign = write_campaign(tmp / "c.yaml", wiring.transport, {**params, **link}, 3)
        proc = run_cli(campaign, tmp / "run", key)
    finally:
        sim.stop()
    run = tmp / "run"
    st = status(run)
    assert proc.returncode == exit_status(Outcome(st["outcome"])), proc.stderr
    assert st["completed"] == 3, st
    assert st["incomplete"] == []
    units = pybullet_units()
    traces = sorted((run / "traces").glob("*.parquet"))
    assert len(traces) == 3
    manifest = {e["trace_id"]: e for e in json.loads((run / "manifest.json").read_text())["traces"]}
    for path in traces:
        trace = read_parquet(path)
        assert trace.dt == pytest_approx(0.1)
        for name, unit in units.items():
            assert trace.units[name] == unit, name
        assert {"odom_age", "scan_age", "period"} <= set(trace.signals)
        assert 2 <= len(trace) <= 26
        assert trace.meta["transport"] == wiring.transport
        assert trace.meta["outcome"] in ("goal", "collision", "geofence", "timeout")
        assert abs(float(trace.meta["period_mean_s"]) - 0.1) < 0.02  # type: ignore[arg-type]
        assert float(trace.signals["scan_age"].max()) < 0.5
        check_archived_bag(run, trace, manifest[trace.trace_id])
    kept = sorted((tmp / "bags").iterdir()) if bag_dir else []
    assert len(kept) == (3 if bag_dir else 0)
    check_bag_tampering(run, key.with_name("rover.pub"))


def check_archived_bag(run: Path, trace: Any, entry: Mapping[str, Any]) -> None:
    """The trace's bag is in the run directory at the path its meta names, listed in the
    manifest with each file's sha256, and replays the rollout: its topics, counts, commands."""
    from rosbags.highlevel import AnyReader

    from harness._files import file_sha256
    from harness.execution import folder_digest

    rel = f"traces/{trace.trace_id}.rosbag2"
    assert trace.meta["rosbag2"] == rel
    bag = run / rel
    listed = entry["attachments"]["rosbag2"]
    assert listed["path"] == rel
    files = {f.name: file_sha256(f) for f in bag.iterdir()}
    assert listed["sha256"] == trace.meta["rosbag2_sha256"] == folder_digest(files)
    assert listed["files"] == files
    assert json.loads(str(trace.meta["rosbag2_files"])) == listed["files"]
    assert "metadata.yaml" in listed["files"]
    assert any(name.endswith(".mcap") for name in listed["files"])
    ns = f"/{trace.meta['namespace']}"
    with AnyReader([bag]) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
        cmds = [
            reader.deserialize(raw, c.msgtype).twist.angular.z
            for c, _, raw in reader.messages()
            if c.topic == f"{ns}/cmd_vel"
        ]
        read = sum(1 for _ in reader.messages())
    assert set(counts) == {f"{ns}/cmd_vel", f"{ns}/odom", f"{ns}/scan"}
    assert read == sum(counts.values())  # metadata.yaml's counts are the messages in the mcap
    assert counts[f"{ns}/odom"] >= len(trace)
    assert counts[f"{ns}/scan"] >= 1
    assert counts[f"{ns}/cmd_vel"] == len(cmds) >= len(trace) - 1
    assert cmds[-1] == 0.0  # the rollout ended with a stop
    sent = trace.signals["ang_vel"][1:].tolist()
    assert [c for c in cmds if c != 0.0][: len(sent)] == [s for s in sent if s != 0.0]


def verify_cli(run: Path, public: Path) -> subprocess.CompletedProcess[str]:
    cmd = [sys.executable, "-m", "harness", "verify", str(run), "--key", str(public)]
    return subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=120, check=False)


def check_bag_tampering(run: Path, public: Path) -> None:
    """``verify`` accepts the run, then names a changed bag file, and a manifest re-listing it."""
    import hashlib
    import shutil

    ok = verify_cli(run, public)
    assert ok.returncode == 0, ok.stdout + ok.stderr
    copy = run.with_name("tampered")
    shutil.copytree(run, copy)
    bag = copy / "traces" / "rollout-00001.rosbag2"
    mcap = next(p for p in bag.iterdir() if p.suffix == ".mcap")
    data = bytearray(mcap.read_bytes())
    data[len(data) // 2] ^= 0x01
    mcap.write_bytes(bytes(data))
    bad = verify_cli(copy, public)
    assert bad.returncode == 1, bad.stdout + bad.stderr
    assert f"{mcap}: attached file changed" in bad.stdout + bad.stderr
    # the manifest edited to list the new bytes: the signed trace's meta still says otherwise
    manifest = json.loads((copy / "manifest.json").read_text())
    listed = manifest["traces"][1]["attachments"]["rosbag2"]
    listed["files"][mcap.name] = hashlib.sha256(bytes(data)).hexdigest()
    from harness.execution import folder_digest

    listed["sha256"] = folder_digest(listed["files"])
    (copy / "manifest.json").write_text(json.dumps(manifest, indent=2, sort_keys=True) + "\n")
    relisted = verify_cli(copy, public)
    assert relisted.returncode == 1, relisted.stdout + relisted.stderr
    assert "manifest.json: differs from what the verdict implies" in relisted.stdout
    # and a bag folder the manifest does not list is reported too
    shutil.rmtree(copy)
    shutil.copytree(run, copy)
    traces = copy / "traces"
    shutil.copytree(traces / "rollout-00001.rosbag2", traces / "rollout-00009.rosbag2")
    extra = verify_cli(copy, public)
    assert extra.returncode == 1
    assert "files not listed in the verdict: rollout-00009.rosbag2" in extra.stdout


def pytest_approx(x: float) -> Any:
    import pytest

    return pytest.approx(x)


def check_link_loss(wiring: Wiring, tmp: Path, key: Path) -> None:
    """The robot goes silent 1 s into driving (and stays up): that rollout is an
    infrastructure error, the robot got zero within stale_s + one period, the next runs."""
    stale_s, dt = 0.5, 0.1
    sim = SimProcess(wiring, tmp, "--mute-after", "1.0", "--mute-for", "2.0")
    try:
        params = {"namespace": "tb3", "reset": "none", "max_steps": 30, "stale_s": stale_s}
        campaign = write_campaign(
            tmp / "c.yaml", wiring.transport, {**params, **wiring.driver_params()}, 2
        )
        proc = run_cli(campaign, tmp / "run", key)
        log = sim.log()
    finally:
        sim.stop()
    assert proc.returncode == 3, proc.stderr  # inconclusive: one rollout missing
    st = status(tmp / "run")
    assert st["completed"] == 1
    [missing] = st["incomplete"]
    assert missing["index"] == 0
    assert missing["status"] == "link_lost"  # the robot stopped answering
    assert "link is lost" in missing["reason"], missing
    muted = next(e["t"] for e in log if e.get("event") == "muted")
    unmuted = next(e["t"] for e in log if e.get("event") == "unmuted")
    after = [e for e in log if "v" in e and muted <= e["t"] < unmuted]
    assert after, "no command reached the robot after it went silent"
    first_zero = next(e for e in after if e["v"] == 0.0 and e["w"] == 0.0)
    assert first_zero["t"] - muted <= stale_s + dt + 0.1
    assert (after[-1]["v"], after[-1]["w"]) == (0.0, 0.0)  # the last command before it came back


def check_interrupt(wiring: Wiring, tmp: Path, key: Path, sig: int) -> None:
    """SIGINT / SIGTERM of the driver mid-rollout: the robot receives zero before it exits."""
    sim = SimProcess(wiring, tmp)
    try:
        params = {"namespace": "tb3", "reset": "none", "max_steps": 400, "stale_s": 1.0}
        campaign = write_campaign(
            tmp / "c.yaml", wiring.transport, {**params, **wiring.driver_params()}, 3
        )
        cmd = [sys.executable, "-m", "harness", "run", str(campaign), "--executor", "inprocess"]
        cmd += ["--out", str(tmp / "run"), "--key", str(key), "--quiet"]
        driver = subprocess.Popen(
            cmd, cwd=REPO, stderr=subprocess.PIPE, stdout=subprocess.DEVNULL, text=True
        )
        try:
            wait_for(lambda: len(sim.commands()) >= 10, 120, "the driver to be driving")
            driver.send_signal(sig)
            _, err = driver.communicate(timeout=30)
        finally:
            if driver.poll() is None:
                driver.kill()
        exited = time.time()
        time.sleep(0.3)
        cmds = sim.commands()
    finally:
        sim.stop()
    assert driver.returncode != 0, err
    moving = [i for i, c in enumerate(cmds) if (c["v"], c["w"]) != (0.0, 0.0)]
    assert moving, "the robot never moved"
    stops = list(cmds[moving[-1] + 1 :])
    assert stops, f"no zero velocity after the last motion command; driver said:\n{err}"
    assert all((c["v"], c["w"]) == (0.0, 0.0) for c in stops)
    assert stops[0]["t"] < exited


def run_cli_ray(campaign: Path, out: Path, key: Path) -> subprocess.CompletedProcess[str]:
    """``rover-harness run`` with its own local Ray instance (the default executor)."""
    cmd = [sys.executable, "-m", "harness", "run", str(campaign), "--out", str(out)]
    cmd += ["--key", str(key), "--quiet"]
    env = {k: v for k, v in os.environ.items() if k != "RAY_ADDRESS"}
    return subprocess.run(
        cmd, cwd=REPO, capture_output=True, text=True, timeout=300, check=False, env=env
    )
