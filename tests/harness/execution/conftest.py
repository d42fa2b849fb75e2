"""Shared fixtures: one local Ray instance for the modules that need it, small worker configs."""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path

from harness.execution import PolicySource, RolloutResult, WorkerConfig
from tests.harness.execution import policies

BACKEND = "pybullet/turtlebot3-nav"


def worker_config(
    policy: str = "seek_goal", *, batch: int = 2, max_steps: int = 60
) -> WorkerConfig:
    return WorkerConfig(
        backend=BACKEND,
        params={"max_steps": max_steps},
        # code, run in this process: these tests are about the executors (the fault policies
        # share marker files with the test); tests/harness/policy/test_sandbox.py sandboxes
        policy=PolicySource(
            "callable",
            None,
            {"target": f"{policies.__name__}:{policy}"},
            trust="code",
            sandbox=False,
        ),
        batch=batch,
    )


class Collector:
    """Collects results and log lines from an executor."""

    def __init__(self) -> None:
        self.results: list[RolloutResult] = []
        self.lines: list[str] = []

    def on_result(self, result: RolloutResult) -> None:
        self.results.append(result)

    def log(self, line: str) -> None:
        self.lines.append(line)

    def digests(self) -> dict[int, str]:
        return {r.index: r.trace.digest() for r in self.results if r.trace is not None}


def wait_until(done: Callable[[], bool], what: str, timeout_s: float = 120.0) -> None:
    """Return once ``done()`` holds; fail, saying ``what`` did not happen, after ``timeout_s``
    (a bound for a broken run, not a wait for a loaded machine)."""
    deadline = time.monotonic() + timeout_s
    while not done():
        if time.monotonic() > deadline:
            raise AssertionError(f"not within {timeout_s:g} s: {what}")
        time.sleep(0.02)


SPECS = Path(__file__).resolve().parents[3] / "specs" / "turtlebot3.yaml"


def write_campaign(
    folder: Path,
    *,
    policy: str = "seek_goal",
    rollouts: int = 6,
    max_steps: int = 60,
    batch: int = 2,
    timeout_s: float = 30.0,
    retries: int = 2,
    min_satisfaction: float = 0.5,
    name: str = "test_cert",
    trust: str = "code",
) -> Path:
    """A small TurtleBot3 campaign file with a callable policy from ``policies``; ``trust`` is
    its ``policy.trust`` (code, the default: it runs in the sandbox unless the run says
    ``--unsandboxed``)."""
    path = folder / f"{name}.yaml"
    trusted = f"\n  trust: {trust}"
    path.write_text(
        f"""schema: 1
name: {name}
policy:
  kind: callable
  target: {policies.__name__}:{policy}{trusted}
scenario:
  backend: {BACKEND}
  params: {{layout: stage2, max_steps: {max_steps}}}
sampling:
  rollouts: {rollouts}
  seed: 7
  vary:
    start_yaw: {{uniform: [-3.14, 3.14]}}
specs:
  file: {SPECS}
requirements:
  - rule: dont_linger_near_obstacle
    threshold: {min_satisfaction}
    confidence: 0.9
execution:
  workers: 2
  rollout_timeout_s: {timeout_s}
  retries: {retries}
  batch: {batch}
""",
        encoding="utf-8",
    )
    return path
