"""Nightly certification: the checkpoint folder is the vendor's. Hostile file names, names that
are not UTF-8, symbolic links out of the folder."""

from __future__ import annotations

import ast
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from harness.cli import main
from harness.nightly import shown_name
from harness.verdict import file_sha256, generate_keypair, load_public_key, verify_run_dir
from tests.harness.test_nightly import CAMPAIGN, ROOT, SMALL, Night

pytestmark = [pytest.mark.pybullet, pytest.mark.train]

#: Names YAML text would read as something else (a comment, a mapping, quoting, a second line, a
#: flow mapping, a sequence), each a copy of the pre model; ``x.zip`` beside them is the post
#: model, the file the first name's text used to certify instead.
HOSTILE = [
    "x.zip #.zip",
    "a: b.zip",
    "it's.zip",
    'say "hi".zip',
    "two\nlines.zip",
    "{ flow.zip",
    "-lead.zip",
    "- item.zip",
]
NOT_UTF8 = os.fsdecode(b"bad\xff.zip")


def _night(root: Path) -> Night:
    night = Night(root)
    night.ckpts.mkdir(parents=True)
    shutil.copy(ROOT / "specs" / "turtlebot3.yaml", night.rules)
    generate_keypair(night.key.parent)
    return night


def _run_folders(night: Night) -> list[Path]:
    runs = night.root / "runs"
    return [p for p in runs.glob("*") if p.is_dir() and p.name != "checkpoints"]


def test_hostile_names_certify_the_file_named_and_line_ledger_and_statement_agree(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    night = _night(tmp_path)
    pre = (ROOT / "models" / "turtlebot3_pre.zip").read_bytes()
    for salt, name in enumerate(HOSTILE):
        (night.ckpts / name).write_bytes(pre + b"\0" * salt)  # each its own sha256
    shutil.copy(ROOT / "models" / "turtlebot3_post.zip", night.ckpts / "x.zip")
    (night.ckpts / NOT_UTF8).write_bytes(pre + b"\0" * 99)
    expected = {name: file_sha256(night.ckpts / name) for name in [*HOSTILE, "x.zip"]}
    assert len(set(expected.values())) == len(expected)
    capsys.readouterr()

    assert main(night.argv()) == 1  # all NOT_CERTIFIED with 2 rollouts; the refusal is an error
    out = capsys.readouterr().out

    # the night's lines: one per checkpoint, the name a literal that reads back as the file name
    lines = out.splitlines()
    assert all(
        line.startswith(("  '", '  "', "  b'", "certifying ", "0 verdicts")) for line in lines
    )
    for name, sha256 in expected.items():
        head = f"  {shown_name(name)} (sha256 {sha256[:12]}): NOT_CERTIFIED (run tonight)"
        (line,) = [line for line in lines if line.startswith(head)]
        assert ast.literal_eval(line.split(" (sha256 ")[0].strip()) == name
    (refused,) = [line for line in lines if line.startswith("  b'")]
    assert refused.startswith(r"  b'bad\xff.zip': ERROR: the file name is not UTF-8")

    # the ledger: exactly these files, by name and sha256
    entries = night.entries()
    assert sorted((e.policy, e.policy_sha256) for e in entries) == sorted(expected.items())

    # each statement: its subject and policy record, and the file its campaign ran, are the one
    # checkpoint; it verifies (the override recording policy.path reads back as that path)
    public = load_public_key(night.key.with_suffix(".pub"))
    folders = _run_folders(night)
    assert len(folders) == len(expected)
    for folder in folders:
        checked = verify_run_dir(folder, public)
        assert checked.ok, checked.reasons
        assert checked.statement is not None
        p = checked.statement.predicate
        ((name, sha256),) = [(s.name, s.sha256) for s in checked.statement.subjects]
        assert expected[name] == sha256
        assert (p.policy.name, p.policy.digest.sha256) == (name, sha256)
        ran = Path(p.campaign.content["policy"]["path"])
        assert ran == night.root / "runs" / "checkpoints" / sha256 / name
        assert file_sha256(ran) == sha256
        assert not ran.is_symlink()
    assert all(re.fullmatch(r"[A-Za-z0-9._+-]+", folder.name) for folder in folders)

    # the ledger's own listing quotes the names as the night does
    main(["ledger", "list", str(night.ledger), "--key", str(night.key.with_suffix(".pub"))])
    listed = capsys.readouterr().out
    for name, sha256 in expected.items():
        assert f"  {shown_name(name)} ({sha256[:12]})  NOT_CERTIFIED" in listed


def test_a_name_that_is_not_utf8_is_refused_and_printed_as_its_bytes(tmp_path: Path) -> None:
    night = _night(tmp_path)
    shutil.copy(ROOT / "models" / "turtlebot3_pre.zip", night.ckpts / NOT_UTF8)
    env = {**os.environ, "PYTHONPATH": str(ROOT), "PYTHONIOENCODING": "utf-8"}
    done = subprocess.run(
        [sys.executable, "-m", "harness", *night.argv("--dry-run")],
        cwd=ROOT,
        env=env,
        capture_output=True,
        check=False,
    )
    assert done.returncode == 2, done.stderr
    assert b"  b'bad\\xff.zip': ERROR: the file name is not UTF-8" in done.stdout
    assert b"\xff" not in done.stdout
    assert not (night.root / "runs").exists()


def test_a_symbolic_link_in_the_folder_is_refused_and_never_followed(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    night = _night(tmp_path)
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    shutil.copy(ROOT / "models" / "turtlebot3_post.zip", elsewhere / "secret.zip")
    (night.ckpts / "new.zip").symlink_to(elsewhere / "secret.zip")
    (night.ckpts / "real").mkdir()
    (night.ckpts / "real" / "new.zip").symlink_to(elsewhere / "secret.zip")
    (night.ckpts / "sub").symlink_to(elsewhere, target_is_directory=True)
    capsys.readouterr()

    assert main(night.argv()) == 2
    out = capsys.readouterr().out
    link = f"a symbolic link (new.zip -> {elsewhere / 'secret.zip'}); "
    assert f"  'new.zip': ERROR: {link}" in out
    assert "never follows a link from it" in out

    assert main(night.argv("--pattern", "*/*.zip")) == 2
    out = capsys.readouterr().out
    assert (
        f"  'new.zip': ERROR: a symbolic link (real/new.zip -> {elsewhere / 'secret.zip'}); " in out
    )
    assert f"  'secret.zip': ERROR: a symbolic link (sub -> {elsewhere}); " in out
    assert "certifying" not in out
    assert night.entries() == []
    assert _run_folders(night) == []
    assert not (night.root / "runs" / "checkpoints").exists()


@pytest.mark.parametrize("pattern", ["../*.zip", ""])
def test_a_pattern_that_leaves_the_folder_or_is_empty_is_refused(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], pattern: str
) -> None:
    night = _night(tmp_path)
    shutil.copy(ROOT / "models" / "turtlebot3_post.zip", tmp_path / "outside.zip")
    assert main(night.argv("--pattern", pattern)) == 2
    assert "expected a pattern of files inside the checkpoint folder" in capsys.readouterr().err
    assert not (night.root / "runs").exists()


def _swap(ckpt: Path, how: str) -> None:
    ckpt.unlink()
    if how == "link":
        ckpt.symlink_to(ROOT / "models" / "turtlebot3_post.zip")
    else:
        shutil.copy(ROOT / "models" / "turtlebot3_post.zip", ckpt)


@pytest.mark.parametrize(
    ("how", "when", "state", "detail"),
    [
        ("link", "listed", "ERROR", "became a symbolic link while the night read it"),
        ("bytes", "listed", "ERROR", "changed while the night read it (its sha256 is no longer"),
        ("link", "copied", "RUN_TONIGHT", ""),
        ("bytes", "copied", "RUN_TONIGHT", ""),
    ],
)
def test_a_checkpoint_replaced_after_it_was_hashed_is_never_what_is_certified(
    tmp_path: Path, how: str, when: str, state: str, detail: str
) -> None:
    from harness.execution import InProcessExecutor
    from harness.nightly import certify_new

    night = _night(tmp_path)
    ckpt = night.ckpts / "a.zip"
    shutil.copy(ROOT / "models" / "turtlebot3_pre.zip", ckpt)
    pre = file_sha256(ckpt)

    def announce(line: str) -> None:
        if when == "listed" and line.startswith("certifying"):  # hashed, not yet copied
            _swap(ckpt, how)

    def make(campaign: object) -> InProcessExecutor:
        if when == "copied":  # the run is about to start from the night's copy
            _swap(ckpt, how)
        return InProcessExecutor()

    (result,) = certify_new(
        CAMPAIGN,
        night.ckpts,
        ledger=night.ledger,
        out_root=night.root / "runs",
        key=night.key,
        overrides=(*SMALL[1::2], f"specs.file={night.rules}"),
        make_executor=make,
        announce=announce,
    )
    assert (result.state.name, result.sha256) == (state, pre)
    assert result.detail.startswith(detail)
    if state == "ERROR":
        assert night.entries() == []
        assert _run_folders(night) == []
    else:
        assert [(e.policy, e.policy_sha256) for e in night.entries()] == [("a.zip", pre)]
