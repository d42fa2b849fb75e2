"""``rover-harness run --registry``: a second run of a certified claim is INCONCLUSIVE (exit 3)
and says why, a same-seed repeat on PyBullet certifies again and spends nothing, ``--resume``
does not register again, and ``verify --registry`` checks the list against the registry."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from harness.cli import main
from harness.verdict import generate_keypair, load_public_key, read_registry
from tests.harness.execution.conftest import write_campaign

pytestmark = pytest.mark.pybullet

SMALL = ["--set", "sampling.rollouts=2", "--set", "scenario.params.max_steps=20"]


def run(campaign: Path, out: Path, keys, registry: Path, *extra: str) -> int:
    argv = ["run", str(campaign), "--executor", "inprocess", "--out", str(out), "--quiet"]
    argv += ["--key", str(keys.private_path), "--registry", str(registry)]
    return main([*argv, *SMALL, *extra])


def registrations(registry: Path, keys) -> list[str]:
    chain = read_registry(registry, load_public_key(keys.public_path))
    assert chain.valid
    return [str(line.body["run"]) for line in chain.lines if line.body["kind"] == "register"]


def test_a_second_run_of_a_claim_is_inconclusive_a_repeat_is_not_and_resume_is_the_same_run(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    keys = generate_keypair(tmp_path / "keys")
    registry = tmp_path / "registry.jsonl"
    campaign = write_campaign(tmp_path, min_satisfaction=0.05)
    assert run(campaign, tmp_path / "first", keys, registry) == 0
    first = json.loads((tmp_path / "first" / "registration.jsonl").read_text())
    assert len(registrations(registry, keys)) == 1
    assert first["payloadType"] == "application/vnd.rover-harness.chain+json"

    capsys.readouterr()
    assert run(campaign, tmp_path / "second", keys, registry, "--set", "sampling.seed=8") == 3
    out = capsys.readouterr().out
    assert "2 registered run(s) of this policy and claim (2 spending error); claim level 0.8" in out
    assert "is spent by 1 earlier registered run(s)" in out
    assert "outcome    INCONCLUSIVE" in out
    status = json.loads((tmp_path / "second" / "status.json").read_text())
    assert status["outcome"] == "inconclusive"
    page = (tmp_path / "second" / "report.html").read_text()
    assert '<p id="registry" data-runs="2">' in page
    assert "(1 − Σα): dont_linger_near_obstacle 0.8." in page
    argv = ["verify", str(tmp_path / "second"), "--key", str(keys.public_path)]
    assert main([*argv, "--registry", str(registry)]) == 0

    # the resumed run is the registered one: nothing new in the registry, the same outcome
    resume = ["--resume", str(tmp_path / "second"), "--set", "sampling.seed=8"]
    assert run(campaign, tmp_path / "second", keys, registry, *resume) == 3
    assert len(registrations(registry, keys)) == 2

    # the first experiment again (same seed, N, sampling) on PyBullet: the same draw
    capsys.readouterr()
    assert run(campaign, tmp_path / "again", keys, registry) == 0
    assert "3 registered run(s) of this policy and claim (2 spending error)" in (
        capsys.readouterr().out
    )
    assert len(registrations(registry, keys)) == 3


def test_a_claim_split_over_two_runs_certifies_twice_at_half_the_error_and_not_a_third_time(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """``certification.runs: 2`` from the command line: each run is judged at 1 − 0.1 / 2 and
    may certify; a third run of the claim finds the error spent (INCONCLUSIVE, exit 3); both
    certified verdicts verify against the registry."""
    keys = generate_keypair(tmp_path / "keys")
    registry = tmp_path / "registry.jsonl"
    campaign = write_campaign(tmp_path, min_satisfaction=0.05)
    split = ("--set", "certification.runs=2")
    for name, seed, status in (("one", 7, 0), ("two", 8, 0), ("three", 9, 3)):
        out = tmp_path / name
        assert (
            run(campaign, out, keys, registry, *split, "--set", f"sampling.seed={seed}") == status
        )
        doc = json.loads(out.joinpath("status.json").read_text())
        assert doc["outcome"] == ("certified" if status == 0 else "inconclusive")
    assert len(registrations(registry, keys)) == 3
    capsys.readouterr()
    for name in ("one", "two"):
        argv = ["verify", str(tmp_path / name), "--key", str(keys.public_path)]
        assert main([*argv, "--registry", str(registry)]) == 0
        said = capsys.readouterr().out
        assert f"VALID   {tmp_path / name}: outcome certified" in said
        assert "at confidence 0.95 vs threshold 0.05" in said  # judged at α / 2 (α = 0.1)
        assert "α dont_linger_near_obstacle 0.05; this run" in said
