"""examples/own_env end to end: the package installed (into a temporary folder, never the
shared environment), its own pytest file run with the ``rover`` fixture, and ``verify`` on the
verdicts it signed, which bind the env's code (docs/your-own-env.md)."""

from __future__ import annotations

import base64
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from harness.cli import main
from harness.policy import package_digest
from harness.verdict import generate_keypair

pytestmark = [pytest.mark.train, pytest.mark.slow]

ROOT = Path(__file__).resolve().parents[2]
EXAMPLE = ROOT / "examples" / "own_env"


@pytest.fixture(scope="module")
def site(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The example installed with pip into a folder of its own (no index, no dependencies:
    everything it needs is in the harness's environment), from a copy, so the build leaves
    nothing in the repository."""
    tmp = tmp_path_factory.mktemp("own_env")
    source = tmp / "source"
    shutil.copytree(
        EXAMPLE, source, ignore=shutil.ignore_patterns("build", "*.egg-info", "__pycache__")
    )
    target = tmp / "site"
    argv = [sys.executable, "-m", "pip", "install", "--quiet", "--no-deps", "--no-index"]
    argv += ["--no-build-isolation", "--target", str(target), str(source)]
    subprocess.run(argv, check=True, capture_output=True, timeout=300)
    return target


@pytest.fixture(scope="module")
def runs(site: Path, tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """The example's own test file, run by pytest in a child whose import path holds the
    installed package (PYTHONPATH: the user's choice, never the current folder)."""
    tmp = tmp_path_factory.mktemp("own_env_runs")
    keys = generate_keypair(tmp / "keys")
    out = tmp / "out"
    argv = [sys.executable, "-P", "-m", "pytest", str(EXAMPLE / "tests" / "test_cart.py"), "-q"]
    argv += ["--rover-executor", "inprocess", "--rover-key", str(keys.private_path)]
    argv += ["--rover-out", str(out)]
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), str(site)])}
    done = subprocess.run(
        argv, cwd=tmp, env=env, capture_output=True, text=True, check=False, timeout=600
    )
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    assert "2 passed" in done.stdout
    found = {p.name.split("-", 2)[2]: p for p in out.glob("*/run-*")}
    return {**found, "pub": keys.public_path}


def _predicate(run: Path) -> dict:
    envelope = json.loads((run / "verdict.json").read_bytes())
    return json.loads(base64.b64decode(envelope["payload"]))["predicate"]


def test_the_verdicts_bind_the_installed_env_and_its_distribution(site: Path, runs) -> None:
    digest = package_digest(site / "cart_env")
    for name, backend in (
        ("cart_callable", "cart/dock-v0"),  # the entry point of its pyproject.toml
        ("cart_sb3", "cart_env.envs:make_cart"),  # the factory named directly
    ):
        p = _predicate(runs[name])
        assert p["outcome"] == "certified"
        assert p["env_code"]["backend"] == backend
        assert p["env_code"]["factory"] == "cart_env.envs:make_cart"
        assert p["env_code"]["digest"]["sha256"] == digest
        assert (p["env_code"]["distribution"], p["env_code"]["version"]) == (
            "rover-cart-example",
            "0.1.0",
        )
        assert p["environment"]["packages"]["rover-cart-example"] == "0.1.0"
    outcomes = _predicate(runs["cart_callable"])["metrics"]["report"]["outcomes"]
    assert outcomes["docked"] == 40  # the env's own names
    assert "crashed" not in outcomes


def test_verify_compares_the_bound_env_with_the_installed_one(
    site: Path, runs, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    run, pub = runs["cart_callable"], runs["pub"]
    assert main(["verify", str(run), "--key", str(pub)]) == 0
    assert "NOT CHECKED: package cart_env is not installed here" in capsys.readouterr().out
    monkeypatch.syspath_prepend(str(site))
    assert main(["verify", str(run), "--key", str(pub)]) == 0
    out = capsys.readouterr().out
    assert "env cart_env.envs:make_cart (package cart_env, rover-cart-example 0.1.0)" in out
    assert "the package installed here matches" in out
    with (site / "cart_env" / "envs.py").open("a") as f:
        f.write("# edited after the run\n")
    assert main(["verify", str(run), "--key", str(pub)]) == 0
    assert "WARNING the package installed here differs" in capsys.readouterr().out
