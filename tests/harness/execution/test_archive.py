"""The run directory: atomic trace persistence, the journal, and what resume trusts."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

from harness._files import file_sha256
from harness.errors import ExecutionError, TraceFileError
from harness.execution import RolloutResult, RolloutStatus, RolloutTask, RunDir
from harness.traces import Trace, read_parquet

TASKS = [RolloutTask(i, 100 + i) for i in range(3)]


def result(task: RolloutTask) -> RolloutResult:
    trace = Trace(task.trace_id, {"x": [0.0, float(task.index), 2.0]}, dt=0.1, meta={"seed": 1})
    return RolloutResult(task.index, task.seed, RolloutStatus.OK, trace=trace)


@pytest.fixture
def run(tmp_path: Path) -> Iterator[RunDir]:
    src = tmp_path / "c.yaml"
    src.write_text("name: demo\n")
    with RunDir.create(
        tmp_path / "run",
        campaign_source=src,
        campaign_digest="abc",
        campaign_content={},
        policy_sha256="p1",
        rules_source=src,
    ) as created:
        yield created


def test_a_persisted_trace_is_archived_and_reads_back(run: RunDir) -> None:
    record = run.persist(result(TASKS[1]))
    assert record.file == "traces/rollout-00001.parquet"
    assert read_parquet(run.path / record.file).digest() == record.digest
    assert set(run.archived(TASKS)) == {1}
    assert run.read_trace(record, samples=3).signals["x"].tolist() == [0.0, 1.0, 2.0]
    with pytest.raises(TraceFileError, match=r"declares 3 rows, more than the 2 samples"):
        run.read_trace(record, samples=2)  # a resumed campaign of max_steps 1
    assert (run.path / "campaign.yaml").read_text() == "name: demo\n"


def test_resume_ignores_changed_files_cut_journal_lines_and_other_seeds(run: RunDir) -> None:
    for task in TASKS:
        run.persist(result(task))
    (run.path / "traces/rollout-00000.parquet").write_bytes(b"garbage")
    with (run.path / "journal.jsonl").open("a") as fh:
        fh.write('{"index": 2, "seed": 10')  # a line cut short by SIGKILL
    other_seed = [TASKS[0], TASKS[1], RolloutTask(2, 999)]
    assert set(run.archived(other_seed)) == {1}


def test_create_refuses_a_used_folder_and_resume_checks_the_campaign(
    run: RunDir, tmp_path: Path
) -> None:
    run.close()
    with pytest.raises(ExecutionError, match="already holds a run"):
        RunDir.create(
            run.path,
            campaign_source=None,
            campaign_digest="abc",
            campaign_content={},
            policy_sha256="p1",
        )
    rules_sha = file_sha256(run.path / "rules.yaml")
    same = {"campaign_digest": "abc", "policy_sha256": "p1", "rules_sha256": rules_sha}
    with RunDir.open_for_resume(run.path, **same) as resumed:
        assert resumed.path == run.path
    with pytest.raises(ExecutionError, match="the policy has changed"):
        RunDir.open_for_resume(run.path, **{**same, "policy_sha256": "p2"})
    with pytest.raises(ExecutionError, match="the rule file has changed"):
        RunDir.open_for_resume(run.path, **{**same, "rules_sha256": "0" * 64})
    with pytest.raises(ExecutionError, match="campaign digest abc"):
        RunDir.open_for_resume(run.path, campaign_digest="def")
    with pytest.raises(ExecutionError, match="not a run directory"):
        RunDir.open_for_resume(tmp_path / "nothing", campaign_digest="abc")


def test_status_lists_every_incomplete_rollout(run: RunDir) -> None:
    bad = RolloutResult(2, 102, RolloutStatus.TIMEOUT, error="rollout 2 (seed 102): timed out")
    path = run.write_status(planned=3, completed=2, incomplete=[bad], outcome="INCONCLUSIVE")
    doc = json.loads(path.read_text())
    assert doc["incomplete"] == [
        {"index": 2, "seed": 102, "status": "timeout", "reason": f"timeout: {bad.error}"}
    ]
    assert doc["outcome"] == "INCONCLUSIVE"


# -- one writer per run directory ---------------------------------------------------------

HOLD = """
import sys, time
from pathlib import Path
from harness.execution import RunDir
src = Path(sys.argv[1]) / "c.yaml"
src.write_text("name: demo\\n")
run = RunDir.create(Path(sys.argv[1]) / "run", campaign_source=src, campaign_digest="abc",
                    campaign_content={}, policy_sha256="p1", rules_source=src)
print("holding", flush=True)
time.sleep(120)
"""


@pytest.fixture
def holder(tmp_path: Path) -> Iterator[subprocess.Popen[bytes]]:
    """A real second process that created ``tmp_path/run`` and keeps writing it."""
    with subprocess.Popen(
        [sys.executable, "-c", HOLD, str(tmp_path)], stdout=subprocess.PIPE
    ) as proc:
        assert proc.stdout is not None
        assert proc.stdout.readline() == b"holding\n"
        yield proc
        proc.kill()


def test_a_run_directory_being_written_cannot_be_resumed_by_another_process(
    holder: subprocess.Popen[bytes], tmp_path: Path
) -> None:
    rules_sha = file_sha256(tmp_path / "c.yaml")
    with pytest.raises(
        ExecutionError, match=rf"being written by another process \(pid {holder.pid}"
    ):
        RunDir.open_for_resume(
            tmp_path / "run", campaign_digest="abc", policy_sha256="p1", rules_sha256=rules_sha
        )


def test_a_second_fresh_run_into_the_same_folder_is_refused_while_the_first_writes(
    holder: subprocess.Popen[bytes], tmp_path: Path
) -> None:
    with pytest.raises(ExecutionError, match="being written by another process"):
        RunDir.create(
            tmp_path / "run",
            campaign_source=None,
            campaign_digest="abc",
            campaign_content={},
            policy_sha256="p1",
        )


def test_a_writer_killed_with_sigkill_does_not_block_the_resume(
    holder: subprocess.Popen[bytes], tmp_path: Path
) -> None:
    holder.send_signal(signal.SIGKILL)
    holder.wait(timeout=10)
    rules_sha = file_sha256(tmp_path / "c.yaml")
    with RunDir.open_for_resume(
        tmp_path / "run", campaign_digest="abc", policy_sha256="p1", rules_sha256=rules_sha
    ) as resumed:
        assert resumed.path == tmp_path / "run"


# -- what resume keeps --------------------------------------------------------------------


def test_resume_removes_temporaries_and_traces_the_journal_does_not_vouch_for(
    run: RunDir,
) -> None:
    for task in TASKS[:2]:
        run.persist(result(task))
    traces = run.path / "traces"
    (traces / ".rollout-00002.parquet.0a1b2c3d4e5f.tmp").write_bytes(b"PAR1 half")
    (traces / "rollout-00002.parquet").write_bytes(b"written, never journaled")
    (run.path / ".status.json.0a1b2c3d4e5f.tmp").write_bytes(b"{")
    with (run.path / "journal.jsonl").open("a") as fh:
        fh.write('{"index": 2, "seed": 10')  # a line cut short by SIGKILL

    archived = run.archived(TASKS)
    removed = run.keep_only(archived)

    assert sorted(removed) == [
        ".status.json.0a1b2c3d4e5f.tmp",
        "traces/.rollout-00002.parquet.0a1b2c3d4e5f.tmp",
        "traces/rollout-00002.parquet",
    ]
    assert sorted(p.name for p in traces.iterdir()) == [
        "rollout-00000.parquet",
        "rollout-00001.parquet",
    ]
    lines = (run.path / "journal.jsonl").read_text().splitlines()
    assert [json.loads(line)["index"] for line in lines] == [0, 1]
    run.persist(result(TASKS[2]))  # appended on a line of its own, not onto the cut one
    assert set(run.archived(TASKS)) == {0, 1, 2}


def test_run_log_lines_are_stamped_in_utc_to_the_millisecond(run: RunDir) -> None:
    import re
    import time
    from datetime import UTC, datetime

    before = time.time()
    run.log("first")
    run.log("second")
    lines = (run.path / "run.log").read_text().splitlines()
    stamps = []
    for line, message in zip(lines, ("first", "second"), strict=True):
        found = re.fullmatch(r"(\d{4}-\d\d-\d\dT\d\d:\d\d:\d\d\.\d{3}Z) (.*)", line)
        assert found is not None, line
        assert found.group(2) == message
        stamps.append(datetime.strptime(found.group(1), "%Y-%m-%dT%H:%M:%S.%fZ"))
    at = [s.replace(tzinfo=UTC).timestamp() for s in stamps]
    assert before - 0.001 <= at[0] <= at[1] <= time.time()


# -- the run folder is the harness's own: nothing written through a link, no foreign folder ---


def test_a_new_run_starts_in_an_empty_folder_or_one_an_interrupted_start_left(
    tmp_path: Path,
) -> None:
    src = tmp_path / "c.yaml"
    src.write_text("name: demo\n")
    start = {"campaign_digest": "abc", "campaign_content": {}, "policy_sha256": "p1"}
    (tmp_path / "empty").mkdir()
    with RunDir.create(tmp_path / "empty", campaign_source=src, **start) as run:
        assert (run.path / "campaign.json").is_file()
    left = tmp_path / "left"
    (left / "traces").mkdir(parents=True)
    (left / ".lock").write_text("4242\n")
    (left / "campaign.yaml").write_text("name: demo\n")
    (left / ".campaign.json.0a1b2c3d4e5f.tmp").write_text("{")
    with RunDir.create(left, campaign_source=src, **start) as run:
        assert (run.path / "campaign.json").is_file()
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "report.html").write_text("mine")
    with pytest.raises(ExecutionError, match=r"not empty and holds no run \(it holds report"):
        RunDir.create(tmp_path / "mine", campaign_source=src, **start)
    assert os.listdir(tmp_path / "mine") == ["report.html"]


def test_a_link_planted_while_the_run_writes_is_never_written_through(
    run: RunDir, tmp_path: Path
) -> None:
    victim = tmp_path / "victim.txt"
    victim.write_text("the user's\n")
    (run.path / "run.log").symlink_to(victim)
    with pytest.raises(OSError, match="found a symbolic link"):
        run.log("a line")
    (run.path / "traces").rename(tmp_path / "elsewhere")
    (run.path / "traces").symlink_to(tmp_path / "elsewhere")
    with pytest.raises(OSError, match="found a symbolic link"):
        run.persist(result(TASKS[0]))
    assert victim.read_text() == "the user's\n"
    assert os.listdir(tmp_path / "elsewhere") == []


def test_a_journal_line_naming_a_file_outside_traces_vouches_for_nothing(run: RunDir) -> None:
    record = run.persist(result(TASKS[0]))
    (run.path / "elsewhere.parquet").write_bytes((run.path / record.file).read_bytes())
    moved = record.model_copy(update={"file": "traces/../elsewhere.parquet"})
    (run.path / "journal.jsonl").write_bytes(moved.line())
    assert run.archived(TASKS) == {}


def test_the_archived_trace_is_the_bytes_write_parquet_writes(run: RunDir, tmp_path: Path) -> None:
    from harness.traces import write_parquet

    record = run.persist(result(TASKS[1]))
    write_parquet(result(TASKS[1]).trace, tmp_path / "direct.parquet")  # type: ignore[arg-type]
    assert (run.path / record.file).read_bytes() == (tmp_path / "direct.parquet").read_bytes()
