"""Hostile run folders: links, FIFOs and devices where the harness writes, foreign folders as
``--out``, trace ids that climb out of the folder (issue 24, "writes and deletes outside the run
folder").

Every case checks the exit status and the message, that nothing outside the run folder changed
(``outside``), and that the run folder's own data is still there. The commands run in process
(``harness.cli.main``): none of them can hang on a FIFO, because nothing is opened blocking.
"""

from __future__ import annotations

import base64
import json
import os
import shutil
from collections.abc import Callable
from pathlib import Path

import pytest

from harness.cli import main
from harness.verdict import generate_keypair
from tests.harness.execution.conftest import write_campaign
from tests.hostile.conftest import Outside, snapshot

pytestmark = pytest.mark.pybullet


@pytest.fixture(scope="module")
def made(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path, Path]:
    """(campaign file, key, a finished run folder of 2 rollouts), made once for the module."""
    root = tmp_path_factory.mktemp("made")
    key = generate_keypair(root / "keys").private_path
    campaign = write_campaign(root, rollouts=2, max_steps=40, min_satisfaction=0.05)
    assert main(_run(campaign, root / "run", key)) == 0
    return campaign, key, root / "run"


def _run(campaign: Path, out: Path, key: Path, *extra: str) -> list[str]:
    argv = ["run", str(campaign), "--executor", "inprocess", "--out", str(out), "--key", str(key)]
    return [*argv, "--quiet", "--unsandboxed", "--set", "sampling.rollouts=2", *extra]


@pytest.fixture
def run(made: tuple[Path, Path, Path], tmp_path: Path) -> Path:
    """A copy of the finished run, at ``tmp_path/run``."""
    shutil.copytree(made[2], tmp_path / "run", symlinks=True)
    return tmp_path / "run"


@pytest.fixture
def victim(tmp_path: Path) -> Path:
    """A file of the user's, outside the run folder, that a link in it points to."""
    path = tmp_path / "victim.txt"
    path.write_text("the user's own words\n")
    return path


def _resume(made: tuple[Path, Path, Path], run: Path) -> list[str]:
    return _run(made[0], run, made[1], "--resume")


def _refused(capsys: pytest.CaptureFixture[str], code: int, *said: str) -> str:
    err = capsys.readouterr().err
    assert code == 2, err
    assert "Traceback" not in err, err
    assert "internal error" not in err, err
    for words in said:
        assert words in err, err
    return err


# -- resume of a run folder with a link among its own entries: refused, nothing touched ---


@pytest.mark.hostile("outside_write")
def test_resume_with_traces_a_link_to_another_folder_touches_neither(
    made, run: Path, tmp_path: Path, outside: Callable[..., Outside], capsys
) -> None:
    elsewhere = tmp_path / "elsewhere"
    (run / "traces").rename(elsewhere)
    (elsewhere / "notes.txt").write_text("not the harness's\n")
    (run / "traces").symlink_to(elsewhere)
    around, inside = outside(run), snapshot(run)

    code = main(_resume(made, run))

    _refused(capsys, code, "cannot resume", "traces is a symbolic link", "nothing was changed")
    around.unchanged()  # notes.txt and both traces are still in elsewhere/, unchanged
    assert snapshot(run) == inside


@pytest.mark.hostile("outside_write")
@pytest.mark.parametrize("name", [".lock", "run.log", "journal.jsonl"])
def test_resume_with_a_link_in_place_of_a_file_of_its_own_writes_nothing_through_it(
    made, run: Path, victim: Path, outside: Callable[..., Outside], capsys, name: str
) -> None:
    (run / name).unlink()
    (run / name).symlink_to(victim)
    around, inside = outside(run), snapshot(run)

    code = main(_resume(made, run))

    _refused(capsys, code, f"{name} is a symbolic link (to {victim})")
    around.unchanged()
    assert snapshot(run) == inside


@pytest.mark.hostile("outside_write")
def test_resume_with_a_trace_file_a_link_to_a_file_outside_leaves_it_alone(
    made, run: Path, tmp_path: Path, outside: Callable[..., Outside], capsys
) -> None:
    trace = run / "traces" / "rollout-00001.parquet"
    trace.rename(tmp_path / "kept.parquet")
    trace.symlink_to(tmp_path / "kept.parquet")
    around, inside = outside(run), snapshot(run)

    code = main(_resume(made, run))

    _refused(capsys, code, "traces/rollout-00001.parquet is a symbolic link")
    around.unchanged()
    assert snapshot(run) == inside


@pytest.mark.hostile("outside_write")
def test_resume_with_a_fifo_where_a_trace_goes_is_refused_without_waiting_on_it(
    made, run: Path, outside: Callable[..., Outside], capsys
) -> None:
    trace = run / "traces" / "rollout-00001.parquet"
    trace.unlink()
    os.mkfifo(trace)
    around, inside = outside(run), snapshot(run)

    code = main(_resume(made, run))

    _refused(capsys, code, "traces/rollout-00001.parquet is a FIFO")
    around.unchanged()
    assert snapshot(run) == inside


# -- a fresh --out: a new or empty folder only ---------------------------------------------


@pytest.mark.hostile("outside_write")
@pytest.mark.parametrize("name", [".lock", "journal.jsonl"])
def test_a_fresh_run_into_a_folder_with_a_link_of_its_names_writes_nothing(
    made, tmp_path: Path, victim: Path, outside: Callable[..., Outside], capsys, name: str
) -> None:
    out = tmp_path / "out"
    out.mkdir()
    (out / name).symlink_to(victim)
    around = outside()

    code = main(_run(made[0], out, made[1]))

    _refused(capsys, code, f"{out}: cannot start a run there", f"{name} is a symbolic link")
    around.unchanged()  # the folder itself too: nothing was written in it


@pytest.mark.hostile("outside_write")
def test_a_fresh_run_into_the_users_own_folder_is_refused_and_writes_nothing(
    made, tmp_path: Path, outside: Callable[..., Outside], capsys
) -> None:
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "report.html").write_text("<p>my own report</p>\n")
    (mine / "run.log").write_text("my own log\n")
    (mine / "mydata.csv").write_text("a,b\n1,2\n")
    around = outside()

    code = main(_run(made[0], mine, made[1]))

    _refused(
        capsys,
        code,
        f"{mine}: cannot start a run there",
        "the folder is not empty and holds no run (it holds mydata.csv, report.html, run.log)",
        "--out must be a new or empty folder",
    )
    around.unchanged()


@pytest.mark.hostile("outside_write")
@pytest.mark.parametrize("kind", ["file", "device"])
def test_a_fresh_run_into_a_file_or_a_device_is_refused(
    made, tmp_path: Path, outside: Callable[..., Outside], capsys, kind: str
) -> None:
    out = tmp_path / "a-file"
    out.write_text("mine\n")
    if kind == "device":
        out = Path("/dev/null")
    around = outside()
    device = os.stat("/dev/null")

    code = main(_run(made[0], out, made[1]))

    found = "a regular file" if kind == "file" else "a character device"
    _refused(capsys, code, f"{out}: cannot use it as a run directory", f"found {found}")
    around.unchanged()
    assert os.stat("/dev/null").st_rdev == device.st_rdev


# -- readers: trace paths inside the folder only --------------------------------------------


def _forge(run: Path, edit: Callable[[dict], None]) -> None:
    """Rewrite the statement inside ``verdict.json`` (the signature no longer holds)."""
    envelope = json.loads((run / "verdict.json").read_text())
    statement = json.loads(base64.b64decode(envelope["payload"]))
    edit(statement)
    envelope["payload"] = base64.b64encode(json.dumps(statement).encode()).decode()
    (run / "verdict.json").write_text(json.dumps(envelope))


@pytest.mark.hostile("outside_write")
def test_report_of_a_statement_naming_a_trace_outside_the_folder_does_not_read_it(
    run: Path, tmp_path: Path, outside: Callable[..., Outside], capsys
) -> None:
    shutil.copy(run / "traces" / "rollout-00000.parquet", tmp_path / "secret.parquet")
    climb = "../../secret"  # traces/../../secret.parquet is tmp_path/secret.parquet

    def edit(statement: dict) -> None:
        statement["predicate"]["traces"]["entries"][0]["trace_id"] = climb

    _forge(run, edit)
    around = outside(run)

    code = main(["report", str(run)])

    _refused(capsys, code, "expected a trace id", "../../secret")
    around.unchanged()


@pytest.mark.hostile("outside_write")
def test_report_of_a_run_whose_trace_is_a_link_does_not_follow_it(
    run: Path, tmp_path: Path, outside: Callable[..., Outside], capsys
) -> None:
    trace = run / "traces" / "rollout-00000.parquet"
    trace.rename(tmp_path / "moved.parquet")
    trace.symlink_to(tmp_path / "moved.parquet")
    around = outside(run)

    code = main(["report", str(run)])

    # the rest of the report renders; the linked rollout is shown unreadable, its link unread
    assert code == 0, capsys.readouterr().err
    page = (run / "report.html").read_text()
    assert "unreadable trace" in page
    assert "symbolic link" in page
    around.unchanged()


@pytest.mark.hostile("outside_write")
def test_verify_does_not_follow_traces_out_of_the_folder(
    made, run: Path, tmp_path: Path, outside: Callable[..., Outside], capsys
) -> None:
    (run / "traces").rename(tmp_path / "elsewhere")
    (run / "traces").symlink_to(tmp_path / "elsewhere")
    around = outside(run)

    code = main(["verify", str(run), "--key", str(made[1].with_suffix(".pub"))])

    out = capsys.readouterr().out
    assert code == 1, out
    assert "INVALID" in out, out
    assert "found a symbolic link" in out, out
    around.unchanged()


# -- replay --record: a new or regular file ending in .parquet ------------------------------


@pytest.mark.hostile("silent")
def test_replay_record_refuses_a_name_that_is_not_what_it_writes(
    run: Path, outside: Callable[..., Outside], capsys, tmp_path: Path
) -> None:
    around = outside(run)
    code = main(["replay", str(run), "0", "--record", str(tmp_path / "x.csv")])
    _refused(capsys, code, "x.csv", "written as Parquet", "ending in .parquet")
    around.unchanged()


@pytest.mark.hostile("outside_write")
def test_replay_record_refuses_a_fifo_before_replaying(
    run: Path, outside: Callable[..., Outside], capsys, tmp_path: Path
) -> None:
    fifo = tmp_path / "x.parquet"
    os.mkfifo(fifo)
    around = outside(run)
    code = main(["replay", str(run), "0", "--record", str(fifo)])
    _refused(capsys, code, f"--record {fifo}: expected a new or regular file", "found a FIFO")
    around.unchanged()
