"""``harness._runfolder.RunFolder``: every operation stays inside the folder and refuses links,
FIFOs and devices in an entry's place, whatever was put there after the folder was opened."""

from __future__ import annotations

import os
import stat
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

from harness._files import NotRegularFileError
from harness._runfolder import RunFolder, is_run_folder


@pytest.fixture
def folder(tmp_path: Path) -> Iterator[RunFolder]:
    with RunFolder.open(tmp_path / "run", create=True) as opened:
        opened.mkdir("traces")
        yield opened


@pytest.fixture
def victim(tmp_path: Path) -> Path:
    path = tmp_path / "victim.txt"
    path.write_bytes(b"the user's\n")
    return path


def test_files_are_written_read_appended_listed_renamed_and_removed_inside(
    folder: RunFolder,
) -> None:
    folder.write("traces/a.parquet", b"one")
    folder.append("run.log", b"line 1\n")
    folder.append("run.log", b"line 2\n")
    assert folder.read("traces/a.parquet") == b"one"
    assert folder.read("run.log") == b"line 1\nline 2\n"
    assert folder.sha256("traces/a.parquet") == (
        "7692c3ad3540bb803c020b3aee66cd8887123234ea0c6e7143c0add73ff431ed"
    )
    assert folder.listdir() == ["run.log", "traces"]
    folder.mkdir("after_stop")
    folder.rename("traces/a.parquet", "after_stop/a.parquet")
    assert folder.listdir("traces") == []
    assert folder.listdir("after_stop") == ["a.parquet"]
    folder.mkdir("traces/x.bag")
    folder.write("traces/x.bag/m.yaml", b"m")
    folder.remove("traces/x.bag")
    folder.remove("traces/never-was")
    assert folder.listdir("traces") == []
    assert not [n for n in os.listdir(folder.path) if n.endswith(".tmp")]


@pytest.mark.parametrize("name", ["../escape.txt", "traces/../../escape.txt", "/etc/passwd", ""])
def test_a_name_that_leaves_the_folder_is_refused(
    folder: RunFolder, tmp_path: Path, name: str
) -> None:
    with pytest.raises(NotRegularFileError, match="found one that leaves it"):
        folder.write(name, b"x")
    with pytest.raises(NotRegularFileError, match="found one that leaves it"):
        folder.read(name)
    assert not (tmp_path / "escape.txt").exists()


def _link_to(target: Path) -> Callable[[Path], None]:
    return lambda path: path.symlink_to(target)


@pytest.mark.parametrize(
    "operation",
    [
        lambda f: f.write("run.log", b"x"),
        lambda f: f.append("run.log", b"x"),
        lambda f: f.read("run.log"),
        lambda f: f.sha256("run.log"),
        lambda f: f.open_lock("run.log"),
        lambda f: f.overwrite("run.log", b"x"),
    ],
    ids=["write", "append", "read", "sha256", "lock", "overwrite"],
)
def test_a_link_put_in_a_files_place_after_opening_is_never_followed(
    folder: RunFolder, victim: Path, operation: Callable[[RunFolder], object]
) -> None:
    (folder.path / "run.log").symlink_to(victim)
    with pytest.raises(NotRegularFileError, match="found a symbolic link") as caught:
        operation(folder)
    assert caught.value.filename == str(folder.path / "run.log")
    assert victim.read_bytes() == b"the user's\n"


def test_a_folder_swapped_for_a_link_is_never_entered(
    folder: RunFolder, tmp_path: Path, victim: Path
) -> None:
    os.rmdir(folder.path / "traces")
    (folder.path / "traces").symlink_to(tmp_path)
    for operation in (
        lambda: folder.write("traces/victim.txt", b"x"),
        lambda: folder.remove("traces/victim.txt"),
        lambda: folder.listdir("traces"),
        lambda: folder.mkdir("traces/x.bag"),
    ):
        with pytest.raises(NotRegularFileError, match="found a symbolic link"):
            operation()
    assert victim.read_bytes() == b"the user's\n"
    folder.remove("traces")  # the link itself goes, never what it points to
    assert victim.is_file()
    assert not os.path.lexists(folder.path / "traces")


def test_a_fifo_or_a_device_is_refused_without_blocking(folder: RunFolder) -> None:
    os.mkfifo(folder.path / "journal.jsonl")
    for operation in (
        lambda: folder.read("journal.jsonl"),
        lambda: folder.append("journal.jsonl", b"x"),
        lambda: folder.write("journal.jsonl", b"x"),
    ):
        with pytest.raises(NotRegularFileError, match="found a FIFO"):
            operation()
    assert stat.S_ISFIFO(os.lstat(folder.path / "journal.jsonl").st_mode)


def test_foreign_entry_names_the_first_link_fifo_or_device_of_the_layout(
    folder: RunFolder, victim: Path
) -> None:
    (folder.path / "notes.txt").symlink_to(victim)  # the user's, beside the run: not checked
    assert folder.foreign_entry() is None
    folder.mkdir("traces/r.bag")
    (folder.path / "traces/r.bag/m.yaml").symlink_to(victim)
    assert folder.foreign_entry() == f"traces/r.bag/m.yaml is a symbolic link (to {victim})"
    os.unlink(folder.path / "traces/r.bag/m.yaml")
    os.mkfifo(folder.path / ".lock")
    assert folder.foreign_entry() == ".lock is a FIFO"


def test_open_refuses_what_is_not_a_folder(tmp_path: Path) -> None:
    (tmp_path / "file").write_text("x")
    with pytest.raises(NotRegularFileError, match="expected a folder, found a regular file"):
        RunFolder.open(tmp_path / "file")
    with pytest.raises(NotRegularFileError, match="found a character device"):
        RunFolder.open("/dev/null")
    with pytest.raises(FileNotFoundError):
        RunFolder.open(tmp_path / "missing")


def test_a_campaign_json_link_does_not_make_a_run_folder(tmp_path: Path, victim: Path) -> None:
    (tmp_path / "campaign.json").symlink_to(victim)
    assert not is_run_folder(tmp_path)
    (tmp_path / "campaign.json").unlink()
    (tmp_path / "campaign.json").write_text("{}")
    assert is_run_folder(tmp_path)
