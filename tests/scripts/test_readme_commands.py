"""The README's "Using it" commands, run as written from the repository root, in order.

A copy of the repository's files (no run folders, no keys) is the root; ``.venv`` in it is the
environment running the tests; ``HOME`` is the test's own, so ``~/.config/rover-harness`` is a
fresh per-user key. Each line of the first block runs in bash after ``source .venv/bin/activate``
and must exit with the status its comment names (``# exit N: ...``), else 0. Each line of the
second block serves until stopped: it must say it is serving, answer, and stop on Ctrl-C.
"""

from __future__ import annotations

import os
import re
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = [pytest.mark.slow, pytest.mark.pybullet, pytest.mark.ray, pytest.mark.train]

ROOT = Path(__file__).resolve().parents[2]


def _blocks() -> list[list[str]]:
    section = (ROOT / "README.md").read_text().split("## Using it", 1)[1].split("\n## ", 1)[0]
    blocks = re.findall(r"```bash\n(.*?)```", section, flags=re.S)
    return [[line for line in block.splitlines() if line.strip()] for block in blocks]


def _expected_exit(line: str) -> int:
    found = re.search(r"#\s*exit (\d+)\b", line)
    return int(found.group(1)) if found else 0


def _copy_of_the_repository(to: Path) -> Path:
    """The files git tracks (everything but build output, run folders and keys elsewhere)."""
    listed = subprocess.run(
        ["git", "ls-files", "-z"], cwd=ROOT, capture_output=True, check=False
    ).stdout
    names = [n for n in listed.decode().split("\0") if n] if listed else []
    if not names:  # not a git checkout: the folders the README's commands read
        names = [
            str(p.relative_to(ROOT))
            for top in ("campaigns", "specs", "models", "examples")
            for p in (ROOT / top).rglob("*")
            if p.is_file()
        ]
    for name in names:
        if (ROOT / name).is_file():
            (to / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(ROOT / name, to / name)
    (to / ".venv").symlink_to(Path(sys.prefix))
    return to


@pytest.fixture(scope="module")
def shell(tmp_path_factory: pytest.TempPathFactory):
    root = _copy_of_the_repository(tmp_path_factory.mktemp("repo"))
    env = {k: v for k, v in os.environ.items() if not k.startswith(("XDG_", "RAY_"))}
    env["HOME"] = str(tmp_path_factory.mktemp("home"))
    return root, env


def test_the_readme_has_both_blocks() -> None:
    first, serving = _blocks()
    assert first[0] == "source .venv/bin/activate"
    assert len(first) >= 15
    assert len(serving) == 2


def test_every_command_runs_as_written(shell) -> None:
    root, env = shell
    first, _ = _blocks()
    for line in first[1:]:
        done = subprocess.run(
            ["bash", "-c", f"source .venv/bin/activate && {line}"],
            cwd=root,
            env=env,
            capture_output=True,
            text=True,
            timeout=900,
        )
        assert done.returncode == _expected_exit(line), (line, done.stdout[-2000:], done.stderr)
        assert "Traceback" not in done.stderr, (line, done.stderr)
    assert (root / "runs" / "try" / "verdict.json").is_file()
    assert (root / "runs" / "compare.html").is_file()
    untracked = {p.name for p in root.iterdir()} - {p.name for p in ROOT.iterdir()}
    assert untracked <= {"runs"}, f"the README's commands wrote beside runs/: {untracked}"


@pytest.mark.parametrize("index", [0, 1])
def test_each_server_says_it_serves_and_stops_on_ctrl_c(shell, index: int) -> None:
    root, env = shell
    _, serving = _blocks()
    line = serving[index]
    ready = "publishing odom" if " robot sim " in f" {line} " else "listening on"
    with subprocess.Popen(
        ["bash", "-c", f"source .venv/bin/activate && exec {line}"],
        cwd=root,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    ) as server:
        assert server.stdout is not None
        seen = []
        for text in server.stdout:
            seen.append(text)
            if ready in text:
                break
        else:
            pytest.fail(f"{line}: ended without saying it serves: {''.join(seen)}")
        if ready == "listening on":
            import grpc

            address = text.split("listening on", 1)[1].strip()
            with grpc.insecure_channel(address) as channel:
                grpc.channel_ready_future(channel).result(timeout=30)
        server.send_signal(signal.SIGINT)
        assert server.wait(timeout=60) in (0, 130), "".join(seen)
