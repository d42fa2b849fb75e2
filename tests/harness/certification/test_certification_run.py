"""run_campaign end to end on PyBullet: run directory, determinism, faults, resume after SIGKILL."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from harness._files import file_sha256
from harness.campaign import load_campaign
from harness.certification import run_campaign
from harness.execution import InProcessExecutor, RayExecutor
from harness.verdict._decide import Outcome
from harness.verdict._keys import generate_keypair
from tests.harness.execution import policies
from tests.harness.execution.conftest import write_campaign

pytestmark = pytest.mark.pybullet

REPO = Path(__file__).resolve().parents[3]


@pytest.fixture(scope="module")
def key(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return generate_keypair(tmp_path_factory.mktemp("keys")).private_path


@pytest.fixture(scope="module")
def reference(tmp_path_factory: pytest.TempPathFactory, key: Path):
    folder = tmp_path_factory.mktemp("reference")
    campaign = load_campaign(write_campaign(folder))
    return run_campaign(campaign, executor=InProcessExecutor(), out_dir=folder / "run", key=key)


def manifest(run_dir: Path) -> list[dict]:
    return json.loads((run_dir / "manifest.json").read_text())["traces"]


def test_a_run_leaves_traces_manifest_metrics_status_and_verdict(reference) -> None:
    run = reference.run_dir
    for name in ("campaign.yaml", "campaign.json", "rules.yaml", "metrics.json", "run.log"):
        assert (run / name).is_file(), name
    entries = manifest(run)
    assert [e["index"] for e in entries] == list(range(6))
    for e in entries:
        assert file_sha256(run / e["file"]) == e["sha256"]
    metrics = json.loads((run / "metrics.json").read_text())
    assert sum(metrics.pop("outcomes").values()) == 6
    assert metrics == reference.metrics.model_dump(mode="json")
    status = json.loads((run / "status.json").read_text())
    assert status["completed"] == 6
    assert status["incomplete"] == []
    envelope = json.loads((run / "verdict.json").read_text())
    assert envelope["payloadType"] == "application/vnd.in-toto+json"
    # the outcome is the one the requirement counts decide, and the one status.json records
    passed = [r.status.value == "passed" for r in reference.requirements]
    assert passed
    expected = Outcome.CERTIFIED if all(passed) else Outcome.NOT_CERTIFIED
    assert reference.outcome is expected
    assert status["outcome"].lower() == expected.value
    assert reference.ran == 6


@pytest.mark.ray
def test_ray_with_two_workers_gives_the_same_traces_metrics_and_outcome(
    ray_local, reference, tmp_path: Path, key: Path
) -> None:
    campaign = load_campaign(write_campaign(tmp_path))
    result = run_campaign(
        campaign, executor=RayExecutor(workers=2), out_dir=tmp_path / "r", key=key
    )
    assert manifest(result.run_dir) == manifest(reference.run_dir)
    assert result.metrics.model_dump(mode="json") == reference.metrics.model_dump(mode="json")
    assert result.outcome is reference.outcome


def test_a_rollout_with_bad_policy_output_is_listed_as_failed_by_the_policy(
    tmp_path: Path, key: Path
) -> None:
    campaign = load_campaign(write_campaign(tmp_path, policy="bad_action", min_satisfaction=0.05))
    result = run_campaign(campaign, executor=InProcessExecutor(), out_dir=tmp_path / "r", key=key)
    assert result.incomplete == ()
    bad = sorted(r.index for r in result.policy_failed)
    assert bad == [1, 3, 5]  # row 1 of every unit of 2
    status = json.loads((result.run_dir / "status.json").read_text())
    assert status["incomplete"] == []
    assert [row["index"] for row in status["policy_failed"]] == [1, 3, 5]
    seed = result.policy_failed[0].seed
    assert f"rollout 1 (seed {seed})" in status["policy_failed"][0]["reason"]
    assert [r.n for r in result.requirements] == [6]  # the failures count, as violations
    assert result.outcome is not Outcome.INCONCLUSIVE


def test_a_run_killed_with_sigkill_resumes_without_redoing_finished_rollouts(
    tmp_path: Path, key: Path, reference
) -> None:
    path = write_campaign(tmp_path, policy="seek_goal_until_two_archived", rollouts=6)
    out = tmp_path / "run"
    journal = out / "journal.jsonl"
    held = policies.hold_at_two(journal)  # the run blocks once two rollouts are archived
    cmd = [sys.executable, "-m", "harness", "run", str(path), "--executor", "inprocess"]
    cmd += ["--out", str(out), "--key", str(key), "--quiet", "--unsandboxed"]  # shared markers
    proc = subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 120  # a failure bound only: the policy's marker ends the wait
    while not held.exists() and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.02)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert held.exists(), "the run never blocked after two rollouts"
    policies.disarm_all()  # the resumed run must not block
    done_before = len(journal.read_text().splitlines())
    assert done_before == 2

    result = run_campaign(
        load_campaign(path),
        executor=InProcessExecutor(),
        out_dir=out,
        key=key,
        resume=True,
        sandbox=False,
    )
    assert result.ran == 6 - done_before
    log = (out / "run.log").read_text().split(" resume: ")[1]
    assert log.count(" ok (attempt") == 6 - done_before
    assert [e["sha256"] for e in manifest(out)] == [
        e["sha256"] for e in manifest(reference.run_dir)
    ]
    assert result.metrics.model_dump(mode="json") == reference.metrics.model_dump(mode="json")
    assert result.outcome is reference.outcome


@pytest.mark.ray
@pytest.mark.train
def test_an_sb3_checkpoint_gives_the_same_run_in_process_and_on_ray(
    ray_local, tmp_path: Path, key: Path
) -> None:
    from harness.training import TrainConfig, train

    checkpoint = train(
        TrainConfig("pre", 0, 512, tmp_path / "tiny.zip", n_envs=1), progress=False
    ).out
    path = write_campaign(tmp_path, rollouts=4, max_steps=40, batch=2)
    text = path.read_text().replace(
        "  kind: callable\n  target: tests.harness.execution.policies:seek_goal\n  trust: code",
        f"  kind: sb3\n  algo: PPO\n  path: {checkpoint}",
    )
    path.write_text(text)
    campaign = load_campaign(path)
    local = run_campaign(campaign, executor=InProcessExecutor(), out_dir=tmp_path / "a", key=key)
    remote = run_campaign(
        campaign, executor=RayExecutor(workers=2), out_dir=tmp_path / "b", key=key
    )
    assert local.completed == 4
    assert manifest(remote.run_dir) == manifest(local.run_dir)
    assert remote.metrics.model_dump(mode="json") == local.metrics.model_dump(mode="json")


def test_a_bad_scenario_parameter_stops_the_run_before_anything_exists(
    tmp_path: Path, key: Path
) -> None:
    from harness.errors import CampaignError

    path = write_campaign(tmp_path)
    path.write_text(path.read_text().replace("layout: stage2", "layout: stage9"))
    campaign = load_campaign(path)
    out = tmp_path / "run"
    expected = r"test_cert\.yaml:\d+: scenario\.params: unknown layout"
    with pytest.raises(CampaignError, match=expected):
        run_campaign(campaign, executor=InProcessExecutor(), out_dir=out, key=key)
    assert not out.exists()


@pytest.mark.parametrize("executor", ["inprocess", "ray"])
def test_on_incomplete_stop_ends_the_campaign_and_lists_the_rest_as_not_run(
    tmp_path: Path, key: Path, executor: str, request: pytest.FixtureRequest
) -> None:
    """A lost robot link (any rollout that does not complete) can stop the whole campaign: here
    a simulator fault in process, a worker that dies on Ray, on the first unit, not retried."""
    from harness.certification import reevaluate_run
    from harness.registry import register_backend
    from harness.verdict import verify_run_dir

    if executor == "ray":
        request.getfixturevalue("ray_local")
        path = write_campaign(tmp_path, policy="crash_once", rollouts=6, batch=2, retries=0)
        policies.arm("crash")
    else:
        register_backend(
            "test/flaky-nav", "tests.harness.execution.flaky_backend:make_env", replace=True
        )
        path = write_campaign(tmp_path, rollouts=6, batch=2, retries=0)
        path.write_text(path.read_text().replace("pybullet/turtlebot3-nav", "test/flaky-nav"))
        policies.arm("sim-fault")
    campaign = load_campaign(path, ["execution.on_incomplete=stop"])
    runner = InProcessExecutor() if executor == "inprocess" else RayExecutor(workers=1)
    # unsandboxed: the policy that kills its worker must see the marker file, and must be in
    # the worker (a sandboxed child that dies is the policy's failure, not a lost worker)
    out = tmp_path / "run"
    result = run_campaign(campaign, executor=runner, out_dir=out, key=key, sandbox=False)
    reasons = {r.index: r.error or "" for r in result.incomplete}
    assert not reasons[1].startswith("stopped")  # the rollout that failed keeps its own reason
    stopped = {i for i, why in reasons.items() if why.startswith("the campaign stopped")}
    assert {2, 3, 4, 5} <= stopped  # the units after the failing one never ran
    assert {r.index for r in result.incomplete if r.status.value == "stopped"} == stopped
    assert result.completed + len(result.incomplete) == 6  # the verdict covers the whole plan
    assert result.outcome is not Outcome.CERTIFIED
    check = verify_run_dir(result.run_dir, key.with_suffix(".pub"), reevaluate=reevaluate_run)
    assert check.ok, check.reasons


def test_on_incomplete_stop_is_refused_with_a_sequential_design(tmp_path: Path) -> None:
    from harness.errors import CampaignError

    path = write_campaign(tmp_path, rollouts=20)
    with pytest.raises(CampaignError, match=r"test_cert\.yaml.*on_incomplete: stop is not sup"):
        load_campaign(path, ["execution.on_incomplete=stop", "sampling.design=sequential"])
