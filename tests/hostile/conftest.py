"""The hostile-input cases: each test is one input a hostile or careless user gives a command.

Every case is marked with the class of misbehaviour it guards against::

    @pytest.mark.hostile("outside_write")   # wrote, replaced or deleted outside the run folder
    @pytest.mark.hostile("hang")            # never ended (the case runs with a timeout)
    @pytest.mark.hostile("traceback")       # an internal error instead of a clear message
    @pytest.mark.hostile("exit_code")       # the wrong exit status
    @pytest.mark.hostile("silent")          # accepted without a word

`scripts/hostile_counts.py` runs this folder and prints, per class, how many cases there are and
how many misbehaved. Two fixtures do the common work: ``rover`` runs the real command line in a
child process with a timeout (a hang is a failure, not a stuck suite), and ``outside`` snapshots
a folder's tree (names, kinds, sizes, digests, device numbers) so a case can assert that nothing
outside its run folder changed.
"""

from __future__ import annotations

import hashlib
import os
import stat
import subprocess
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
CLASSES = ("outside_write", "hang", "traceback", "exit_code", "silent")


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line(
        "markers", "hostile(cls): a hostile-input case and the misbehaviour it guards against"
    )


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    for item in items:
        if item.path.is_relative_to(Path(__file__).parent):
            marks = list(item.iter_markers("hostile"))
            if len(marks) != 1 or marks[0].args[0] not in CLASSES:
                raise pytest.UsageError(
                    f"{item.nodeid}: mark each hostile case with exactly one "
                    f"@pytest.mark.hostile(cls), cls one of {', '.join(CLASSES)}"
                )


@dataclass(frozen=True)
class Result:
    """One command's outcome: exit status and both streams, as text."""

    code: int
    out: str
    err: str

    def clear_error(self, code: int = 2) -> None:
        """Assert the command exited ``code`` with one readable message and no traceback."""
        assert self.code == code, (self.code, self.out, self.err)
        assert "Traceback" not in self.err, self.err
        assert "internal error" not in self.err, self.err


@pytest.fixture
def rover(tmp_path: Path) -> Callable[..., Result]:
    """``rover(*args, timeout=60, cwd=None, stdin=None)``: ``rover-harness ARGS`` in a child
    process (``python -P -m harness``), the way a user runs it; a hang past ``timeout`` fails
    the case."""
    env = dict(os.environ)
    env.pop("ROVER_HARNESS_TRACEBACK", None)
    env["PYTHONPATH"] = str(ROOT)

    def run(
        *args: str | os.PathLike[str],
        timeout: float = 60,
        cwd: Path | None = None,
        stdin: str | None = None,
    ) -> Result:
        try:
            done = subprocess.run(
                [sys.executable, "-P", "-m", "harness", *map(str, args)],
                cwd=cwd or tmp_path,
                env=env,
                input=stdin,
                capture_output=True,
                text=True,
                timeout=timeout,
            )
        except subprocess.TimeoutExpired as e:
            pytest.fail(f"rover-harness {' '.join(map(str, args))} did not end in {timeout} s: {e}")
        return Result(done.returncode, done.stdout, done.stderr)

    return run


def snapshot(folder: Path, *, exclude: Path | None = None) -> dict[str, tuple[object, ...]]:
    """Every entry under ``folder`` (not following links), except ``exclude`` and what is under
    it: its kind, size, content digest (regular files), link target (links) or device number."""
    tree: dict[str, tuple[object, ...]] = {}
    for dirpath, dirnames, filenames in os.walk(folder, followlinks=False):
        here = Path(dirpath)
        if exclude is not None and (here == exclude or here.is_relative_to(exclude)):
            dirnames[:] = []
            continue
        for name in dirnames + filenames:
            path = here / name
            if exclude is not None and path == exclude:
                continue
            st = path.lstat()
            key = str(path.relative_to(folder))
            if stat.S_ISLNK(st.st_mode):
                tree[key] = ("link", os.readlink(path))
            elif stat.S_ISREG(st.st_mode):
                tree[key] = ("file", st.st_size, hashlib.sha256(path.read_bytes()).hexdigest())
            elif stat.S_ISDIR(st.st_mode):
                tree[key] = ("dir",)
            else:
                tree[key] = ("special", stat.S_IFMT(st.st_mode), st.st_rdev)
    return tree


class Outside:
    """What lies around a case's run folder, taken before the command; ``unchanged()`` compares."""

    def __init__(self, folder: Path, run_folder: Path | None) -> None:
        self.folder = folder
        self.run_folder = run_folder
        self.before = snapshot(folder, exclude=run_folder)

    def unchanged(self) -> None:
        after = snapshot(self.folder, exclude=self.run_folder)
        changed = sorted(
            k for k in self.before.keys() | after.keys() if self.before.get(k) != after.get(k)
        )
        assert not changed, f"changed outside the run folder: {changed}"


@pytest.fixture
def outside(tmp_path: Path) -> Callable[..., Outside]:
    """``outside(run_folder=None)`` snapshots ``tmp_path`` without ``run_folder``; call
    ``.unchanged()`` after the command."""
    return lambda run_folder=None: Outside(tmp_path, run_folder)


@pytest.fixture
def cli(capsys: pytest.CaptureFixture[str]) -> Callable[..., Result]:
    """``cli(*args)``: ``harness.cli.main(ARGS)`` in this process, for a command that cannot
    hang; its exit status (argparse's usage errors too) and both streams."""
    from harness.cli import main

    def run(*args: str | os.PathLike[str]) -> Result:
        capsys.readouterr()
        try:
            code = main([str(a) for a in args])
        except SystemExit as exit_:
            code = exit_.code if isinstance(exit_.code, int) else 2
        captured = capsys.readouterr()
        return Result(code, captured.out, captured.err)

    return run


#: A rule name with a terminal escape sequence (it would turn the terminal red).
HOSTILE_NAME = "Goal\x1b[31m RED"


@dataclass(frozen=True)
class SignedRun:
    """A finished, signed run of a small campaign whose rule has :data:`HOSTILE_NAME`."""

    folder: Path  #: the run folder (copy it before changing it)
    campaign: Path
    public_key: Path
    private_key: Path
    output: str  #: what ``run`` printed


def hostile_rules(folder: Path) -> Path:
    """A rule file of one rule named :data:`HOSTILE_NAME`."""
    path = folder / "rules.yaml"
    path.write_text(
        "schema: 1\nscenario: turtlebot3-nav\ndefaults:\n  bands:\n"
        "    trv: {red_below: -0.2, yellow_above: -0.01}\n"
        "    lrv: {red_below: -0.5, yellow_above: -0.1}\n"
        "    avrv: {red_below: -0.5, yellow_above: -0.1}\n"
        "rules:\n  - id: near_goal\n    name: " + '"Goal\\e[31m RED"\n'
        "    formula: F[0:20] (goal_dist <= 5)\n    signals: {goal_dist: m}\n",
        encoding="utf-8",
    )
    return path


@pytest.fixture(scope="session")
def signed_run(tmp_path_factory: pytest.TempPathFactory) -> SignedRun:
    """One signed run for the cases that read a run folder (in this process, in-process
    executor, 4 rollouts of 20 steps): each case copies it before changing it."""
    from harness.cli import main
    from harness.verdict import generate_keypair

    folder = tmp_path_factory.mktemp("signed")
    keys = generate_keypair(folder / "keys")
    campaign = folder / "campaign.yaml"
    campaign.write_text(
        f"""schema: 1
name: hostile
policy: {{kind: callable, target: "tests.harness.execution.policies:seek_goal", trust: code}}
scenario: {{backend: pybullet/turtlebot3-nav, params: {{layout: empty, max_steps: 20}}}}
sampling: {{rollouts: 4, seed: 7, vary: {{start_yaw: {{uniform: [-3.14, 3.14]}}}}}}
specs: {{file: {hostile_rules(folder)}}}
requirements:
  - {{rule: near_goal, min_satisfaction: 0.1, confidence: 0.9}}
execution: {{workers: 1, rollout_timeout_s: 60, retries: 0}}
""",
        encoding="utf-8",
    )
    run = folder / "run"
    argv = ["run", str(campaign), "--executor", "inprocess", "--out", str(run)]
    import contextlib
    import io

    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        code = main([*argv, "--key", str(keys.private_path)])
    assert code in (0, 1, 3), out.getvalue()
    return SignedRun(run, campaign, keys.public_path, keys.private_path, out.getvalue())
