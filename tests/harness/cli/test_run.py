"""``rover-harness run``: exit statuses, bad input, resume, and the embedded Ray start."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

from harness.cli import main
from harness.verdict import generate_keypair
from tests.harness.cli.json_doc import read_document
from tests.harness.execution.conftest import write_campaign

pytestmark = pytest.mark.pybullet

REPO = Path(__file__).resolve().parents[3]
SMALL = ["--set", "sampling.rollouts=4", "--set", "scenario.params.max_steps=40"]


@pytest.fixture(scope="module")
def key(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return generate_keypair(tmp_path_factory.mktemp("keys")).private_path


def run(campaign: Path, out: Path, key: Path, *extra: str) -> int:
    argv = ["run", str(campaign), "--executor", "inprocess", "--out", str(out), "--key", str(key)]
    return main([*argv, "--quiet", *SMALL, *extra])


@pytest.mark.parametrize(
    ("policy", "min_satisfaction", "status", "outcome", "extra"),
    [
        ("seek_goal", 0.05, 0, "certified", ()),
        # spinning in place never reaches the goal (a rate of 1.0 could never pass: exit 2)
        ("turn_left", 0.5, 1, "not_certified", ("--set", "requirements[0].rule=timed_completion")),
        # half the rollouts get an action outside the space: failures of the policy, counted
        ("bad_action", 0.5, 1, "not_certified", ()),
    ],
)
def test_the_exit_status_is_the_outcome(
    tmp_path: Path,
    key: Path,
    capsys,
    policy: str,
    min_satisfaction: float,
    status: int,
    outcome,
    extra: tuple[str, ...],
) -> None:
    campaign = write_campaign(tmp_path, policy=policy, min_satisfaction=min_satisfaction)
    assert run(campaign, tmp_path / "run", key, *extra) == status
    assert json.loads((tmp_path / "run" / "status.json").read_text())["outcome"] == outcome
    assert f"outcome    {outcome.upper()}" in capsys.readouterr().out


def test_an_incomplete_rollout_makes_the_run_inconclusive_exit_3(
    tmp_path: Path, key: Path, capsys
) -> None:
    from harness.registry import register_backend, unregister_backend
    from tests.harness.execution import policies

    register_backend(
        "test/flaky-nav", "tests.harness.execution.flaky_backend:make_env", replace=True
    )
    try:
        campaign = write_campaign(tmp_path, min_satisfaction=0.05, retries=0)
        campaign.write_text(
            campaign.read_text().replace("pybullet/turtlebot3-nav", "test/flaky-nav")
        )
        policies.arm("sim-fault")  # the simulator fails once: that unit is incomplete
        assert run(campaign, tmp_path / "run", key) == 3
    finally:
        unregister_backend("test/flaky-nav")
    assert json.loads((tmp_path / "run" / "status.json").read_text())["outcome"] == "inconclusive"
    out = capsys.readouterr().out
    assert "  incomplete: rollout 0 (seed " in out
    assert "outcome    INCONCLUSIVE" in out


def test_a_policy_failure_is_named_in_the_summary(tmp_path: Path, key: Path, capsys) -> None:
    campaign = write_campaign(tmp_path, policy="bad_action", min_satisfaction=0.05)
    run(campaign, tmp_path / "run", key)
    out = capsys.readouterr().out
    assert "policy failed 2, ran now 4" in out
    assert "  policy failed: rollout 1 (seed " in out
    assert "outside the action space Discrete(5)" in out


def test_a_bad_campaign_exits_2_with_the_error_and_runs_nothing(
    tmp_path: Path, key: Path, capsys
) -> None:
    campaign = write_campaign(tmp_path)
    text = campaign.read_text().replace("rollouts: 6", "rolouts: 6")
    campaign.write_text(text)
    assert run(campaign, tmp_path / "run", key) == 2
    err = capsys.readouterr().err
    assert "rolouts" in err
    assert not (tmp_path / "run").exists()


def test_a_missing_checkpoint_exits_2_before_any_rollout(tmp_path: Path, key: Path, capsys) -> None:
    campaign = write_campaign(tmp_path)
    text = campaign.read_text().replace(
        "  kind: callable\n  target: tests.harness.execution.policies:seek_goal\n  trust: code",
        "  kind: sb3\n  algo: PPO\n  path: no-such-policy.zip",
    )
    campaign.write_text(text)
    assert run(campaign, tmp_path / "run", key) == 2
    assert "no-such-policy.zip" in capsys.readouterr().err
    assert not (tmp_path / "run").exists()


def test_resume_of_a_finished_run_runs_nothing_and_keeps_the_outcome(
    tmp_path: Path, key: Path, capsys
) -> None:
    campaign = write_campaign(tmp_path, min_satisfaction=0.05)
    assert run(campaign, tmp_path / "run", key) == 0
    metrics = (tmp_path / "run" / "metrics.json").read_bytes()
    capsys.readouterr()
    assert run(campaign, tmp_path / "run", key, "--resume") == 0
    assert "ran now 0" in capsys.readouterr().out
    assert (tmp_path / "run" / "metrics.json").read_bytes() == metrics
    assert run(campaign, tmp_path / "run", key) == 2  # without --resume: refused
    assert "already holds a run" in capsys.readouterr().err


def test_a_taken_folder_is_refused_before_ray_starts(
    tmp_path: Path, key: Path, monkeypatch, capsys
) -> None:
    from harness.execution import RayExecutor

    campaign = write_campaign(tmp_path, min_satisfaction=0.05)
    assert run(campaign, tmp_path / "run", key) == 0
    capsys.readouterr()
    started: list[object] = []
    monkeypatch.setattr(RayExecutor, "prepare", lambda self, config: started.append(config))
    assert run(campaign, tmp_path / "run", key, "--executor", "ray") == 2
    assert "already holds a run" in capsys.readouterr().err
    assert started == []  # refused at once, not after Ray's start (seconds) and stop


def test_the_default_run_folder_and_a_bare_resume_of_the_latest_run(
    tmp_path: Path, key: Path, monkeypatch, capsys
) -> None:
    campaign = write_campaign(tmp_path, min_satisfaction=0.05)
    monkeypatch.chdir(tmp_path)
    argv = ["run", str(campaign), "--executor", "inprocess", "--key", str(key), "--quiet"]
    assert main([*argv, *SMALL]) == 0
    (run_dir,) = (tmp_path / "runs" / "test_cert").iterdir()
    assert re.fullmatch(r"\d{8}T\d{6}Z", run_dir.name)
    capsys.readouterr()
    assert main([*argv, *SMALL, "--resume"]) == 0
    out = capsys.readouterr().out
    assert "ran now 0" in out
    assert str(run_dir.relative_to(tmp_path)) in out


@pytest.mark.ray
def test_the_default_executor_starts_its_own_local_ray(tmp_path: Path, key: Path) -> None:
    campaign = write_campaign(tmp_path, min_satisfaction=0.05)
    out = tmp_path / "run"
    cmd = [sys.executable, "-m", "harness", "run", str(campaign), "--workers", "2"]
    cmd += ["--out", str(out), "--key", str(key), *SMALL]
    proc = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=120, check=False)
    assert proc.returncode == 0, proc.stderr
    assert "started a local Ray instance with 2 worker CPUs" in (out / "run.log").read_text()
    assert len(json.loads((out / "manifest.json").read_text())["traces"]) == 4
    assert "rollouts" in proc.stderr  # the progress display, with the running satisfaction
    assert "dont_linger_near_obstacle" in proc.stderr


def test_json_prints_the_result_as_one_document(tmp_path: Path, key: Path, capsys) -> None:
    campaign = write_campaign(tmp_path, policy="turn_left", min_satisfaction=0.5)
    extra = ("--set", "requirements[0].rule=timed_completion")  # spinning never gets there
    assert run(campaign, tmp_path / "run", key, "--json", *extra) == 1
    doc = read_document(capsys.readouterr().out, "run", 1)  # nothing else on stdout
    assert doc["outcome"] == "not_certified"
    assert doc["planned"] == doc["completed"] == 4
    assert doc["run_dir"] == str(tmp_path / "run")
    metrics = json.loads((tmp_path / "run" / "metrics.json").read_text())
    assert doc["metrics"] == metrics
    (req,) = doc["requirements"]
    assert (req["k"], req["n"], req["status"]) == (
        metrics["rules"][req["rule"]]["satisfied"],
        4,
        "failed",
    )


def test_the_former_threshold_spellings_run_as_before_and_say_they_are_deprecated(
    tmp_path: Path, key: Path, capsys
) -> None:
    campaign = write_campaign(tmp_path, min_satisfaction=0.05)
    rules = tmp_path / "rules.yaml"
    spec = re.search(r"file: (.*)", campaign.read_text()).group(1)
    rules.write_text(
        Path(spec).read_text().replace("recommend_improvement_below:", "min_satisfaction:")
    )
    new = campaign.read_text().replace(f"file: {spec}", f"file: {rules}")
    old = tmp_path / "old.yaml"
    old.write_text(new.replace("    threshold: 0.05", "    min_satisfaction: 0.05"))
    assert run(old, tmp_path / "run", key) == 0
    out, err = capsys.readouterr()
    informative = "no_sharp_turns, timed_completion, no_collision"  # all but the required one
    assert f"  informative (decide nothing): {informative}\n" in out
    notes = [line for line in err.splitlines() if line.startswith("deprecated: ")]
    assert notes == [
        f"deprecated: {old}:19: requirements[0].min_satisfaction is deprecated: the "
        "certification threshold is now spelt requirements[0].threshold (θ, on the lower bound)",
        f"deprecated: {rules}:21: defaults.thresholds.min_satisfaction is deprecated: the "
        "recommendation threshold is now spelt defaults.thresholds.recommend_improvement_below",
    ]
    log = (tmp_path / "run" / "run.log").read_text()
    assert [line.partition(" ")[2] for line in log.splitlines() if " deprecated: " in line] == notes
    # the same campaign in the new spelling is the same campaign: the same digest
    from harness.campaign import load_campaign

    renamed = tmp_path / "new.yaml"
    renamed.write_text(new)
    assert load_campaign(old).digest == load_campaign(renamed).digest
    assert load_campaign(renamed).deprecations == ()
