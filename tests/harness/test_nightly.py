"""Nightly certification: the ledger key, killed and failed nights, exit status, dry run, force."""

from __future__ import annotations

import hashlib
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import zipfile
from pathlib import Path
from typing import Any

import pytest

from harness.cli import main
from harness.errors import VerificationError
from harness.nightly import (
    CertificationKey,
    LedgerEntry,
    RequirementLine,
    read_ledger,
    regressions,
)
from harness.verdict import file_sha256, generate_keypair, load_public_key, verify_envelope
from tests.harness.cli.json_doc import read_document

ROOT = Path(__file__).resolve().parents[2]
CAMPAIGN = ROOT / "campaigns" / "turtlebot_cert.yaml"
SMALL = ["--set", "sampling.rollouts=2", "--set", "scenario.params.max_steps=30"]

pytestmark = [pytest.mark.pybullet, pytest.mark.train]


def new_checkpoint(path: Path, salt: int) -> None:
    """A checkpoint with bytes no other has: the post-reward model plus ``salt`` zero bytes
    after the zip (zip readers find the archive from its end record and ignore them)."""
    path.write_bytes((ROOT / "models" / "turtlebot3_post.zip").read_bytes() + b"\0" * salt)


class Night:
    """A checkpoint folder, a key, a ledger and the argv of one night over them."""

    def __init__(self, root: Path) -> None:
        self.root = root
        self.ckpts = root / "checkpoints"
        self.key = root / "key" / "rover.key"
        self.ledger = root / "runs" / "ledger.intoto.jsonl"
        self.rules = root / "rules.yaml"

    def argv(self, *extra: str) -> list[str]:
        argv = ["nightly", str(CAMPAIGN), "--checkpoints", str(self.ckpts)]
        argv += ["--ledger", str(self.ledger), "--out", str(self.root / "runs")]
        argv += ["--key", str(self.key), "--executor", "inprocess", *SMALL]
        return [*argv, "--set", f"specs.file={self.rules}", *extra]

    def entries(self) -> list[LedgerEntry]:
        return read_ledger(self.ledger, load_public_key(self.key))


@pytest.fixture(scope="module")
def first_night(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Two checkpoints certified once (both NOT_CERTIFIED with 2 rollouts), kept as a template."""
    root = tmp_path_factory.mktemp("night")
    night = Night(root)
    night.ckpts.mkdir()
    shutil.copy(ROOT / "models" / "turtlebot3_pre.zip", night.ckpts / "a_pre.zip")
    shutil.copy(ROOT / "models" / "turtlebot3_post.zip", night.ckpts / "b_post.zip")
    shutil.copy(ROOT / "specs" / "turtlebot3.yaml", night.rules)
    generate_keypair(night.key.parent)
    assert main(night.argv()) == 1
    return root


@pytest.fixture
def night(first_night: Path, tmp_path: Path) -> Night:
    """A copy of the first night's folder (paths inside the verdicts stay those of the template,
    which is fine: the ledger key names files by their bytes)."""
    copy = tmp_path / "night"
    shutil.copytree(first_night, copy)
    moved = Night(copy)
    moved.rules = first_night / "rules.yaml"  # the campaign's rule file is part of the key
    return moved


def test_a_checkpoint_is_certified_once_under_the_same_conditions(
    night: Night, capsys: pytest.CaptureFixture[str]
) -> None:
    entries = night.entries()
    assert [Path(e.policy).name for e in entries] == ["a_pre.zip", "b_post.zip"]
    assert all(e.key.code is not None for e in entries)
    capsys.readouterr()
    shutil.copy(night.ckpts / "a_pre.zip", night.ckpts / "c_copy.zip")  # same bytes, new name
    before = night.ledger.read_bytes()
    main(night.argv())
    out = capsys.readouterr().out
    assert night.ledger.read_bytes() == before
    assert "certifying" not in out
    assert out.count("(already in the ledger)") == 2


def test_two_not_certified_checkpoints_keep_the_night_failing_and_name_the_requirement(
    night: Night, capsys: pytest.CaptureFixture[str]
) -> None:
    status = main(night.argv())
    out = capsys.readouterr().out
    assert status == 1  # nothing new tonight, but the newest state is still NOT_CERTIFIED
    assert "'a_pre.zip' (sha256" in out
    assert "NOT_CERTIFIED (already in the ledger); ledger line 1: " in out
    assert "vs 0.5: failed" in out


def test_a_change_of_sample_size_or_rule_file_recertifies_every_checkpoint(
    first_night: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    copy = tmp_path / "night"
    shutil.copytree(first_night, copy)
    night = Night(copy)  # its own copy of the rule file, edited below
    # the copied rule file has the same bytes: only the campaign's path to it differs
    capsys.readouterr()
    main(night.argv("--set", "sampling.rollouts=3"))
    out = capsys.readouterr().out
    assert out.count("changed since ledger line") == 2, out
    assert len(night.entries()) == 4

    night.rules.write_text(night.rules.read_text().replace("Timed Completion", "Timed Finish"))
    main(night.argv("--set", "sampling.rollouts=3"))
    out = capsys.readouterr().out
    assert "changed since ledger line 3: rules" in out, out
    assert len(night.entries()) == 6


def test_a_change_of_code_recertifies(
    night: Night, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    import harness.provenance

    real = harness.provenance.code_identity()
    edited = real.model_copy(update={"digest": "0" * 64})
    monkeypatch.setattr(harness.provenance, "code_identity", lambda: edited)
    capsys.readouterr()
    main(night.argv("--dry-run"))
    out = capsys.readouterr().out
    assert out.count("would certify (changed since ledger line") == 2
    assert "code" in out


def test_dry_run_runs_nothing_and_force_certifies_again(
    night: Night, capsys: pytest.CaptureFixture[str]
) -> None:
    (night.ckpts / "b_post.zip").unlink()
    new_checkpoint(night.ckpts / "d_new.zip", 1)
    runs = sorted(p.name for p in (night.root / "runs").iterdir())
    capsys.readouterr()
    assert main(night.argv("--dry-run")) == 1  # a_pre is still NOT_CERTIFIED in the ledger
    out = capsys.readouterr().out
    assert "d_new.zip" in out
    assert "would certify (new checkpoint)" in out
    assert sorted(p.name for p in (night.root / "runs").iterdir()) == runs
    assert len(night.entries()) == 2

    assert main(night.argv("--force")) == 1
    out = capsys.readouterr().out
    assert "--force (ledger line 1 holds NOT_CERTIFIED)" in out
    stamped = [p.name for p in (night.root / "runs").glob("a_pre-*-*-20*Z")]
    assert len(stamped) == 1, stamped  # beside the earlier run, which is kept
    assert [Path(e.policy).name for e in night.entries()][2:] == ["a_pre.zip", "d_new.zip"]


def test_a_corrupt_checkpoint_is_an_error_and_the_others_are_still_certified(
    night: Night, capsys: pytest.CaptureFixture[str]
) -> None:
    (night.ckpts / "0_corrupt.zip").write_bytes(b"not a checkpoint")
    new_checkpoint(night.ckpts / "e_new.zip", 2)
    capsys.readouterr()
    status = main(night.argv())
    out = capsys.readouterr().out
    assert "'0_corrupt.zip' (sha256" in out
    assert "ERROR: " in out
    assert "expected a Stable-Baselines3 checkpoint" in out
    assert [Path(e.policy).name for e in night.entries()][2:] == ["e_new.zip"]
    assert not list((night.root / "runs").glob("0_corrupt-*"))  # refused before any folder
    assert status == 1  # NOT_CERTIFIED ones outrank the error; both are non-zero


#: A night in a child process, on a backend that holds at its first step while armed.
HOLDING_NIGHT = """
import sys
from harness.cli import main
from harness.registry import register_backend
register_backend("test/holds-once", "tests.harness.execution.flaky_backend:make_holding_env")
sys.exit(main(sys.argv[1:]))
"""


def test_a_night_killed_with_sigkill_is_resumed_by_the_next(
    night: Night, capsys: pytest.CaptureFixture[str]
) -> None:
    from harness.registry import register_backend, unregister_backend
    from tests.harness.execution import policies
    from tests.harness.execution.conftest import wait_until

    night.ckpts = night.root / "tonight"  # only the new checkpoint
    night.ckpts.mkdir()
    new_checkpoint(night.ckpts / "f_new.zip", 3)
    argv = night.argv("--set", "scenario.backend=test/holds-once")
    policies.arm("hold")
    held = policies.MARKERS / "held"
    held.unlink(missing_ok=True)
    with subprocess.Popen(
        [sys.executable, "-c", HOLDING_NIGHT, *argv],
        cwd=ROOT,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    ) as proc:
        wait_until(lambda: held.exists() or proc.poll() is not None, "the night's run holds")
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
    assert held.exists(), "the night ended before its first rollout step"
    (killed,) = (night.root / "runs").glob("f_new-*")
    assert not (killed / "verdict.json").exists()
    capsys.readouterr()
    register_backend(
        "test/holds-once", "tests.harness.execution.flaky_backend:make_holding_env", replace=True
    )
    try:
        main(argv)  # the marker is gone: this night's rollouts run through
    finally:
        unregister_backend("test/holds-once")
    out = capsys.readouterr().out
    assert f"resuming the run a previous night left in {killed}" in out
    assert "already holds a run" not in out
    assert (killed / "verdict.json").is_file()
    assert [Path(e.policy).name for e in night.entries()][2:] == ["f_new.zip"]


def test_a_run_folder_that_cannot_be_resumed_is_moved_aside_and_run_again(
    night: Night, capsys: pytest.CaptureFixture[str]
) -> None:
    new_checkpoint(night.ckpts / "g_new.zip", 4)
    capsys.readouterr()
    main(night.argv("--dry-run"))
    assert "g_new.zip" in capsys.readouterr().out
    # a night that died leaving a run folder with a broken campaign.json
    main(night.argv())
    run = next((night.root / "runs").glob("g_new-*"))
    lines = night.ledger.read_text().splitlines()
    night.ledger.write_text("\n".join(lines[:-1]) + "\n")  # as if it died before the append
    (run / "campaign.json").write_text("{ broken")
    capsys.readouterr()
    main(night.argv())
    out = capsys.readouterr().out
    assert "cannot resume" in out
    assert "starting again" in out
    assert (run / "verdict.json").is_file()
    assert list((night.root / "runs").glob("g_new-*.unusable-*"))
    assert [Path(e.policy).name for e in night.entries()][-1] == "g_new.zip"


def test_a_tampered_ledger_line_stops_the_job(
    night: Night, capsys: pytest.CaptureFixture[str]
) -> None:
    envelope = json.loads(night.ledger.read_text().splitlines()[0])
    envelope["payload"] = envelope["payload"][:-8] + "AAAAAAA="
    night.ledger.write_text(json.dumps(envelope) + "\n")
    with pytest.raises(VerificationError, match=r"ledger.intoto.jsonl:1: breaks the chain"):
        night.entries()
    capsys.readouterr()
    assert main(night.argv()) == 2
    assert "ledger.intoto.jsonl:1" in capsys.readouterr().err


# -- regressions (pure) -----------------------------------------------------------------------


def _entry(line: int, sha: str, k: int, status: str) -> LedgerEntry:
    req = RequirementLine("timed_completion", k, 20, 0.5, 0.95, 0.1, status)
    key = CertificationKey(sha, "c", "r", "code")
    return LedgerEntry(line, f"{sha}.zip", sha, "X", "cert", "d", key, None, (req,), "p")


def test_a_newer_checkpoint_doing_worse_than_its_predecessor_is_a_regression() -> None:
    found = regressions([_entry(1, "a", 18, "passed"), _entry(2, "b", 9, "failed")])
    assert len(found) == 1
    assert found[0].describe() == (
        "regression in 'cert' on timed_completion: 'b.zip' (line 2) 9/20 = 45.0%, its "
        "predecessor 'a.zip' (line 1) 18/20 = 90.0% (passed -> failed)"
    )
    assert regressions([_entry(1, "a", 9, "failed"), _entry(2, "b", 18, "passed")]) == []
    assert regressions([_entry(1, "a", 9, "failed"), _entry(2, "a", 8, "failed")]) == []


HOLD_LOCK = """
import fcntl, os, sys, time
fd = os.open(sys.argv[1], os.O_RDONLY)
fcntl.flock(fd, fcntl.LOCK_EX)
print("held", flush=True)
time.sleep(120)
"""


def only_b_post_in_the_ledger(night: Night) -> None:
    """A ledger a_pre's verdict never reached: a new chain of b_post's verdict alone (dropping
    a line of the night's ledger would break its chain)."""
    from harness.nightly import append_to_ledger
    from harness.verdict import load_private_key

    night.ledger.unlink()
    b_post = next((night.root / "runs").glob("b_post-*")) / "verdict.json"
    append_to_ledger(night.ledger, b_post, load_private_key(night.key))


def test_a_run_folder_another_process_writes_is_an_error_for_that_checkpoint_only(
    night: Night, capsys: pytest.CaptureFixture[str]
) -> None:
    only_b_post_in_the_ledger(night)
    run = next((night.root / "runs").glob("a_pre-*"))
    with subprocess.Popen(
        [sys.executable, "-c", HOLD_LOCK, str(run / ".lock")], stdout=subprocess.PIPE
    ) as holder:
        assert holder.stdout is not None
        assert holder.stdout.readline() == b"held\n"
        capsys.readouterr()
        status = main(night.argv())
        holder.kill()
    out = capsys.readouterr().out
    assert "'a_pre.zip' (sha256 b86dd08b24ba): ERROR: " in out
    assert "is being written by another process" in out
    assert "'b_post.zip' (sha256" in out
    assert status == 1  # b_post is still NOT_CERTIFIED in the ledger


def _certify_new(night: Night, make: Any, announce: Any) -> list[Any]:
    """``certify_new`` over the night's folder with the small campaign (``Night.argv``'s)."""
    from harness.nightly import certify_new

    return certify_new(
        CAMPAIGN,
        night.ckpts,
        ledger=night.ledger,
        out_root=night.root / "runs",
        key=night.key,
        overrides=(*SMALL[1::2], f"specs.file={night.rules}"),
        make_executor=make,
        announce=announce,
    )


def test_a_checkpoint_whose_run_failed_for_the_executor_leaves_the_next_a_new_executor(
    night: Night,
) -> None:
    from harness.execution import InProcessExecutor

    only_b_post_in_the_ledger(night)
    new_checkpoint(night.ckpts / "e_new.zip", 3)
    run = next((night.root / "runs").glob("a_pre-*"))
    made: list[InProcessExecutor] = []

    def make(campaign: object) -> InProcessExecutor:
        made.append(InProcessExecutor())
        return made[-1]

    with subprocess.Popen(
        [sys.executable, "-c", HOLD_LOCK, str(run / ".lock")], stdout=subprocess.PIPE
    ) as holder:
        assert holder.stdout is not None
        assert holder.stdout.readline() == b"held\n"
        results = _certify_new(night, make, lambda line: None)
        holder.kill()
    states = {r.checkpoint.name: r.state.name for r in results}
    assert states == {
        "a_pre.zip": "ERROR",
        "b_post.zip": "ALREADY_IN_LEDGER",
        "e_new.zip": "RUN_TONIGHT",
    }
    assert len(made) == 2  # a_pre's failed run (ExecutionError) dropped the night's executor


def test_a_campaign_error_stops_the_whole_night(
    night: Night, capsys: pytest.CaptureFixture[str]
) -> None:
    capsys.readouterr()
    assert main(night.argv("--set", "scenario.params.layout=stage9")) == 2
    assert "unknown layout" in capsys.readouterr().err


# -- on Ray: one instance for the night ---------------------------------------------------------

_READY = re.compile(r"worker \d+ ready \(pid (\d+), node ([0-9a-f]+)[;)]")


def _workers(run_dir: Path) -> tuple[set[str], set[str]]:
    """The worker pids and Ray node ids a run's log names."""
    found = _READY.findall((run_dir / "run.log").read_text())
    return {pid for pid, _ in found}, {node for _, node in found}


def _run_folders(night: Night) -> dict[str, Path]:
    """The night's run folders by checkpoint stem (not its copies of the checkpoints)."""
    return {
        p.name.split("-")[0]: p
        for p in (night.root / "runs").iterdir()
        if p.is_dir() and p.name != "checkpoints"
    }


def _ray_night(root: Path) -> Night:
    night = Night(root)
    night.ckpts.mkdir()
    shutil.copy(ROOT / "specs" / "turtlebot3.yaml", night.rules)
    generate_keypair(night.key.parent)
    return night


def _broken(path: Path) -> None:
    """A checkpoint the driver's checks accept (an SB3 zip naming PPO) whose weights a worker
    cannot load: only the warm workers find out."""
    with (
        zipfile.ZipFile(ROOT / "models" / "turtlebot3_pre.zip") as src,
        zipfile.ZipFile(path, "w") as dst,
    ):
        for info in src.infolist():
            dst.writestr(info, b"junk" if info.filename == "policy.pth" else src.read(info))


@pytest.mark.ray
@pytest.mark.slow
def test_on_ray_the_night_keeps_one_instance_and_a_checkpoint_no_worker_loads_leaves_none_behind(
    tmp_path: Path, capfd: pytest.CaptureFixture[str]
) -> None:
    night = _ray_night(tmp_path)
    _broken(night.ckpts / "0_broken.zip")  # new workers fail to start on it
    shutil.copy(ROOT / "models" / "turtlebot3_pre.zip", night.ckpts / "a_pre.zip")
    _broken(night.ckpts / "b_broken.zip")  # kept workers fail to load it
    (night.ckpts / "b_broken.zip").write_bytes((night.ckpts / "b_broken.zip").read_bytes() + b"\0")
    new_checkpoint(night.ckpts / "c_post.zip", 1)
    argv = [a if a != "inprocess" else "ray" for a in night.argv("--workers", "2")]
    capfd.readouterr()
    assert main(argv) == 1
    out, err = capfd.readouterr()
    # each broken checkpoint's error is its own, and the next one is not given it
    assert "'0_broken.zip' (sha256" in out
    assert "'b_broken.zip' (sha256" in out
    assert out.count("could not load as PPO") == 2
    assert "Unhandled error" not in out + err  # Ray is not left an unread failure to print
    assert [Path(e.policy).name for e in night.entries()] == ["a_pre.zip", "c_post.zip"]
    runs = _run_folders(night)
    a_pids, a_nodes = _workers(runs["a_pre"])
    c_pids, c_nodes = _workers(runs["c_post"])
    # one Ray instance served the night (started once, in the first run)
    assert a_nodes == c_nodes
    assert len(a_nodes) == 1
    assert a_pids
    assert c_pids
    assert sorted(runs) == ["a_pre", "c_post"]  # the broken ones were refused before a folder
    assert "started a local Ray instance" in (runs["a_pre"] / "run.log").read_text()
    assert "started a local Ray instance" not in (runs["c_post"] / "run.log").read_text()


@pytest.mark.ray
@pytest.mark.slow
def test_on_ray_the_workers_of_one_checkpoint_load_the_next(tmp_path: Path) -> None:
    night = _ray_night(tmp_path)
    shutil.copy(ROOT / "models" / "turtlebot3_pre.zip", night.ckpts / "a_pre.zip")
    new_checkpoint(night.ckpts / "b_post.zip", 1)
    argv = [a if a != "inprocess" else "ray" for a in night.argv("--workers", "2")]
    assert main(argv) == 1
    runs = _run_folders(night)
    a_pids, a_nodes = _workers(runs["a_pre"])
    b_pids, b_nodes = _workers(runs["b_post"])
    assert a_nodes == b_nodes
    assert a_pids
    assert b_pids <= a_pids
    assert "kept from the run before" in (runs["b_post"] / "run.log").read_text()
    assert "started a local Ray instance" not in (runs["b_post"] / "run.log").read_text()


def _kill_raylet() -> list[int]:
    """SIGKILL the raylet of the Ray instance this process started, and return once Ray
    reports its node dead (as the night, through Ray's public API, finds out)."""
    import ray

    from tests.harness.execution.conftest import wait_until

    killed = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            argv = (entry / "cmdline").read_bytes().split(b"\0")
            stat = (entry / "stat").read_text()
        except OSError:
            continue
        ppid = int(stat[stat.rindex(")") + 2 :].split()[1])
        if ppid == os.getpid() and argv[0].endswith(b"/raylet/raylet"):
            os.kill(int(entry.name), signal.SIGKILL)
            killed.append(int(entry.name))
    if killed:
        wait_until(lambda: not any(n["Alive"] for n in ray.nodes()), "Ray reports the node dead")
    return killed


@pytest.mark.ray
@pytest.mark.slow
def test_a_night_whose_ray_instance_died_between_checkpoints_starts_a_new_one(
    tmp_path: Path,
) -> None:
    from harness.certification import make_executor

    night = _ray_night(tmp_path)
    shutil.copy(ROOT / "models" / "turtlebot3_pre.zip", night.ckpts / "a_pre.zip")
    new_checkpoint(night.ckpts / "b_post.zip", 1)
    killed: list[int] = []

    def announce(line: str) -> None:
        if line.startswith("  'a_pre.zip'"):
            killed.extend(_kill_raylet())

    results = _certify_new(night, lambda c: make_executor(c, "ray", workers=2), announce)
    assert len(killed) == 1
    assert [r.state.name for r in results] == ["RUN_TONIGHT", "RUN_TONIGHT"]
    runs = _run_folders(night)
    assert _workers(runs["a_pre"])[1] != _workers(runs["b_post"])[1]
    log = (runs["b_post"] / "run.log").read_text()
    assert "the local Ray instance lost its node (raylet); starting a new one" in log
    assert "started a local Ray instance" in log


@pytest.mark.parametrize(
    ("order", "expected"),
    [
        ("natural", ["step_900", "step_9000", "step_10000", "turtlebot3_post", "turtlebot3_pre"]),
        ("name", ["step_10000", "step_900", "step_9000", "turtlebot3_post", "turtlebot3_pre"]),
        ("mtime", ["turtlebot3_pre", "step_10000", "step_900", "turtlebot3_post", "step_9000"]),
    ],
)
def test_checkpoints_run_in_the_order_asked_and_the_night_says_which(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], order: str, expected: list[str]
) -> None:
    """The ledger's order is what a regression is measured against: ``step_9000`` must not run
    after ``step_10000``, and the night names the order it used."""
    night = Night(tmp_path)
    night.ckpts.mkdir()
    shutil.copy(ROOT / "specs" / "turtlebot3.yaml", night.rules)
    generate_keypair(night.key.parent)
    made = ["turtlebot3_pre", "step_10000", "step_900", "turtlebot3_post", "step_9000"]
    for when, stem in enumerate(made):  # made in this order: the mtime order
        path = night.ckpts / f"{stem}.zip"
        path.write_bytes(stem.encode())
        os.utime(path, ns=(10**18 + when * 10**9,) * 2)
    capsys.readouterr()
    main(night.argv("--dry-run", "--order", order))
    out = capsys.readouterr().out
    assert f"5 checkpoints in {night.ckpts}, in {order} order" in out
    shown = [line.split("'")[1].removesuffix(".zip") for line in out.splitlines()[1:]]
    assert shown == expected


def test_a_night_with_relative_folders_certifies_the_checkpoint_it_staged(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """``--out runs/nightly`` (the default, relative to the current folder) stages the
    checkpoint there; the campaign's folder is elsewhere, and the run still finds it."""
    night = Night(tmp_path)
    night.ckpts.mkdir()
    shutil.copy(ROOT / "models" / "turtlebot3_pre.zip", night.ckpts / "step_1.zip")
    shutil.copy(ROOT / "specs" / "turtlebot3.yaml", night.rules)
    generate_keypair(night.key.parent)
    monkeypatch.chdir(tmp_path)
    argv = ["nightly", str(CAMPAIGN), "--checkpoints", "checkpoints", "--key", "key/rover.key"]
    argv += ["--executor", "inprocess", *SMALL, "--set", f"specs.file={night.rules}"]
    assert main(argv) == 1  # NOT_CERTIFIED with 2 rollouts, not an error
    assert "step_1.zip" in capsys.readouterr().out
    (entry,) = read_ledger(
        tmp_path / "runs/nightly/certifications.intoto.jsonl", load_public_key(night.key)
    )
    assert entry.policy_sha256 == file_sha256(night.ckpts / "step_1.zip")


def test_the_ledger_key_holds_the_env_code_of_a_backend_outside_the_harness(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """A night re-certifies a checkpoint whose env changed; the harness's own backends keep
    the key (and the run folder names) they had."""
    from dataclasses import replace

    from harness.campaign import load_campaign
    from harness.nightly import _key_of
    from harness.policy import package_digest

    src = ROOT / "examples" / "own_env" / "src"
    monkeypatch.syspath_prepend(str(src))
    cart = _key_of(load_campaign(ROOT / "examples/own_env/campaigns/cart_sb3.yaml"), "a", "c")
    assert cart.env == package_digest(src / "cart_env")
    edited = replace(cart, env="0" * 64)
    assert edited.differences(cart) == ["env"]
    assert edited.short() != cart.short()
    own = _key_of(load_campaign(CAMPAIGN), "a", "c")
    assert own.env is None
    four = "\n".join((own.policy_sha256, own.campaign, own.rules_sha256, "c"))
    assert own.short() == hashlib.sha256(four.encode()).hexdigest()[:8]


def test_json_says_what_the_night_did_and_would_do_with_each_checkpoint(
    night: Night, capsys: pytest.CaptureFixture[str]
) -> None:
    new_checkpoint(night.ckpts / "c_new.zip", 3)
    capsys.readouterr()
    status = main(night.argv("--dry-run", "--json"))
    captured = capsys.readouterr()
    dry = read_document(captured.out, "nightly", status)
    assert status == 1  # a_pre and b_post are NOT_CERTIFIED in the ledger
    assert f"3 checkpoints in {night.ckpts}, in natural order" in captured.err
    assert (dry["order"], dry["dry_run"], dry["ledger"]) == ("natural", True, str(night.ledger))
    would = dry["checkpoints"][2]
    assert (would["name"], would["state"], would["detail"]) == (
        "c_new.zip", "would_certify", "new checkpoint",
    )  # fmt: skip
    assert (would["outcome"], would["run_dir"], would["ledger_line"]) == (None, None, None)
    assert len(night.entries()) == 2

    status = main(night.argv("--json"))
    captured = capsys.readouterr()
    doc = read_document(captured.out, "nightly", status)
    assert status == 1
    assert "certifying 'c_new.zip'" in captured.err
    entries = night.entries()
    got = doc["checkpoints"]
    assert [c["name"] for c in got] == ["a_pre.zip", "b_post.zip", "c_new.zip"]
    assert [c["state"] for c in got] == ["already_in_ledger", "already_in_ledger", "run_tonight"]
    assert [c["ledger_line"] for c in got] == [e.line for e in entries] == [1, 2, 3]
    assert [c["outcome"] for c in got] == [e.outcome for e in entries]
    assert [c["sha256"] for c in got] == [e.policy_sha256 for e in entries]
    assert [c["sha256"] for c in got] == [file_sha256(Path(c["path"])) for c in got]
    assert [c["run_dir"] is None for c in got] == [True, True, False]
    verdict = verify_envelope(Path(got[2]["run_dir"]) / "verdict.json", load_public_key(night.key))
    assert verdict.outcome.name == got[2]["outcome"] == "NOT_CERTIFIED"
    assert got[0]["detail"].startswith("ledger line 1: ")


def test_json_of_a_night_of_refused_files_exits_2_and_of_none_exits_0(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    night = Night(tmp_path)
    night.ckpts.mkdir()
    shutil.copy(ROOT / "specs" / "turtlebot3.yaml", night.rules)
    generate_keypair(night.key.parent)
    (night.ckpts / "link.zip").symlink_to(ROOT / "models" / "turtlebot3_pre.zip")
    (night.ckpts / os.fsdecode(b"bad\xff.zip")).write_bytes(b"never read")
    status = main(night.argv("--json"))
    doc = read_document(capsys.readouterr().out, "nightly", status)
    assert status == 2
    got = {c["name"]: c for c in doc["checkpoints"]}
    assert sorted(got) == ["bad\\xff.zip", "link.zip"]
    assert all(c["state"] == "error" and c["sha256"] is None for c in got.values())
    assert "symbolic link" in got["link.zip"]["detail"]
    assert "not UTF-8" in got["bad\\xff.zip"]["detail"]
    assert not night.ledger.exists()

    for path in night.ckpts.iterdir():
        path.unlink()
    status = main(night.argv("--json"))
    doc = read_document(capsys.readouterr().out, "nightly", status)
    assert (status, doc["checkpoints"]) == (0, [])


def test_json_of_a_night_that_cannot_start_prints_nothing_on_stdout(
    night: Night, capsys: pytest.CaptureFixture[str]
) -> None:
    shutil.rmtree(night.ckpts)
    assert main(night.argv("--json")) == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    assert "--checkpoints: expected a folder" in captured.err
