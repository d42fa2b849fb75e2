"""``rover-harness replay``: incomplete rollouts, hostile input, and the policy it must use."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from harness.cli import main
from harness.verdict import generate_keypair
from tests.harness.cli.json_doc import read_document
from tests.harness.execution.conftest import write_campaign

pytestmark = pytest.mark.pybullet


@pytest.fixture(scope="module")
def inconclusive(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """A run in which the backend gives rollouts with an odd seed a NaN signal (incomplete)."""
    from harness.registry import register_backend

    register_backend(
        "test/nan-nav", "tests.harness.execution.nan_backend:make_env", replace=True
    )  # kept for the module: the replays build the same backend
    folder = tmp_path_factory.mktemp("bad")
    keys = generate_keypair(folder / "keys")
    campaign = write_campaign(folder, rollouts=4, max_steps=40)
    campaign.write_text(campaign.read_text().replace("pybullet/turtlebot3-nav", "test/nan-nav"))
    out = folder / "run"
    argv = ["run", str(campaign), "--executor", "inprocess", "--out", str(out), "--quiet"]
    assert (
        main(
            [
                *argv,
                "--key",
                str(keys.private_path),
                "--set",
                "requirements[0].min_satisfaction=0.05",
            ]
        )
        == 3
    )
    return out, keys.public_path


def test_an_incomplete_rollout_replays_as_incomplete(inconclusive, capsys) -> None:
    run, key = inconclusive
    status = json.loads((run / "status.json").read_text())
    lost = status["incomplete"][0]["index"]
    kept = next(i for i in range(4) if i not in {r["index"] for r in status["incomplete"]})
    code = "--trust-policy-code"  # the run's callable is code: replay runs it in the sandbox
    assert main(["replay", str(run), str(lost), "--key", str(key), code]) == 0
    out = capsys.readouterr().out
    assert f"IDENTICAL rollout {lost}" in out
    assert "incomplete again, as the archive lists it" in out
    assert main(["replay", str(run), str(kept), "--key", str(key), code]) == 0
    assert "the replay is bit-identical to the archive" in capsys.readouterr().out


def test_json_prints_the_comparison_as_one_document(inconclusive, tmp_path: Path, capsys) -> None:
    run, key = inconclusive
    status = json.loads((run / "status.json").read_text())
    lost = status["incomplete"][0]
    kept = next(i for i in range(4) if i not in {r["index"] for r in status["incomplete"]})
    code = "--trust-policy-code"
    record = tmp_path / "lost.parquet"
    argv = ["replay", str(run), str(lost["index"]), "--key", str(key), code, "--json"]
    assert main([*argv, "--record", str(record)]) == 0
    out, err = capsys.readouterr()
    doc = read_document(out, "replay", 0)
    assert doc == {
        "format": "rover-harness/replay-output/v1",
        "identical": True,
        "rollout": lost["index"],
        "seed": lost["seed"],
        "slot": lost["index"] % 2,
        "batch": 2,
        "incomplete_again": True,
        "difference": None,
        "run_dir": str(run),
        "recorded": None,  # no trace to write
        "signature_checked": True,
        "exit_status": 0,
    }
    assert not record.exists()
    assert err == ""
    record = tmp_path / "kept.parquet"
    assert main(["replay", str(run), str(kept), code, "--record", str(record), "--json"]) == 0
    out, err = capsys.readouterr()
    doc = read_document(out, "replay", 0)
    assert (doc["identical"], doc["incomplete_again"], doc["rollout"]) == (True, False, kept)
    assert (doc["recorded"], doc["signature_checked"]) == (str(record), False)
    from harness.traces import read_parquet

    archived = read_parquet(run / "traces" / f"rollout-{kept:05d}.parquet")
    assert read_parquet(record).digest() == archived.digest()
    assert err.splitlines() == [
        f"note: {run / 'verdict.json'} read without checking its signature (no --key)",
        f"recorded the replayed trace in {record}",
    ]


def test_json_a_replay_that_differs_is_exit_1_with_the_difference(
    inconclusive, tmp_path: Path, capsys
) -> None:
    """An archived trace changed in one bit (no --key: the verdict is read as it is)."""
    import shutil
    from dataclasses import replace

    import numpy as np

    from harness.traces import read_parquet, write_parquet

    run = tmp_path / "run"
    shutil.copytree(inconclusive[0], run)
    status = json.loads((run / "status.json").read_text())
    kept = next(i for i in range(4) if i not in {r["index"] for r in status["incomplete"]})
    path = run / "traces" / f"rollout-{kept:05d}.parquet"
    trace = read_parquet(path)
    signals = {k: v.copy() for k, v in trace.signals.items()}
    signals["obstacle_dist"][3] = np.nextafter(signals["obstacle_dist"][3], np.inf)
    write_parquet(replace(trace, signals=signals), path)
    assert main(["replay", str(run), str(kept), "--trust-policy-code", "--json"]) == 1
    doc = read_document(capsys.readouterr().out, "replay", 1)
    assert (doc["identical"], doc["incomplete_again"], doc["recorded"]) == (False, False, None)
    assert "sample 3 (t = " in doc["difference"]
    assert "'obstacle_dist' archived" in doc["difference"]


def test_json_bad_input_prints_nothing_on_stdout(inconclusive, tmp_path: Path, capsys) -> None:
    run, _ = inconclusive
    assert main(["replay", str(run), "0", "--record", str(tmp_path / "x.csv"), "--json"]) == 2
    out, err = capsys.readouterr()
    assert out == ""
    assert "expected a path ending in .parquet" in err


def test_a_rollout_the_policy_failed_replays_to_the_same_failure_and_partial_trace(
    tmp_path: Path, capsys
) -> None:
    keys = generate_keypair(tmp_path / "keys")
    campaign = write_campaign(tmp_path, policy="bad_action", rollouts=4, max_steps=40)
    out = tmp_path / "run"
    argv = ["run", str(campaign), "--executor", "inprocess", "--out", str(out), "--quiet"]
    assert main([*argv, "--key", str(keys.private_path)]) == 1
    status = json.loads((out / "status.json").read_text())
    assert [r["index"] for r in status["policy_failed"]] == [1, 3]
    capsys.readouterr()
    replay = ["replay", str(out), "1", "--key", str(keys.public_path), "--trust-policy-code"]
    assert main(replay) == 0
    assert "IDENTICAL rollout 1" in capsys.readouterr().out


def test_a_policy_other_than_the_subject_is_unusable_input(inconclusive, tmp_path, capsys) -> None:
    run, key = inconclusive
    other = tmp_path / "policy.zip"
    other.write_bytes(b"not the policy")
    code = "--trust-policy-code"
    assert main(["replay", str(run), "0", "--policy", str(other)]) == 2
    assert "pass --trust-policy-code" in capsys.readouterr().err
    assert main(["replay", str(run), "0", "--policy", str(other), code]) == 2
    assert "callable" in capsys.readouterr().err
    assert main(["replay", str(tmp_path), "0"]) == 2  # not a run directory
    assert main(["replay", str(run), "-1"]) == 2
    assert main(["replay", str(run), "0", "--record", str(tmp_path)]) == 2  # a directory
    assert "expected a file path" in capsys.readouterr().err
    assert main(["replay", str(run), "0", "--record", str(tmp_path / "x.csv")]) == 2
    assert "expected a path ending in .parquet" in capsys.readouterr().err
    assert not (tmp_path / "x.csv").exists()
    capsys.readouterr()
    argv = ["verify", str(run), "--key", str(key), "--replay", "2", "--policy", str(other), code]
    assert main(argv) == 1  # a --policy that is not the subject fails the verification
    assert "is not the verdict's subject" in capsys.readouterr().out


def test_the_policy_path_is_read_as_the_campaign_states_it_from_any_folder(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys
) -> None:
    """``policy.path: ../models/x.zip`` is relative to the campaign file's folder: a replay
    from another folder (the repository root, the README's) finds the same checkpoint."""
    import shutil

    from harness.verdict import verify_run_dir

    root = Path(__file__).resolve().parents[3]
    (tmp_path / "models").mkdir()
    shutil.copy(root / "models" / "turtlebot3_post.zip", tmp_path / "models" / "post.zip")
    (tmp_path / "campaigns").mkdir()
    campaign = tmp_path / "campaigns" / "post.yaml"
    campaign.write_text(
        (root / "campaigns" / "turtlebot_cert_post.yaml")
        .read_text()
        .replace("../models/turtlebot3_post.zip", "../models/post.zip")
        .replace("../specs/", f"{root}/specs/")
    )
    keys = generate_keypair(tmp_path / "keys")
    out = tmp_path / "run"
    monkeypatch.chdir(tmp_path / "campaigns")
    argv = ["run", "post.yaml", "--executor", "inprocess", "--out", str(out), "--quiet"]
    argv += ["--key", str(keys.private_path), "--set", "sampling.rollouts=14"]
    argv += ["--set", "scenario.params.max_steps=40"]
    assert main(argv) in (0, 1)
    statement = verify_run_dir(out, keys.public_path).statement
    assert statement is not None
    assert statement.predicate.campaign.source.path == str(campaign)
    (tmp_path / "a" / "b").mkdir(parents=True)  # where ../models/post.zip is not
    monkeypatch.chdir(tmp_path / "a" / "b")
    capsys.readouterr()
    assert main(["replay", str(out), "4", "--key", str(keys.public_path)]) == 0
    assert "IDENTICAL rollout 4" in capsys.readouterr().out
