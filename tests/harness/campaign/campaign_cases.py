"""Campaign text and fixtures shared by the campaign tests (imported, not a conftest)."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

GOOD = """\
schema: 1
name: turtlebot3-nav-pre
policy: {kind: sb3, algo: PPO, path: ../models/turtlebot3_pre.zip, deterministic: false}
scenario:
  backend: pybullet/turtlebot3-nav
  params: {layout: stage2, max_steps: 800}
sampling:
  rollouts: 100
  seed: 2026
  strategy: random
  vary:
    goal: {uniform: [[-2.1, -2.1], [2.0, 2.0]]}
    speed: {uniform: [0.1, 0.2]}
    start: {choice: [[0, 0], [1, 1]]}
specs:
  file: ../specs/turtlebot3.yaml
  weights: {timed_completion: 3}
requirements:
  - {rule: timed_completion, threshold: 0.5, confidence: 0.95}
  - rule: no_collision
    threshold: 0.9
execution: {workers: auto, rollout_timeout_s: 300, retries: 2}
"""


def writer(folder: Path) -> Callable[..., Path]:
    """A function writing campaign text to ``folder/name`` and returning the path."""
    folder.mkdir(parents=True, exist_ok=True)

    def _write(text: str, name: str = "c.yaml") -> Path:
        path = folder / name
        path.write_text(text, encoding="utf-8")
        return path

    return _write
