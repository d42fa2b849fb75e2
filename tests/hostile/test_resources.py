"""Hostile inputs that ask for more than any machine has: huge batches, worker counts, budgets,
episode lengths, and a Parquet file that decodes to gigabytes. Each is refused with the limit
in the message before anything is started or decoded."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from harness.execution._capacity import machine_cpus
from tests.harness.execution.conftest import write_campaign

CAMPAIGN = Path(__file__).resolve().parents[2] / "campaigns" / "turtlebot_cert.yaml"

#: The issue's file: 20 million rows (a rollout records at most max_steps + 1) in a few kB.
BOMB_ROWS = 20_000_000


@pytest.mark.hostile("hang")
def test_a_batch_no_machine_can_hold_is_refused_before_anything_starts(rover, tmp_path) -> None:
    out = tmp_path / "run"
    result = rover("run", CAMPAIGN, "--set", "execution.batch=100000000", "--out", out)
    result.clear_error(2)
    assert "execution.batch 100000000" in result.err
    assert "GiB this machine has; at most batch" in result.err
    assert not out.exists()


@pytest.mark.hostile("hang")
def test_more_workers_than_the_machine_has_cpus_are_refused_before_ray_starts(
    rover, tmp_path
) -> None:
    out = tmp_path / "run"
    result = rover("run", CAMPAIGN, "--workers", "100000", "--out", out)
    result.clear_error(2)
    said = f"100000 workers (execution.workers or --workers): this machine offers {machine_cpus()}"
    assert said in result.err
    assert not out.exists()


@pytest.mark.hostile("hang")
def test_a_falsification_budget_past_the_bound_is_refused_before_a_folder(rover, tmp_path) -> None:
    out = tmp_path / "search"
    result = rover(
        "falsify", CAMPAIGN, "--budget", "100000000", "--population", "100000000", "--out", out
    )
    result.clear_error(2)
    assert "--budget: expected a number of rollouts in 1..1000000" in result.err
    assert not out.exists()


@pytest.mark.hostile("hang")
def test_a_falsification_with_more_workers_than_cpus_is_refused_before_a_folder(
    rover, tmp_path
) -> None:
    out = tmp_path / "search"
    campaign = write_campaign(tmp_path)  # varies start_yaw: something to search
    result = rover("falsify", campaign, "--workers", "100000", "--out", out)
    result.clear_error(2)
    assert "100000 workers (execution.workers or --workers): this machine offers" in result.err
    assert not out.exists()


@pytest.mark.hostile("hang")
@pytest.mark.parametrize("steps", ["1e13", "10000000000000"])
def test_an_episode_no_rollout_can_finish_is_refused_at_load(rover, tmp_path, steps) -> None:
    out = tmp_path / "run"
    result = rover(
        "run", CAMPAIGN, "--executor", "inprocess", "--set", f"scenario.params.max_steps={steps}",
        "--out", out,
    )  # fmt: skip
    result.clear_error(2)
    assert "scenario.params.max_steps: expected an integer in 1..1000000" in result.err
    assert not out.exists()


@pytest.fixture(scope="module")
def bombed_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A real small run (2 rollouts of at most 60 steps, in process) whose first trace is
    replaced by a Parquet file of 20 million rows with the same rover.trace metadata (an
    unsigned change: nothing checks the folder's hashes unless asked)."""
    import numpy as np
    import pyarrow as pa
    import pyarrow.parquet as pq

    from harness.campaign import load_campaign
    from harness.certification import run_campaign
    from harness.execution import InProcessExecutor
    from harness.traces import PARQUET_METADATA_KEY
    from harness.verdict._keys import generate_keypair

    folder = tmp_path_factory.mktemp("bombed")
    key = generate_keypair(folder / "keys").private_path
    campaign = load_campaign(write_campaign(folder, rollouts=2, name="bombed"))
    run = folder / "run"
    run_campaign(campaign, executor=InProcessExecutor(), out_dir=run, key=key)
    trace = run / "traces" / "rollout-00000.parquet"
    metadata = pq.ParquetFile(trace).schema_arrow.metadata[PARQUET_METADATA_KEY]
    table = pa.table({"t": np.zeros(BOMB_ROWS)}).replace_schema_metadata(
        {PARQUET_METADATA_KEY: metadata}
    )
    pq.write_table(table, trace, compression="zstd", row_group_size=BOMB_ROWS)
    assert trace.stat().st_size < 200_000
    assert json.loads(metadata)["trace_id"] == "rollout-00000"
    return run


@pytest.mark.hostile("silent")
def test_report_shows_a_trace_past_its_campaigns_length_as_unreadable(
    rover, tmp_path, bombed_run
) -> None:
    run = tmp_path / "run"
    shutil.copytree(bombed_run, run)
    result = rover("report", run, "--out", tmp_path / "report.html", timeout=120)
    assert result.code == 0, result.err
    page = (tmp_path / "report.html").read_text(encoding="utf-8")
    assert "unreadable trace" in page
    assert f"declares {BOMB_ROWS} rows, more than the 61 samples" in page
    assert "rollout-00001" in page  # the other rollout is reported as usual


@pytest.mark.hostile("traceback")
def test_replay_refuses_an_archived_trace_past_its_campaigns_length(
    rover, tmp_path, bombed_run
) -> None:
    result = rover("replay", bombed_run, "0", "--trust-policy-code", timeout=120)
    result.clear_error(2)
    assert "rollout-00000.parquet" in result.err
    assert f"declares {BOMB_ROWS} rows, more than the 61 samples" in result.err


@pytest.mark.hostile("hang")
def test_replay_refuses_a_batch_from_an_unsigned_verdict_this_machine_cannot_hold(
    rover, tmp_path, bombed_run
) -> None:
    import base64

    run = tmp_path / "run"
    shutil.copytree(bombed_run, run)
    verdict = json.loads((run / "verdict.json").read_text(encoding="utf-8"))
    statement = json.loads(base64.b64decode(verdict["payload"]))
    statement["predicate"]["execution"]["batch"] = 100_000_000
    verdict["payload"] = base64.b64encode(json.dumps(statement).encode()).decode()
    (run / "verdict.json").write_text(json.dumps(verdict), encoding="utf-8")
    result = rover("replay", run, "1", "--trust-policy-code", timeout=120)
    result.clear_error(2)
    assert "execution.batch 100000000" in result.err
    assert "GiB this machine has; at most batch" in result.err
