"""A fleet: ``execution.robots`` -> one worker per robot, each on the Ray resource robot:NAME
and driving scenario namespace NAME; and the campaign rules that keep one rollout per robot."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import yaml

from harness.campaign import load_campaign
from harness.certification import make_executor
from harness.errors import CampaignError
from harness.verdict import Outcome, exit_status
from tests.backends.robot import rig


def _campaign(
    tmp: Path, execution: dict[str, object], params: dict[str, object] | None = None
) -> Path:
    path = rig.write_campaign(tmp / "fleet.yaml", "ros2", params or {"reset": "none"}, 4)
    doc = yaml.safe_load(path.read_text())
    doc["execution"] = execution
    path.write_text(yaml.safe_dump(doc))
    return path


@pytest.mark.parametrize(
    ("execution", "message"),
    [
        ({"robots": ["tb3_1", "tb3_1"]}, "each robot once"),
        ({"robots": ["tb3_1", "tb3_2"], "batch": 2}, "needs batch: 1"),
        ({"robots": ["tb3_1", "tb3_2"], "workers": 3}, "one worker per robot"),
        ({"robots": ["tb3 1"]}, "robots"),
    ],
)
def test_a_fleet_runs_one_rollout_per_robot(tmp_path: Path, execution, message: str) -> None:
    with pytest.raises(CampaignError, match=message):
        load_campaign(_campaign(tmp_path, execution))


def test_robots_set_the_workers_and_the_ray_resources(tmp_path: Path) -> None:
    campaign = load_campaign(_campaign(tmp_path, {"robots": ["tb3_1", "tb3_2"]}))
    assert campaign.execution.resolved_workers() == 2
    assert campaign.execution.batch == 1
    ray = make_executor(campaign, "ray")
    assert (ray.workers, ray.robots) == (2, ("tb3_1", "tb3_2"))  # type: ignore[attr-defined]
    with pytest.raises(CampaignError, match="drives one robot"):
        make_executor(campaign, "inprocess")
    with pytest.raises(CampaignError, match="one worker each"):
        make_executor(campaign, "ray", workers=1)
    single = load_campaign(_campaign(tmp_path, {"robots": ["tb3_9"]}))
    assert make_executor(single, "inprocess").robot == "tb3_9"  # type: ignore[attr-defined]


def test_campaigns_without_robots_keep_their_digest(tmp_path: Path) -> None:
    plain = load_campaign(_campaign(tmp_path, {"workers": 1}))
    assert "robots" not in plain.execution.model_dump(mode="json")


@pytest.mark.ros2
@pytest.mark.ray
@pytest.mark.pybullet
@pytest.mark.train
@pytest.mark.slow
def test_two_robots_two_ray_actors_each_on_its_robot(tmp_path: Path) -> None:
    pytest.importorskip("rclpy")
    pytest.importorskip("ray")
    from harness.traces import read_parquet
    from harness.verdict import generate_keypair

    key = generate_keypair(tmp_path / "key").private_path
    with rig.isolated_dds():
        wiring = rig.Wiring("ros2")
        (tmp_path / "a").mkdir()
        (tmp_path / "b").mkdir()
        sims = {
            "tb3_a": rig.SimProcess(wiring, tmp_path / "a", ns="tb3_a"),
            "tb3_b": rig.SimProcess(wiring, tmp_path / "b", ns="tb3_b"),
        }
        try:
            params = {"reset": "none", "max_steps": 15, "stale_s": 1.0, **wiring.driver_params()}
            path = _campaign(tmp_path, {"robots": list(sims), "retries": 0}, params)
            proc = rig.run_cli_ray(path, tmp_path / "run", key)
        finally:
            for sim in sims.values():
                sim.stop()
    status = json.loads((tmp_path / "run" / "status.json").read_text())
    assert proc.returncode == exit_status(Outcome(status["outcome"])), proc.stderr
    assert status["completed"] == 4, status
    run = tmp_path / "run"
    traces = [read_parquet(p) for p in sorted((run / "traces").glob("*.parquet"))]
    assert {t.meta["namespace"] for t in traces} == {"tb3_a", "tb3_b"}
    # each bag came back from its Ray actor with the result (the actors' copies were temporary)
    manifest = {e["trace_id"]: e for e in json.loads((run / "manifest.json").read_text())["traces"]}
    for trace in traces:
        rig.check_archived_bag(run, trace, manifest[trace.trace_id])
    for sim in sims.values():
        assert any(c["v"] != 0.0 for c in sim.commands())
