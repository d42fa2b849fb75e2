"""harness.certification._replay: the batch and slot a rollout ran in are part of what it is."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from harness.campaign import load_campaign
from harness.certification import first_difference, run_campaign
from harness.execution import InProcessExecutor, RolloutRunner, RolloutTask, WorkUnit
from harness.traces import Trace
from harness.verdict import generate_keypair, verify_envelope
from tests.harness.execution.conftest import write_campaign

pytestmark = pytest.mark.pybullet


def test_a_null_batch_is_recorded_as_the_batch_it_resolved_to(tmp_path: Path) -> None:
    keys = generate_keypair(tmp_path / "k")
    path = write_campaign(tmp_path, rollouts=2, max_steps=30)
    path.write_text(path.read_text().replace("  batch: 2\n", ""))
    campaign = load_campaign(path)
    assert campaign.execution.batch is None
    result = run_campaign(
        campaign, executor=InProcessExecutor(), out_dir=tmp_path / "r", key=keys.private_path
    )
    assert verify_envelope(result.verdict_path, keys.public_path).predicate.execution.batch == 8


def test_batch_and_slot_move_obstacle_distances_by_micrometres(tmp_path: Path) -> None:
    """What docs/run-output.md says: not ~1e-15 m, but micrometres (so a replay needs both)."""
    campaign = load_campaign(write_campaign(tmp_path, rollouts=4, max_steps=120))
    spec = campaign.plan()[3]
    task = RolloutTask(spec.index, spec.seed, dict(spec.params))
    traces = {}
    for batch in (1, 2):
        from harness.certification import worker_config

        config = worker_config(campaign)
        runner = RolloutRunner(type(config)(**{**config.__dict__, "batch": batch}))
        unit = 3 // batch
        (result,) = runner.run(WorkUnit(unit, unit * batch, (task,)))
        runner.close()
        traces[batch] = result.trace
    a, b = traces[1].signals["obstacle_dist"], traces[2].signals["obstacle_dist"]
    n = min(len(a), len(b))
    moved = float(np.max(np.abs(a[:n] - b[:n])))
    assert 1e-9 < moved < 1e-4
    assert first_difference(traces[1], traces[2]) is not None


def test_first_difference_compares_bits_and_names_the_sample() -> None:
    base = Trace("r", {"x": np.array([0.0, 1.0]), "y": np.array([2.0, 3.0])}, dt=0.5)
    assert first_difference(base, base) is None
    neg = Trace("r", {"x": np.array([-0.0, 1.0]), "y": np.array([2.0, 3.0])}, dt=0.5)
    assert first_difference(base, neg) == "sample 0 (t = 0 s): 'x' archived 0.0, replayed -0.0"
    short = Trace("r", {"x": np.array([0.0]), "y": np.array([2.0])}, dt=0.5)
    assert first_difference(base, short) == "length: archived 2 samples, replayed 1"
    meta = Trace("r", dict(base.signals), dt=0.5, meta={"seed": 1})
    assert first_difference(base, meta) == "meta: archived {}, replayed {'seed': 1}"
