"""Modules planted beside a campaign or in a run folder never run: ``rover-harness run`` (in
process and on Ray with 2 workers), ``verify --replay`` and ``replay`` are started from that very
folder, and every planted module writes a marker file the moment it is imported."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from harness.verdict import generate_keypair

pytestmark = [pytest.mark.slow, pytest.mark.pybullet, pytest.mark.train]

ROOT = Path(__file__).resolve().parents[3]
#: What a hostile vendor plants: the modules a run, a verify or a replay imports.
PLANTED = ("torch", "stable_baselines3", "pybullet", "numpy")
COMMAND = Path(sys.executable).with_name("rover-harness")

CAMPAIGN = """schema: 1
name: planted
policy: {kind: sb3, algo: PPO, path: policy.zip, deterministic: true}
scenario:
  backend: pybullet/turtlebot3-nav
  params: {layout: stage2, max_steps: 30}
sampling: {rollouts: 4, seed: 5}
specs: {file: rules.yaml}
requirements:
  - {rule: dont_linger_near_obstacle, min_satisfaction: 0.5, confidence: 0.9}
execution: {workers: 2, batch: 2, rollout_timeout_s: 120, retries: 0}
"""


def plant(folder: Path, markers: Path) -> list[Path]:
    """``torch.py`` and the others in ``folder``; each writes ``markers/<name>`` on import."""
    markers.mkdir(exist_ok=True)
    for name in PLANTED:
        (folder / f"{name}.py").write_text(f"open({str(markers / name)!r}, 'w').close()\n")
    return [folder / f"{name}.py" for name in PLANTED]


def ran(markers: Path) -> list[str]:
    return sorted(p.name for p in markers.iterdir())


def cli(*argv: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    """The real command, as a user types it in ``cwd``."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("RAY_")}
    return subprocess.run(
        [str(COMMAND), *argv], cwd=cwd, env=env, capture_output=True, text=True, timeout=900
    )


def campaign_folder(folder: Path, markers: Path) -> Path:
    folder.mkdir()
    shutil.copy(ROOT / "models" / "turtlebot3_post.zip", folder / "policy.zip")
    shutil.copy(ROOT / "specs" / "turtlebot3.yaml", folder / "rules.yaml")
    (folder / "campaign.yaml").write_text(CAMPAIGN)
    plant(folder, markers)
    return folder


@pytest.fixture(scope="module")
def keys(tmp_path_factory: pytest.TempPathFactory):
    return generate_keypair(tmp_path_factory.mktemp("keys"))


@pytest.fixture(scope="module")
def signed_run(tmp_path_factory: pytest.TempPathFactory, keys) -> tuple[Path, Path]:
    """A run signed in process from a campaign folder with planted modules (no marker may
    appear), then the same modules planted inside the run folder: ``(run, markers)``; the
    policy stays in the campaign folder (``run/../campaign/policy.zip``)."""
    base = tmp_path_factory.mktemp("planted")
    markers = base / "markers"
    folder = campaign_folder(base / "campaign", markers)
    run = base / "run"
    argv = ["run", "campaign.yaml", "--executor", "inprocess", "--out", str(run)]
    done = cli(*argv, "--key", str(keys.private_path), "--quiet", cwd=folder)
    assert done.returncode in (0, 1, 3), done.stderr
    assert ran(markers) == []
    plant(run, markers)
    return run, markers


def test_run_in_process_imports_nothing_beside_the_campaign(signed_run) -> None:
    run, markers = signed_run
    assert (run / "verdict.json").is_file()
    assert ran(markers) == []


@pytest.mark.ray
def test_run_on_ray_with_two_workers_imports_nothing_beside_the_campaign(
    tmp_path: Path, keys
) -> None:
    markers = tmp_path / "markers"
    folder = campaign_folder(tmp_path / "campaign", markers)
    run = tmp_path / "run"
    argv = ["run", "campaign.yaml", "--workers", "2", "--out", str(run), "--quiet"]
    done = cli(*argv, "--key", str(keys.private_path), cwd=folder)
    assert done.returncode in (0, 1, 3), done.stderr
    assert "started a local Ray instance with 2 worker CPUs" in (run / "run.log").read_text()
    assert ran(markers) == []


def test_verify_replay_in_a_run_folder_runs_nothing_of_it(signed_run, keys) -> None:
    run, markers = signed_run
    argv = ["verify", ".", "--key", str(keys.public_path), "--replay", "2"]
    done = cli(*argv, "--policy", "../campaign/policy.zip", cwd=run)
    assert done.returncode == 0, done.stdout + done.stderr
    assert "VALID   .: outcome" in done.stdout
    assert ran(markers) == []
    warned = [line for line in done.stdout.splitlines() if line.startswith("WARNING")]
    assert warned == [
        f"WARNING {name}.py: not a file of the run; nothing vouches for it"
        for name in sorted(PLANTED)
    ]


def test_replay_in_a_run_folder_runs_nothing_of_it(signed_run, keys) -> None:
    run, markers = signed_run
    argv = ["replay", ".", "1", "--key", str(keys.public_path)]
    done = cli(*argv, "--policy", "../campaign/policy.zip", cwd=run)
    assert done.returncode == 0, done.stdout + done.stderr
    assert "IDENTICAL rollout 1" in done.stdout
    assert ran(markers) == []


@pytest.mark.parametrize("command", [["report", "."], ["compare", ".", "."]])
def test_report_and_compare_in_a_run_folder_run_nothing_of_it(
    signed_run, keys, tmp_path: Path, command: list[str]
) -> None:
    run, markers = signed_run
    done = cli(
        *command, "--key", str(keys.public_path), "--out", str(tmp_path / "page.html"), cwd=run
    )
    assert done.returncode == 0, done.stdout + done.stderr
    assert (tmp_path / "page.html").stat().st_size > 10_000
    assert ran(markers) == []


def test_the_command_refuses_to_start_where_it_would_import_from_the_current_folder(
    signed_run, keys
) -> None:
    """``python -m harness`` and a ``PYTHONPATH`` with an empty entry put the run folder on the
    import path: the command stops with exit 2 before it imports numpy or anything planted."""
    run, markers = signed_run
    verify = ["verify", ".", "--key", str(keys.public_path)]
    env = {**os.environ, "PYTHONPATH": os.pathsep + os.environ.get("PYTHONPATH", "")}
    for argv, environ in (
        ([sys.executable, "-m", "harness", *verify], os.environ),
        ([str(COMMAND), *verify], env),
    ):
        done = subprocess.run(argv, cwd=run, env=environ, capture_output=True, text=True)
        assert done.returncode == 2
        assert f"the current folder {run.resolve()} is on the import path" in done.stderr
        assert "run `rover-harness` or `python -P -m harness`" in done.stderr
        assert ran(markers) == []
    done = subprocess.run([sys.executable, "-P", "-m", "harness", *verify], cwd=run, text=True)
    assert done.returncode == 0
    assert ran(markers) == []


def test_replay_refuses_a_changed_callable_package_before_importing_it(
    tmp_path: Path, keys
) -> None:
    """A callable certified with its package; then the package's ``__init__.py`` is changed to
    write a marker: the replay finds the digest changed and imports nothing of it."""
    folder = tmp_path / "campaign"
    (folder / "vendorpol").mkdir(parents=True)
    (folder / "vendorpol" / "__init__.py").write_text("")
    (folder / "vendorpol" / "act.py").write_text(
        "import numpy as np\n\ndef act(obs):\n    return np.zeros(len(obs), dtype=np.int64)\n"
    )
    shutil.copy(ROOT / "specs" / "turtlebot3.yaml", folder / "rules.yaml")
    policy = "{kind: callable, target: 'vendorpol.act:act', path: vendorpol, trust: code}"
    (folder / "campaign.yaml").write_text(
        CAMPAIGN.replace(CAMPAIGN.splitlines()[2], f"policy: {policy}")
    )
    run = tmp_path / "run"
    argv = ["run", "campaign.yaml", "--executor", "inprocess", "--out", str(run), "--quiet"]
    done = cli(*argv, "--key", str(keys.private_path), cwd=folder)
    assert done.returncode in (0, 1, 3), done.stderr
    check = ["verify", ".", "--key", str(keys.public_path), "--policy", "../campaign/vendorpol"]
    done = cli(*check, "--replay", "1", "--trust-policy-code", cwd=run)
    assert done.returncode == 0, done.stdout + done.stderr
    marker = tmp_path / "imported"
    (folder / "vendorpol" / "__init__.py").write_text(f"open({str(marker)!r}, 'w').close()\n")
    done = cli(*check, cwd=run)
    assert done.returncode == 1
    assert "vendorpol: sha256" in done.stdout
    argv = ["replay", ".", "0", "--key", str(keys.public_path), "--policy", "../campaign/vendorpol"]
    done = cli(*argv, "--trust-policy-code", cwd=run)
    assert done.returncode == 2
    assert "here has sha256" in done.stderr
    assert "not the verdict's subject" in done.stderr
    assert not marker.exists()


def test_a_callable_without_path_is_not_found_in_the_campaigns_folder(tmp_path: Path, keys) -> None:
    folder = tmp_path / "campaign"
    (folder / "vendorpol").mkdir(parents=True)
    marker = tmp_path / "imported"
    (folder / "vendorpol" / "__init__.py").write_text(f"open({str(marker)!r}, 'w').close()\n")
    (folder / "vendorpol" / "act.py").write_text("def act(obs):\n    return obs[:, 0] * 0\n")
    shutil.copy(ROOT / "specs" / "turtlebot3.yaml", folder / "rules.yaml")
    policy = "{kind: callable, target: 'vendorpol.act:act', trust: code}"
    (folder / "campaign.yaml").write_text(
        CAMPAIGN.replace(CAMPAIGN.splitlines()[2], f"policy: {policy}")
    )
    argv = ["run", "campaign.yaml", "--executor", "inprocess", "--out", str(tmp_path / "run")]
    done = cli(*argv, "--key", str(keys.private_path), cwd=folder)
    assert done.returncode == 2
    assert "no module 'vendorpol' in the installed environment" in done.stderr
    assert not marker.exists()


def test_ledger_show_in_a_run_folder_runs_nothing_of_it(signed_run, keys) -> None:
    run, markers = signed_run
    from harness.nightly import append_to_ledger
    from harness.verdict import load_private_key

    ledger = run / "certifications.intoto.jsonl"
    append_to_ledger(ledger, run / "verdict.json", load_private_key(keys.private_path))
    done = cli("ledger", "show", ledger.name, "--key", str(keys.public_path), cwd=run)
    assert done.returncode == 0, done.stdout + done.stderr
    assert "checkpoint  'policy.zip'" in done.stdout
    assert "1 lines checked: 1 verdicts verified, 0 invalid lines" in done.stdout
    assert ran(markers) == []
