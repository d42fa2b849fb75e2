"""Files attached to a trace (a real robot's rosbag2): carried with the result, archived beside
the trace, journaled, resumed whole or not at all."""

from __future__ import annotations

import hashlib
import json
import shutil
import subprocess
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from harness._runfolder import RunFolder
from harness.errors import AttachmentError
from harness.execution import (
    PolicySource,
    RolloutResult,
    RolloutRunner,
    RolloutStatus,
    RolloutTask,
    RunDir,
    WorkerConfig,
    cut_units,
)
from harness.execution._attachments import folder_digest, split_meta, write_attachment
from harness.registry import register_backend, unregister_backend
from harness.traces import Trace, read_parquet

FILES = {"metadata.yaml": b"rosbag2_bagfile_information: {}\n", "x.mcap": b"\x89MCAP0\r\n" * 50}


class _Zero:
    def reset(self, seed: object) -> None:
        del seed

    def predict(self, obs: np.ndarray) -> np.ndarray:
        return np.zeros(len(obs), dtype=np.int64)


def attached_result(task: RolloutTask, files: dict[str, bytes] = FILES) -> RolloutResult:
    meta, attached = split_meta(task.trace_id, {"blob": files, "transport": "test"})
    trace = Trace(task.trace_id, {"x": [0.0, float(task.index)]}, dt=0.1, meta=meta)
    return RolloutResult(task.index, task.seed, RolloutStatus.OK, trace=trace, attached=attached)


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
    ) as created:
        yield created


def test_the_folder_digest_is_what_sha256sum_prints_hashed(tmp_path: Path) -> None:
    for name, data in FILES.items():
        (tmp_path / name).write_bytes(data)
    shell = subprocess.run(
        "LC_ALL=C sha256sum -- * | sha256sum",
        shell=True,
        cwd=tmp_path,
        capture_output=True,
        text=True,
        check=True,
    )
    digests = {n: hashlib.sha256(d).hexdigest() for n, d in FILES.items()}
    assert shell.stdout.split()[0] == folder_digest(digests)


def test_split_meta_puts_the_folder_path_and_digests_in_the_meta() -> None:
    meta, attached = split_meta("rollout-00004", {"blob": FILES, "n": 3, "skip": {"a": 1}})
    assert attached == {"blob": FILES}
    assert meta["n"] == 3
    assert "skip" not in meta
    assert meta["attachments"] == "blob"
    assert meta["blob"] == "traces/rollout-00004.blob"
    files = json.loads(str(meta["blob_files"]))
    assert files == {n: hashlib.sha256(d).hexdigest() for n, d in FILES.items()}
    assert meta["blob_sha256"] == folder_digest(files)


@pytest.mark.parametrize(
    ("meta", "fragment"),
    [
        ({"blob": {"../escape": b"x"}}, "plain file name"),
        ({"blob": {"sub/dir": b"x"}}, "plain file name"),
        ({"blob": {".x.0a1b2c3d4e5f.tmp": b"x"}}, "plain file name"),
        ({"Bag": {"a": b"x"}}, "lower-case name"),
        ({"parquet": {"a": b"x"}}, "other than"),
    ],
)
def test_unarchivable_attachments_are_refused_by_name(meta: dict, fragment: str) -> None:
    with pytest.raises(AttachmentError, match=fragment):
        split_meta("rollout-00000", meta)


def test_an_attached_folder_is_archived_journaled_and_listed(run: RunDir) -> None:
    task = RolloutTask(2, 12)
    record = run.persist(attached_result(task))
    folder = run.path / "traces/rollout-00002.blob"
    assert {p.name: p.read_bytes() for p in folder.iterdir()} == FILES
    [(kind, att)] = record.attachments.items()
    assert (kind, att.path) == ("blob", "traces/rollout-00002.blob")
    trace = read_parquet(run.path / record.file)
    assert trace.meta["blob_sha256"] == att.sha256
    assert set(run.archived([task])) == {2}
    entry = json.loads((run.path / "journal.jsonl").read_text())
    assert entry["attachments"]["blob"]["files"] == att.files
    run.write_manifest([record])
    manifest = json.loads((run.path / "manifest.json").read_text())
    assert manifest["traces"][0]["attachments"] == {"blob": att.model_dump()}


def test_bytes_changed_on_the_way_are_refused(run: RunDir) -> None:
    result = attached_result(RolloutTask(0, 10))
    assert result.trace is not None
    bad = RolloutResult(
        0,
        10,
        RolloutStatus.OK,
        trace=result.trace,
        attached={"blob": {"metadata.yaml": FILES["metadata.yaml"], "x.mcap": b"other"}},
    )
    with pytest.raises(AttachmentError, match="changed on the way"):
        run.persist(bad)
    lost = RolloutResult(0, 10, RolloutStatus.OK, trace=result.trace)
    with pytest.raises(ValueError, match="attachments"):
        run.persist(lost)
    assert not (run.path / "journal.jsonl").exists()


def test_resume_removes_half_copied_and_changed_folders_whole(run: RunDir) -> None:
    tasks = [RolloutTask(i, 10 + i) for i in range(3)]
    for task in tasks[:2]:
        run.persist(attached_result(task))
    traces = run.path / "traces"
    # rollout 2 killed mid-copy: one file of its folder written, no trace, no journal line
    (traces / "rollout-00002.blob").mkdir()
    (traces / "rollout-00002.blob/metadata.yaml").write_bytes(FILES["metadata.yaml"])
    (traces / "rollout-00002.blob/.x.mcap.0a1b2c3d4e5f.tmp").write_bytes(b"half")
    # rollout 1's bag changed after it was journaled: that rollout is no longer vouched for
    (traces / "rollout-00001.blob/x.mcap").write_bytes(b"edited")
    archived = run.archived(tasks)
    assert set(archived) == {0}
    removed = run.keep_only(archived)
    assert sorted(removed) == [
        "traces/rollout-00001.blob",
        "traces/rollout-00001.parquet",
        "traces/rollout-00002.blob",
    ]
    assert sorted(p.name for p in traces.iterdir()) == [
        "rollout-00000.blob",
        "rollout-00000.parquet",
    ]
    for task in tasks[1:]:
        run.persist(attached_result(task))
    assert set(run.archived(tasks)) == {0, 1, 2}


def test_a_stale_folder_of_an_earlier_attempt_is_replaced(run: RunDir) -> None:
    stale = run.path / "traces/rollout-00000.blob"
    stale.mkdir(parents=True)
    (stale / "old.mcap").write_bytes(b"from a crashed attempt")
    run.persist(attached_result(RolloutTask(0, 10)))
    assert sorted(p.name for p in stale.iterdir()) == sorted(FILES)


def test_resume_of_a_run_directory_called_traces_keeps_its_files(tmp_path: Path) -> None:
    src = tmp_path / "c.yaml"
    src.write_text("name: demo\n")
    folder = tmp_path / "traces"
    with RunDir.create(
        folder, campaign_source=src, campaign_digest="abc", campaign_content={}, policy_sha256="p"
    ) as run:
        run.persist(attached_result(RolloutTask(0, 10)))
        run.keep_only(run.archived([RolloutTask(0, 10)]))
    assert (folder / "campaign.json").is_file()
    assert (folder / "campaign.yaml").is_file()


def test_write_attachment_refuses_files_the_trace_does_not_list(tmp_path: Path) -> None:
    meta, _ = split_meta("rollout-00000", {"blob": FILES})
    from harness.execution._attachments import attachments_of

    [att] = attachments_of(meta, "test").values()
    with pytest.raises(AttachmentError, match="are not the"), RunFolder.open(tmp_path) as folder:
        write_attachment(folder, att, {"metadata.yaml": FILES["metadata.yaml"]})


def test_the_runner_carries_attached_bytes_and_vouches_for_them_in_the_meta() -> None:
    register_backend("test/attach", "tests.harness.execution.attach_backend:make_env", replace=True)
    try:
        cfg = WorkerConfig("test/attach", {}, PolicySource("callable"), batch=2)
        runner = RolloutRunner(cfg, policy=_Zero())
        tasks = [RolloutTask(0, 5), RolloutTask(1, 6)]
        results = runner.run(cut_units(tasks, 2)[0])
        runner.close()
        bad_cfg = WorkerConfig("test/attach", {"name": "../x"}, PolicySource("callable"), batch=1)
        bad = RolloutRunner(bad_cfg, policy=_Zero())
        [refused] = bad.run(cut_units(tasks[:1], 1)[0])
        bad.close()
    finally:
        unregister_backend("test/attach")
    for r in results:
        assert r.complete
        assert r.trace is not None
        blob = r.attached["blob"]
        assert blob["metadata.yaml"] == b"seed: %d\n" % r.seed
        assert r.trace.meta["blob"] == f"traces/{r.trace.trace_id}.blob"
        assert r.trace.meta["note"] == "kept"
        assert "ignored" not in r.trace.meta
        files = json.loads(str(r.trace.meta["blob_files"]))
        assert files == {n: hashlib.sha256(b).hexdigest() for n, b in blob.items()}
    assert refused.status is RolloutStatus.ERROR
    assert refused.error is not None
    assert "rollout 0 (seed 5)" in refused.error
    assert "cannot be archived" in refused.error
    assert "plain file name" in refused.error


def test_verify_checks_each_attached_file(tmp_path: Path) -> None:
    """Tampering with files only (the manifest intact) is found by verify's file checks."""
    from harness.execution import check_attachments

    run_dir = tmp_path / "run"
    src = tmp_path / "c.yaml"
    src.write_text("name: demo\n")
    with RunDir.create(
        run_dir, campaign_source=src, campaign_digest="a", campaign_content={}, policy_sha256="p"
    ) as run:
        record = run.persist(attached_result(RolloutTask(0, 10)))
        run.write_manifest([record])
    manifest = json.loads((run_dir / "manifest.json").read_text())
    run_folder = RunFolder.open(run_dir)
    ok, names = check_attachments(run_folder, manifest, ["rollout-00000"], "m")
    assert (ok, names) == ([], {"rollout-00000.blob"})
    folder = run_dir / "traces/rollout-00000.blob"
    (folder / "x.mcap").write_bytes(b"tampered")
    (folder / "extra.txt").write_text("hi")
    reasons, _ = check_attachments(run_folder, manifest, ["rollout-00000"], "m")
    assert any("x.mcap: attached file changed" in r for r in reasons), reasons
    assert any("not listed in the manifest: extra.txt" in r for r in reasons), reasons
    unsigned, _ = check_attachments(run_folder, manifest, [], "m")
    assert any("which the verdict lacks" in r for r in unsigned), unsigned
    shutil.rmtree(folder)
    missing, _ = check_attachments(run_folder, manifest, ["rollout-00000"], "m")
    assert any("is missing" in r for r in missing), missing
    run_folder.close()
