"""campaigns/airstriker_cert.yaml end to end: two emulators in parallel on Ray, one in process."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from harness.campaign import load_campaign
from harness.certification import reevaluate_run, run_campaign
from harness.execution import InProcessExecutor, RayExecutor
from harness.verdict import verify_run_dir
from harness.verdict._keys import generate_keypair

pytestmark = [pytest.mark.retro, pytest.mark.slow]

REPO = Path(__file__).resolve().parents[3]
OVERRIDES = ("sampling.rollouts=4", "scenario.params.max_steps=160")


def _campaign():
    return load_campaign(REPO / "campaigns" / "airstriker_cert.yaml", overrides=OVERRIDES)


def _manifest(run_dir: Path) -> list[dict]:
    return json.loads((run_dir / "manifest.json").read_text())["traces"]


@pytest.mark.ray
def test_two_ray_workers_run_two_emulators_and_match_the_in_process_run(
    ray_local, tmp_path: Path
) -> None:
    key = generate_keypair(tmp_path / "keys")
    ray_run = run_campaign(
        _campaign(), executor=RayExecutor(workers=2), out_dir=tmp_path / "ray", key=key.private_path
    )
    assert ray_run.completed == 4
    assert not ray_run.incomplete
    log = (ray_run.run_dir / "run.log").read_text()
    pids = set(re.findall(r"worker \d+ ready \(pid (\d+)", log))
    assert len(pids) == 2  # two emulators, one per actor process
    assert "units of up to 1" in log  # the campaign's batch is cut to the backend's limit
    # in process: one emulator at a time, in this very process, same traces and metrics
    local = run_campaign(
        _campaign(), executor=InProcessExecutor(), out_dir=tmp_path / "local", key=key.private_path
    )
    assert _manifest(local.run_dir) == _manifest(ray_run.run_dir)
    assert local.metrics.model_dump(mode="json") == ray_run.metrics.model_dump(mode="json")
    assert local.outcome is ray_run.outcome
    report = verify_run_dir(ray_run.run_dir, key.public_path, reevaluate=reevaluate_run)
    assert report.ok, report
    rules = ray_run.metrics.rules
    assert set(rules) == {"no_early_loss", "scores_early"}
    assert 0.0 <= rules["scores_early"].satisfaction <= 1.0
