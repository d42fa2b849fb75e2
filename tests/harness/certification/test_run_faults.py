"""Faults of the archive, reproduced for real: a SIGKILL mid-write, a second writer, a file
system that is or becomes read-only. Each run either decides an outcome or exits 2 saying why,
and what was archived survives for ``--resume``."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from harness.campaign import load_campaign
from harness.certification import reevaluate_run, run_campaign
from harness.cli import main
from harness.execution import InProcessExecutor
from harness.verdict import generate_keypair, verify_run_dir
from tests.harness.execution.conftest import write_campaign

pytestmark = pytest.mark.pybullet

REPO = Path(__file__).resolve().parents[3]


@pytest.fixture(scope="module")
def key(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return generate_keypair(tmp_path_factory.mktemp("keys")).private_path


def run_argv(campaign: Path, out: Path, key: Path, *extra: str) -> list[str]:
    argv = ["run", str(campaign), "--executor", "inprocess", "--out", str(out)]
    return [*argv, "--key", str(key), "--quiet", *extra]


def manifest(run_dir: Path) -> list[dict]:
    return json.loads((run_dir / "manifest.json").read_text())["traces"]


def wait_for(condition, what: str, timeout_s: float = 120.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not condition():
        if time.monotonic() > deadline:
            pytest.fail(f"timed out waiting for {what}")
        time.sleep(0.01)


#: Runs the CLI with the file writer hanging half way through its third trace's bytes.
HANG_IN_THIRD_WRITE = """
import os, sys, time
import harness._files as files
real, traces = files._write_all, []
def write_all(fd, data):
    if data[:4] == b"PAR1":
        traces.append(1)
        if len(traces) == 3:
            os.write(fd, data[: len(data) // 2])
            print("writing", flush=True)
            time.sleep(300)
    return real(fd, data)
files._write_all = write_all
from harness.cli import main
sys.exit(main(sys.argv[1:]))
"""


def test_a_run_killed_inside_a_trace_write_resumes_to_a_verdict_verify_accepts(
    tmp_path: Path, key: Path
) -> None:
    campaign = write_campaign(tmp_path)
    out = tmp_path / "run"
    argv = run_argv(campaign, out, key)
    with subprocess.Popen(
        [sys.executable, "-c", HANG_IN_THIRD_WRITE, *argv], cwd=REPO, stdout=subprocess.PIPE
    ) as proc:
        assert proc.stdout is not None
        assert proc.stdout.readline() == b"writing\n"
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)
    leftovers = [p.name for p in (out / "traces").iterdir() if p.name.endswith(".tmp")]
    assert len(leftovers) == 1, leftovers  # the fault as reported: a temporary left behind

    status = main([*run_argv(campaign, out, key), "--resume"])
    assert not [p for p in (out / "traces").iterdir() if p.name.endswith(".tmp")]
    assert "the journal does not vouch for it" in (out / "run.log").read_text()
    report = verify_run_dir(out, key, reevaluate=reevaluate_run)
    assert report.reasons == ()
    clean = run_campaign(
        load_campaign(campaign), executor=InProcessExecutor(), out_dir=tmp_path / "clean", key=key
    )
    assert status == clean.exit_status  # the resumed run decides what a clean one decides
    assert manifest(out) == manifest(clean.run_dir)


@pytest.fixture
def slow_run(tmp_path: Path, key: Path) -> Iterator[tuple[subprocess.Popen[bytes], Path, Path]]:
    """A real run (a slow policy) writing ``tmp_path/run``, started and two rollouts in."""
    campaign = write_campaign(tmp_path, policy="slow_seek_goal", rollouts=8, batch=1)
    out = tmp_path / "run"
    cmd = [sys.executable, "-m", "harness", *run_argv(campaign, out, key)]
    with subprocess.Popen(cmd, cwd=REPO, stderr=subprocess.PIPE, stdout=subprocess.DEVNULL) as p:
        journal = out / "journal.jsonl"
        wait_for(lambda: journal.exists() and len(journal.read_text().splitlines()) >= 1, "a trace")
        yield p, campaign, out
        p.kill()


def test_a_resume_while_another_process_writes_the_run_is_refused(
    slow_run: tuple[subprocess.Popen[bytes], Path, Path], key: Path, capsys
) -> None:
    proc, campaign, out = slow_run
    assert main([*run_argv(campaign, out, key), "--resume"]) == 2
    err = capsys.readouterr().err
    assert f"is being written by another process (pid {proc.pid}" in err
    assert main(run_argv(campaign, out, key)) == 2  # a second fresh run into the same --out
    assert "is being written by another process" in capsys.readouterr().err
    proc.wait(timeout=300)
    lines = (out / "journal.jsonl").read_text().splitlines()
    assert sorted(json.loads(line)["index"] for line in lines) == list(range(8))


@pytest.fixture
def mount_point(tmp_path: Path) -> Iterator[Path]:
    """A folder bind-mounted on itself, so a test can remount it read-only for real."""
    folder = tmp_path / "disk"
    folder.mkdir()
    done = subprocess.run(["mount", "--bind", str(folder), str(folder)], capture_output=True)
    if done.returncode != 0:
        pytest.skip(f"cannot bind-mount here: {done.stderr.decode().strip()}")
    yield folder
    subprocess.run(["umount", "-l", str(folder)], check=False)


def remount(folder: Path, mode: str) -> None:
    """Remount; a remount read-only fails (EBUSY) while a write is under way: try again."""
    for _ in range(500):
        done = subprocess.run(["mount", "-o", f"remount,bind,{mode}", str(folder)], check=False)
        if done.returncode == 0:
            return
        time.sleep(0.01)
    pytest.fail(f"cannot remount {folder} {mode}")


def test_an_out_on_a_read_only_file_system_exits_2_with_one_line(
    mount_point: Path, tmp_path: Path, key: Path, capsys
) -> None:
    campaign = write_campaign(tmp_path)
    remount(mount_point, "ro")
    assert main(run_argv(campaign, mount_point / "run", key)) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"rover-harness: error: {mount_point / 'run'}: cannot create the run directory: "
                   "Read-only file system"]  # fmt: skip


def test_an_out_that_is_a_file_exits_2_with_one_line(tmp_path: Path, key: Path, capsys) -> None:
    campaign = write_campaign(tmp_path)
    (tmp_path / "taken").write_text("a file")
    assert main(run_argv(campaign, tmp_path / "taken", key)) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1
    assert "cannot use it as a run directory: expected a folder, found a regular file" in err[0]
    assert (tmp_path / "taken").read_text() == "a file"


def test_a_disk_going_read_only_mid_run_exits_2_and_the_run_resumes_once_writable(
    mount_point: Path, tmp_path: Path, key: Path
) -> None:
    campaign = write_campaign(tmp_path, policy="slow_seek_goal", rollouts=8, batch=1)
    out = mount_point / "run"
    cmd = [sys.executable, "-m", "harness", *run_argv(campaign, out, key)]
    with subprocess.Popen(cmd, cwd=REPO, stderr=subprocess.PIPE, stdout=subprocess.DEVNULL) as p:
        journal = out / "journal.jsonl"
        wait_for(lambda: journal.exists() and len(journal.read_text().splitlines()) >= 2, "traces")
        remount(mount_point, "ro")
        _, err = p.communicate(timeout=300)
    assert p.returncode == 2
    lines = err.decode().strip().splitlines()
    assert len(lines) == 1, lines
    assert lines[0].startswith(f"rover-harness: error: cannot write the run directory {out}")
    assert "Read-only file system" in lines[0]
    assert "--resume continues once it is writable" in lines[0]
    assert not (out / "verdict.json").exists()
    kept = len(journal.read_text().splitlines())
    assert kept >= 2

    remount(mount_point, "rw")
    result = run_campaign(
        load_campaign(campaign), executor=InProcessExecutor(), out_dir=out, key=key, resume=True
    )
    assert result.ran == 8 - kept
    assert verify_run_dir(out, key, reevaluate=reevaluate_run).reasons == ()


def test_the_files_of_a_run_respect_the_umask(tmp_path: Path, key: Path) -> None:
    import stat

    campaign = write_campaign(tmp_path, rollouts=2)
    old = os.umask(0o027)
    try:
        run_campaign(
            load_campaign(campaign), executor=InProcessExecutor(), out_dir=tmp_path / "r", key=key
        )
    finally:
        os.umask(old)
    run = tmp_path / "r"
    files = ["verdict.json", "metrics.json", "manifest.json", "status.json", "campaign.json"]
    files += ["campaign.yaml", "rules.yaml", "traces/rollout-00000.parquet"]
    assert {f: oct(stat.S_IMODE((run / f).stat().st_mode)) for f in files} == dict.fromkeys(
        files, "0o640"
    )
