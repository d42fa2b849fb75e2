"""A verdict records the attempts each rollout took, the incomplete ones per cause, and the
population its claim is about; ``verify`` checks and prints them (issue 23, items 4 and 6)."""

from __future__ import annotations

import base64
import json
from pathlib import Path

import pytest

from harness import cli
from harness.campaign import load_campaign
from harness.certification import reevaluate_run, run_campaign
from harness.execution import InProcessExecutor
from harness.registry import register_backend, unregister_backend
from harness.verdict import Outcome, verify_run_dir
from harness.verdict._keys import generate_keypair
from tests.harness.execution import policies
from tests.harness.execution.conftest import write_campaign

pytestmark = pytest.mark.pybullet


@pytest.fixture(scope="module")
def key(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return generate_keypair(tmp_path_factory.mktemp("keys")).private_path


def _run(tmp_path: Path, key: Path, factory: str, retries: int):
    register_backend("test/faulty-nav", f"tests.harness.execution.flaky_backend:{factory}")
    try:
        path = write_campaign(tmp_path, rollouts=4, batch=2, max_steps=20, retries=retries)
        path.write_text(path.read_text().replace("pybullet/turtlebot3-nav", "test/faulty-nav"))
        campaign = load_campaign(path)
        result = run_campaign(
            campaign, executor=InProcessExecutor(), out_dir=tmp_path / "run", key=key, sandbox=False
        )
    finally:
        unregister_backend("test/faulty-nav")
    envelope = json.loads((result.run_dir / "verdict.json").read_text())
    return result, json.loads(base64.b64decode(envelope["payload"]))["predicate"]


def _verify(run_dir: Path, key: Path, capsys: pytest.CaptureFixture[str]) -> str:
    assert cli.main(["verify", str(run_dir), "--key", str(key.with_suffix(".pub"))]) == 0
    return capsys.readouterr().out


def test_a_rollout_that_crashes_once_then_succeeds_took_two_attempts(
    tmp_path: Path, key: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    policies.arm("sim-fault")  # the first unit's first attempt fails at step 3
    result, predicate = _run(tmp_path, key, "make_env", retries=1)
    assert not (policies.MARKERS / "sim-fault").exists()  # the fault did fire
    attempts = {t["index"]: t.get("attempts", 1) for t in predicate["traces"]["entries"]}
    assert attempts == {0: 2, 1: 2, 2: 1, 3: 1}
    assert "attempts" not in predicate["traces"]["entries"][2]  # 1 is left out
    assert "incomplete_by_cause" not in predicate["rollouts"]
    manifest = json.loads((result.run_dir / "manifest.json").read_text())["traces"]
    assert [e.get("attempts", 1) for e in manifest] == [2, 2, 1, 1]
    check = verify_run_dir(result.run_dir, key.with_suffix(".pub"), reevaluate=reevaluate_run)
    assert check.ok, check.reasons
    out = _verify(result.run_dir, key, capsys)
    assert "attempts other than 1, by rollout: 0 (2), 1 (2)" in out
    page = (result.run_dir / "report.html").read_text()
    assert '<p id="retries">attempts other than 1: 0 (2), 1 (2)</p>' in page
    assert (
        '<p id="population" class="population">the claim is about a rollout drawn from: goal '
        "one of 1,336 free cells" in page
    )
    # the population: the env's goal cells and the campaign's uniform start heading
    population = predicate["population"]
    assert population["declared"] is True
    assert population["size"] is None  # a continuous part: no finite number of scenarios
    assert [(v["name"], v["by"], v["kind"]) for v in population["varies"]] == [
        ("goal", "env", "finite"),
        ("start_yaw", "campaign", "continuous"),
    ]
    assert population["varies"][0]["values"] == 1336
    assert "the claim is about a rollout drawn from: goal one of 1,336 free cells" in out
    assert "start_yaw uniform on [-3.14, 3.14) (set by the campaign)" in out


def test_a_rollout_that_crashes_every_time_is_counted_under_its_cause(
    tmp_path: Path, key: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    result, predicate = _run(tmp_path, key, "make_failing_env", retries=1)
    assert result.outcome is Outcome.INCONCLUSIVE
    rows = predicate["rollouts"]["incomplete"]
    assert [(r["index"], r["cause"], r["attempts"]) for r in rows] == [
        (i, "crashed", 2) for i in range(4)
    ]
    assert all(r["reason"].startswith("crashed: ") for r in rows)
    assert predicate["rollouts"]["incomplete_by_cause"] == {"crashed": 4}
    check = verify_run_dir(result.run_dir, key.with_suffix(".pub"), reevaluate=reevaluate_run)
    assert check.ok, check.reasons
    out = _verify(result.run_dir, key, capsys)
    assert "incomplete by cause: crashed 4" in out
    page = (result.run_dir / "report.html").read_text()
    assert "incomplete by cause: crashed 4; attempts other than 1: 0 (2), 1 (2)" in page
    assert "attempts other than 1, by rollout: 0 (2), 1 (2), 2 (2), 3 (2)" in out


def test_a_backend_whose_declaration_fails_stops_the_run_before_any_folder(
    tmp_path: Path, key: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    register_backend(
        "test/bad-decl", "tests.harness.execution.flaky_backend:make_badly_declaring_env"
    )
    try:
        path = write_campaign(tmp_path, rollouts=4, max_steps=10)
        path.write_text(path.read_text().replace("pybullet/turtlebot3-nav", "test/bad-decl"))
        argv = ["run", str(path), "--executor", "inprocess", "--out", str(tmp_path / "run")]
        status = cli.main([*argv, "--key", str(key), "--unsandboxed"])
    finally:
        unregister_backend("test/bad-decl")
    assert status == 2
    assert not (tmp_path / "run").exists()
    err = capsys.readouterr().err
    assert "scenario_population() failed: RuntimeError('no idea what I draw')" in err
