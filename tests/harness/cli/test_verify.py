"""``rover-harness verify``: valid runs pass; another key or a changed byte fails, with reasons."""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path

import pytest

from harness.cli import main
from harness.verdict import generate_keypair
from tests.harness.cli.forgery import outcome_status, statement_of
from tests.harness.cli.json_doc import read_document
from tests.harness.execution.conftest import write_campaign

pytestmark = pytest.mark.pybullet


@pytest.fixture(scope="module")
def keys(tmp_path_factory: pytest.TempPathFactory):
    return generate_keypair(tmp_path_factory.mktemp("keys"))


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory: pytest.TempPathFactory, keys) -> Path:
    folder = tmp_path_factory.mktemp("verify")
    campaign = write_campaign(folder, rollouts=4, max_steps=40)
    out = folder / "run"
    argv = ["run", str(campaign), "--executor", "inprocess", "--out", str(out)]
    assert main([*argv, "--key", str(keys.private_path), "--quiet"]) == outcome_status(out)
    return out


def verify(target: Path, key: Path, *extra: str) -> int:
    return main(["verify", str(target), "--key", str(key), *extra])


def test_a_run_and_its_verdict_verify(run_dir: Path, keys, capsys) -> None:
    assert verify(run_dir, keys.public_path) == 0
    assert "4 traces re-evaluated" in capsys.readouterr().out
    assert verify(run_dir / "verdict.json", keys.public_path) == 0


def test_json_prints_the_verification_as_one_document(run_dir: Path, keys, capsys) -> None:
    from harness.provenance import code_identity
    from harness.verdict import default_registry_path

    registry = default_registry_path(keys.private_path)  # where the run registered
    argv = ["--replay", "2", "--trust-policy-code", "--registry", str(registry), "--json"]
    assert verify(run_dir, keys.public_path, *argv) == 0
    out, err = capsys.readouterr()
    doc = read_document(out, "verify", 0)
    predicate = statement_of(run_dir / "verdict.json")["predicate"]
    metrics = json.loads((run_dir / "metrics.json").read_text())
    assert (doc["valid"], doc["outcome"]) == (True, predicate["outcome"])
    assert (doc["checked"], doc["traces_reevaluated"], doc["run_dir"]) == ("run", 4, str(run_dir))
    assert doc["reasons"] == doc["unmet"] == []
    assert [(r["rule"], r["k"], r["n"]) for r in doc["requirements"]] == [
        (r["rule"], metrics["rules"][r["rule"]]["satisfied"], 4) for r in predicate["requirements"]
    ]
    assert doc["claim_level"] == min(r["confidence"] for r in predicate["requirements"])
    assert doc["code"]["digest"] == code_identity().digest
    assert doc["code"]["is_running_code"] is True
    assert doc["policy"] == {
        "kind": "callable",
        "name": predicate["policy"]["name"],
        "sha256": predicate["policy"]["digest"]["sha256"],
        "trust": "code",
        "sandboxed": True,
        "bound": True,
    }
    assert doc["rollouts"]["planned"] == doc["rollouts"]["complete"] == 4
    assert doc["env"] is None  # a harness backend: its code is the code digest's
    assert doc["registry"]["run"] == predicate["registry"]["run"]
    assert doc["registry_chain"]["path"] == str(registry)
    assert doc["registry_chain"]["lines_checked"] >= 2  # its registration and its outcome
    seeds = predicate["sampling"]["seeds"]
    assert [(r["seed"], r["identical"], r["difference"]) for r in doc["replayed"]] == [
        (seeds[r["index"]], True, None) for r in doc["replayed"]
    ]
    assert len({r["index"] for r in doc["replayed"]}) == 2
    # the lines printed on the way are on stderr
    assert f"registry {registry}: " in err
    shown = ", ".join(str(r["index"]) for r in doc["replayed"])
    assert f"replayed rollouts {shown} (chosen here at random)" in err
    assert "VALID" not in err


def test_json_a_requirement_not_met_is_exit_1_with_a_valid_document(
    run_dir: Path, keys, capsys
) -> None:
    outcome = statement_of(run_dir / "verdict.json")["predicate"]["outcome"]
    other = "inconclusive" if outcome != "inconclusive" else "certified"
    argv = ["--require-outcome", other, "--require-code", "0" * 64, "--json"]
    assert verify(run_dir / "verdict.json", keys.public_path, *argv) == 1
    doc = read_document(capsys.readouterr().out, "verify", 1)
    assert (doc["valid"], doc["outcome"]) == (True, outcome)
    assert doc["unmet"] == [
        f"--require-outcome {other}: the outcome is {outcome}",
        f"--require-code {'0' * 64}: the code digest is {doc['code']['digest']}",
    ]


def test_json_an_invalid_run_is_a_document_with_reasons_and_no_claim(
    run_dir: Path, keys, tmp_path: Path, capsys
) -> None:
    copy = tmp_path / "run"
    shutil.copytree(run_dir, copy)
    metrics = copy / "metrics.json"
    metrics.write_bytes(metrics.read_bytes().replace(b"{", b"{ ", 1))
    (copy / "planted\nINVALID.txt").write_text("not of the run")
    assert verify(copy, keys.public_path, "--json") == 1
    out, err = capsys.readouterr()
    doc = read_document(out, "verify", 1)
    assert (doc["valid"], doc["outcome"], doc["requirements"], doc["code"]) == (
        False,
        None,
        None,
        None,
    )
    assert doc["traces_reevaluated"] is None
    assert any("metrics.json" in reason for reason in doc["reasons"])
    planted = f"{copy / 'planted'}\\nINVALID.txt: not a file of the run; nothing vouches for it"
    assert doc["warnings"] == [planted.replace("\\n", "\n")]  # as it is, JSON escapes it
    assert f"WARNING {planted}\n" in err  # escaped on the terminal
    assert f"INVALID {copy}" not in err  # the report is the document


@pytest.mark.parametrize(
    ("factory", "same", "installed"),
    [
        ("json:loads", False, "differs"),
        ("json:loads", True, "matches"),
        ("no_such_pkg:f", False, "not_installed"),
    ],
)
def test_the_env_check_says_how_the_installed_package_compares(
    run_dir: Path, keys, factory: str, same: bool, installed: str
) -> None:
    """``env`` of the document: the bound env's package found here and hashed (the standard
    library's ``json`` stands in for an env package), or not found."""
    import dataclasses

    from harness.cli._verify import _env_check, _env_lines
    from harness.registry import env_code
    from harness.verdict import EnvCodeRecord, verify_run_dir

    vs = verify_run_dir(run_dir, keys.public_path).statement
    assert vs is not None
    here = env_code("x/y", "json:loads")
    assert here is not None
    digest = {"sha256": here.digest if same else "0" * 64}
    record = EnvCodeRecord.model_validate(
        {
            "backend": "x/y",
            "factory": factory,
            "package": factory.partition(":")[0],
            "digest": digest,
            "distribution": None,
            "version": None,
        }
    )
    predicate = vs.predicate.model_copy(update={"env_code": record})
    bound = dataclasses.replace(
        vs, statement=vs.statement.model_copy(update={"predicate": predicate})
    )
    env = _env_check(bound)
    assert env is not None
    assert (env["installed"], env["sha256"], env["error"]) == (installed, digest["sha256"], None)
    assert env["installed_sha256"] == (None if installed == "not_installed" else here.digest)
    warnings: list[str] = []
    (line,) = _env_lines(env, warnings)
    assert ("WARNING" in line) == (installed == "differs") == bool(warnings)


def test_json_bad_input_prints_nothing_on_stdout(tmp_path: Path, keys, capsys) -> None:
    assert verify(tmp_path / "nothing", keys.public_path, "--json") == 2
    out, err = capsys.readouterr()
    assert out == ""
    assert "no such run directory or verdict file" in err


def test_a_verdict_alone_verifies_its_signature(run_dir: Path, keys, tmp_path: Path, capsys):
    alone = tmp_path / "verdict.json"
    shutil.copy(run_dir / "verdict.json", alone)
    assert verify(alone, keys.public_path) == 0
    assert "signature, schema and consistency only" in capsys.readouterr().out
    other = tmp_path / "other.pt"
    other.write_bytes(b"another policy")
    assert verify(alone, keys.public_path, "--policy", str(other)) == 1
    assert "is not the verdict's subject" in capsys.readouterr().out
    assert verify(alone, keys.public_path, "--json") == 0
    doc = read_document(capsys.readouterr().out, "verify", 0)
    assert (doc["valid"], doc["target"], doc["run_dir"]) == (True, str(alone), None)
    assert (doc["checked"], doc["traces_reevaluated"], doc["replayed"]) == ("verdict", None, [])
    assert verify(alone, keys.public_path, "--policy", str(other), "--json") == 1
    doc = read_document(capsys.readouterr().out, "verify", 1)
    assert (doc["valid"], doc["outcome"]) == (False, None)
    (reason,) = doc["reasons"]
    assert reason.startswith(f"{other}: sha256 ")
    assert reason.endswith("is not the verdict's subject")


def test_another_key_fails(run_dir: Path, tmp_path: Path, capsys) -> None:
    other = generate_keypair(tmp_path)
    assert verify(run_dir, other.public_path) == 1
    assert "no signature by key" in capsys.readouterr().out


FILES = [
    "verdict.json",
    "metrics.json",
    "traces/rollout-00002.parquet",
    "rules.yaml",
    "manifest.json",
    "campaign.json",
    "campaign.yaml",
    "status.json",
]


@pytest.mark.parametrize("name", FILES)
def test_one_changed_byte_anywhere_fails_with_a_reason(
    run_dir: Path, keys, tmp_path: Path, capsys, name: str
) -> None:
    copy = tmp_path / "run"
    shutil.copytree(run_dir, copy)
    target = copy / name
    data = bytearray(target.read_bytes())
    positions = sorted({0, len(data) // 3, len(data) // 2, len(data) - 2})
    for pos in positions:
        changed = bytearray(data)
        changed[pos] ^= 0x01
        target.write_bytes(bytes(changed))
        assert verify(copy, keys.public_path) == 1, f"{name} byte {pos}"
        out = capsys.readouterr().out
        assert out.startswith("INVALID")
        assert len(out.splitlines()) >= 2  # at least one reason
    target.write_bytes(bytes(data))
    assert verify(copy, keys.public_path) == 0


def test_whitespace_outside_the_signed_payload_is_a_change_too(run_dir: Path, keys, tmp_path):
    copy = tmp_path / "run"
    shutil.copytree(run_dir, copy)
    verdict = copy / "verdict.json"
    verdict.write_text(verdict.read_text().replace("\n  ", "\n\t", 1))
    assert verify(copy, keys.public_path) == 1


def test_a_missing_target_is_bad_input(tmp_path: Path, keys) -> None:
    assert verify(tmp_path / "nothing", keys.public_path) == 2


def test_a_run_with_incomplete_rollouts_verifies(tmp_path: Path, keys, capsys) -> None:
    from harness.registry import register_backend, unregister_backend

    campaign = write_campaign(tmp_path, rollouts=4, max_steps=40)
    campaign.write_text(campaign.read_text().replace("pybullet/turtlebot3-nav", "test/nan-nav"))
    out = tmp_path / "run"
    argv = ["run", str(campaign), "--executor", "inprocess", "--out", str(out), "--quiet"]
    register_backend("test/nan-nav", "tests.harness.execution.nan_backend:make_env", replace=True)
    try:  # rollouts with an odd seed get a NaN signal from the backend: incomplete
        assert main([*argv, "--key", str(keys.private_path)]) == 3
    finally:
        unregister_backend("test/nan-nav")
    capsys.readouterr()
    assert verify(out, keys.public_path) == 0
    assert "outcome inconclusive" in capsys.readouterr().out


def test_a_run_with_rollouts_the_policy_failed_verifies_and_says_so(
    tmp_path: Path, keys, capsys
) -> None:
    campaign = write_campaign(tmp_path, policy="bad_action", rollouts=4, max_steps=40)
    out = tmp_path / "run"
    argv = ["run", str(campaign), "--executor", "inprocess", "--out", str(out), "--quiet"]
    assert main([*argv, "--key", str(keys.private_path)]) == 1  # 2 of 4 at best: not 0.5
    capsys.readouterr()
    assert verify(out, keys.public_path, "--replay", "4", "--trust-policy-code") == 0
    text = capsys.readouterr().out
    assert "outcome not_certified, 2 traces re-evaluated" in text
    assert "4 planned, 2 complete, 2 failed by the policy, 0 incomplete" in text
    assert "replayed rollouts 0, 1, 2, 3" in text
    assert verify(out, keys.public_path, "--json") == 0
    rollouts = read_document(capsys.readouterr().out, "verify", 0)["rollouts"]
    assert (rollouts["planned"], rollouts["complete"], rollouts["policy_failed"]) == (4, 2, 2)


def test_one_scenario_drawn_for_every_seed_verifies_with_notes(
    tmp_path: Path, keys, capsys
) -> None:
    """Seeds that draw the same scenario give identical traces: a note, never INVALID (the
    shipped TurtleBot3 campaigns' grid goals repeat within 100 rollouts)."""
    campaign = write_campaign(tmp_path, rollouts=4, max_steps=30)
    text = campaign.read_text().replace(
        "start_yaw: {uniform: [-3.14, 3.14]}",
        "start_yaw: {choice: [0.5]}\n    goal: {choice: [[0.5, 0.0]]}",
    )
    campaign.write_text(text.replace("seed: 7", "seed: 7\n  strategy: random"))
    out = tmp_path / "run"
    argv = ["run", str(campaign), "--executor", "inprocess", "--out", str(out), "--quiet"]
    overrides = ["--set", "scenario.params.layout=empty"]
    assert main([*argv, *overrides, "--key", str(keys.private_path)]) == outcome_status(out)
    capsys.readouterr()
    assert verify(out, keys.public_path) == 0
    printed = capsys.readouterr().out
    assert printed.startswith(f"VALID   {out}")
    # (rollouts in other batch slots differ in the last bits: docs/run-output.md)
    assert re.search(r"note    rollout \d holds the same signal data as rollout \d", printed)
    assert verify(out, keys.public_path, "--json") == 0
    stdout, err = capsys.readouterr()
    notes = read_document(stdout, "verify", 0)["notes"]
    assert notes
    assert [f"note    {n}" for n in notes] == re.findall(r"note    .*", printed)
    assert [f"note    {n}" for n in notes] == re.findall(r"note    .*", err)
