"""Sequential campaigns on PyBullet: plan-order decisions, early stop, a verifiable verdict."""

from __future__ import annotations

import base64
import json
import shutil
from pathlib import Path

import pytest

from harness.campaign import load_campaign
from harness.certification import check_can_pass, reevaluate_run, run_campaign
from harness.errors import CampaignError
from harness.execution import InProcessExecutor, RayExecutor
from harness.verdict import verify_run_dir
from harness.verdict._decide import Outcome
from harness.verdict._keys import generate_keypair
from harness.verdict._sign import sign_statement, write_verdict
from tests.harness.execution.conftest import write_campaign

pytestmark = pytest.mark.pybullet


@pytest.fixture(scope="module")
def keys(tmp_path_factory: pytest.TempPathFactory):
    return generate_keypair(tmp_path_factory.mktemp("keys"))


def sequential_campaign(folder: Path, **kwargs: object) -> Path:
    path = write_campaign(folder, **kwargs)  # type: ignore[arg-type]
    path.write_text(path.read_text().replace("  seed: 7\n", "  seed: 7\n  design: sequential\n"))
    return path


def predicate(run_dir: Path) -> dict:
    envelope = json.loads((run_dir / "verdict.json").read_text())
    return json.loads(base64.b64decode(envelope["payload"]))["predicate"]


@pytest.fixture(scope="module")
def reference(tmp_path_factory: pytest.TempPathFactory, keys):
    folder = tmp_path_factory.mktemp("seq")
    campaign = load_campaign(sequential_campaign(folder, rollouts=40))
    return run_campaign(
        campaign, executor=InProcessExecutor(), out_dir=folder / "run", key=keys.private_path
    )


def test_a_clear_case_stops_early_and_the_verdict_records_design_and_stopping(
    reference, keys
) -> None:
    design = predicate(reference.run_dir)["design"]
    tau = design["stopping_time"]
    assert design["kind"] == "sequential"
    assert design["max_rollouts"] == 40
    assert tau < 40
    assert reference.outcome is Outcome.CERTIFIED
    assert design["requirements"][0]["decision"] == "pass"
    assert design["requirements"][0]["log_e_certify"] >= design["requirements"][0]["log_boundary"]
    # the archive holds exactly the first tau rollouts, and the run stopped running there
    names = sorted(p.name for p in (reference.run_dir / "traces").iterdir())
    assert names == [f"rollout-{i:05d}.parquet" for i in range(tau)]
    assert reference.completed == tau
    assert reference.ran == tau
    check = verify_run_dir(reference.run_dir, keys.public_path, reevaluate=reevaluate_run)
    assert check.ok, check.reasons


@pytest.mark.ray
def test_ray_stops_its_workers_at_the_same_plan_order_stopping_time(
    ray_local, reference, tmp_path: Path, keys
) -> None:
    campaign = load_campaign(sequential_campaign(tmp_path, rollouts=40))
    result = run_campaign(
        campaign, executor=RayExecutor(workers=2), out_dir=tmp_path / "r", key=keys.private_path
    )
    got, want = predicate(result.run_dir), predicate(reference.run_dir)
    assert got["design"] == want["design"]
    assert got["traces"] == want["traces"]
    assert result.ran < 40  # the workers were stopped, not drained
    assert "stop requested" in (result.run_dir / "run.log").read_text()
    late = result.run_dir / "after_stop"
    assert not late.exists() or all(
        int(p.stem.split("-")[1]) >= got["design"]["stopping_time"] for p in late.iterdir()
    )


def test_a_tampered_stopping_record_fails_verification(reference, keys, tmp_path: Path) -> None:
    run = tmp_path / "copy"
    shutil.copytree(reference.run_dir, run)
    envelope = json.loads((run / "verdict.json").read_text())
    statement = json.loads(base64.b64decode(envelope["payload"]))
    entry = statement["predicate"]["design"]["requirements"][0]
    # claim it was settled earlier, with counts that do not reach the boundary
    entry["settled_at"] -= 3
    entry["passes_at_settlement"] -= 3
    entry["passes_or_incomplete_at_settlement"] -= 3
    write_verdict(run / "verdict.json", sign_statement(statement, keys.private_path))
    check = verify_run_dir(run, keys.public_path, reevaluate=reevaluate_run)
    assert not check.ok
    assert any("design.requirements[0]" in r for r in check.reasons), check.reasons


@pytest.mark.parametrize(("design", "needs"), [("fixed", 22), ("sequential", 34)])
def test_a_campaign_that_can_never_pass_is_named_with_the_n_it_needs(
    tmp_path: Path, design: str, needs: int
) -> None:
    path = write_campaign(tmp_path, rollouts=20, min_satisfaction=0.9)  # at 90 % confidence
    overrides = (f"sampling.design={design}",)
    with pytest.raises(CampaignError, match=rf"never pass .* design needs {needs};"):
        check_can_pass(load_campaign(path, overrides=overrides))
    check_can_pass(load_campaign(path, overrides=(*overrides, f"sampling.rollouts={needs}")))


def test_a_campaign_split_over_runs_needs_the_n_of_its_share_of_the_error(tmp_path: Path) -> None:
    """``certification.runs: 4`` judges each run at α / 4 (0.025 here): 20 rollouts that pass
    at 90 % confidence alone (22 needed) need 36 at 97.5 %, and the refusal says why."""
    path = write_campaign(tmp_path, rollouts=22, min_satisfaction=0.9)
    check_can_pass(load_campaign(path))
    split = load_campaign(path, overrides=("certification.runs=4",))
    with pytest.raises(
        CampaignError,
        match=r"at confidence 0.975, its share α / 4 of certification.runs 4\): .* needs 36;",
    ):
        check_can_pass(split)
    check_can_pass(load_campaign(path, overrides=("certification.runs=4", "sampling.rollouts=36")))


def test_resuming_a_settled_sequential_run_runs_nothing_and_still_verifies(
    reference, keys, tmp_path: Path
) -> None:
    run = tmp_path / "copy"
    shutil.copytree(reference.run_dir, run)
    campaign = load_campaign(run / "campaign.yaml")
    again = run_campaign(
        campaign, executor=InProcessExecutor(), out_dir=run, key=keys.private_path, resume=True
    )
    assert again.ran == 0
    assert again.outcome is reference.outcome
    assert predicate(run)["design"] == predicate(reference.run_dir)["design"]
    check = verify_run_dir(run, keys.public_path, reevaluate=reevaluate_run)
    assert check.ok, check.reasons
