"""``rover-harness verify`` rejects what a forger holding the signing key can make (issue 9).

Every forgery starts from a real PyBullet run (12 rollouts; Don't Linger 6/12, lower bound
0.288 < 0.5: NOT_CERTIFIED) and is made with the harness's own functions (``forgery.py``):
re-signed with the key, metrics, manifest and status rebuilt to match.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import shutil
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from harness.cli import main
from harness.provenance import code_identity
from harness.traces import read_parquet
from harness.verdict import generate_keypair
from tests.harness.cli.forgery import (
    archived,
    outcome_status,
    rebuild,
    redecide,
    relabel,
    resign,
    set_campaign_content,
    statement_of,
    write_parquet_v2,
)
from tests.harness.execution.conftest import write_campaign

pytestmark = pytest.mark.pybullet

REPO = Path(__file__).resolve().parents[3]
RULE = "dont_linger_near_obstacle"


@pytest.fixture(scope="module")
def keys(tmp_path_factory: pytest.TempPathFactory):
    return generate_keypair(tmp_path_factory.mktemp("keys"))


@pytest.fixture(scope="module")
def failing(tmp_path_factory: pytest.TempPathFactory, keys) -> Path:
    """A genuine NOT_CERTIFIED run: 6 of 12 rollouts linger near an obstacle."""
    folder = tmp_path_factory.mktemp("failing")
    campaign = write_campaign(folder, rollouts=12, max_steps=120)
    out = folder / "runs" / "first"
    argv = ["run", str(campaign), "--executor", "inprocess", "--out", str(out), "--quiet"]
    assert main([*argv, "--key", str(keys.private_path)]) == 1
    return out


@pytest.fixture
def run(failing: Path, tmp_path: Path) -> Path:
    copy = tmp_path / "run"
    shutil.copytree(failing, copy)
    return copy


def verify(target: Path, keys, *extra: str) -> int:
    code = ["--trust-policy-code"] if "--replay" in extra else []  # the runs' callable is code
    return main(["verify", str(target), "--key", str(keys.public_path), *extra, *code])


def passing_and_failing(run: Path) -> tuple[list[int], list[int]]:
    p = statement_of(run / "verdict.json")["predicate"]
    (req,) = p["requirements"]
    assert (req["k"], req["n"], req["status"]) == (6, 12, "failed")
    rho = {
        t: read_parquet(run / "traces" / f"rollout-{t:05d}.parquet") for t in range(12)
    }  # which ones fail is what the archive's metrics say; recompute from the rule itself
    from harness.metrics import evaluate
    from harness.rules import load_rules

    ruleset = load_rules(run / "rules.yaml")
    matrix = evaluate(ruleset, [rho[i] for i in range(12)])
    column = list(matrix.rule_ids).index(RULE)
    ok = [i for i in range(12) if matrix.satisfied[i, column]]
    return ok, [i for i in range(12) if i not in ok]


def test_the_genuine_run_is_valid_and_not_certified(failing: Path, keys, capsys) -> None:
    assert verify(failing, keys) == 0
    out = capsys.readouterr().out
    assert out.startswith(f"VALID   {failing}: outcome not_certified, 12 traces re-evaluated")
    assert f"failed    {RULE}: 6/12 satisfied, lower bound 0.2882 at confidence 0.9" in out
    assert "claim level 0.9 (the weakest confidence)" in out
    assert "libraries: pybullet " in out
    assert "; the code running this verify)" in out


# 1 --------------------------------------------------------------------------------------------
def test_a_lone_verdict_cannot_claim_an_outcome_its_signed_counts_do_not_give(
    run: Path, keys, tmp_path: Path, capsys
) -> None:
    alone = tmp_path / "alone" / "verdict.json"
    alone.parent.mkdir()
    shutil.copy(run / "verdict.json", alone)

    def certify(st: dict) -> None:
        st["predicate"]["outcome"] = "certified"
        st["predicate"]["requirements"][0].update(status="passed", passed=True)

    resign(alone, keys.private_path, certify)
    capsys.readouterr()
    assert verify(alone, keys) == 1
    out = capsys.readouterr().out
    assert out.startswith(f"INVALID {alone}")
    assert "recorded passed with lower bound 0.288" in out
    assert "k=6, n=12 give failed" in out


# 2 --------------------------------------------------------------------------------------------
def test_the_archive_must_cover_exactly_the_planned_rollouts(run: Path, keys, capsys) -> None:
    ok, bad = passing_and_failing(run)
    traces = archived(run)
    st = rebuild(run, keys.private_path, {i: traces[i] for i in ok})
    assert st["predicate"]["outcome"] == "certified"  # 6/6 at 90 %: 0.681 >= 0.5
    capsys.readouterr()
    assert verify(run, keys) == 1
    out = capsys.readouterr().out
    assert f"rollouts {', '.join(map(str, bad))} of the 12 planned are neither archived" in out
    assert verify(run / "verdict.json", keys) == 1  # the file alone too
    loose = run.parent / "loose"
    loose.mkdir()
    shutil.copy(run / "verdict.json", loose / "verdict.json")
    capsys.readouterr()
    assert verify(loose / "verdict.json", keys) == 1  # and carried off on its own
    assert "neither archived nor listed as incomplete" in capsys.readouterr().out


def test_incomplete_rollouts_must_carry_their_planned_seeds(run: Path, keys, capsys) -> None:
    ok, bad = passing_and_failing(run)
    traces = archived(run)
    rebuild(run, keys.private_path, {i: traces[i] for i in ok})
    seeds = statement_of(run / "verdict.json")["predicate"]["sampling"]["seeds"]

    def crashed(st: dict) -> None:
        p = st["predicate"]
        p["rollouts"]["incomplete"] = [
            {"index": i, "seed": seeds[i] + 1, "reason": "crashed: lost"} for i in bad
        ]
        redecide(p, {RULE: (6, 6)}, len(bad))

    resign(run / "verdict.json", keys.private_path, crashed)
    capsys.readouterr()
    assert verify(run / "verdict.json", keys) == 1
    assert f"incomplete rollout {bad[0]}: seed {seeds[bad[0]] + 1}" in capsys.readouterr().out


# 3 --------------------------------------------------------------------------------------------
@pytest.mark.slow
def test_the_verdict_binds_the_code_that_produced_the_evidence(
    tmp_path: Path, keys, capsys
) -> None:
    """A run from an edited checkout (recorded goal_dist forced to 0) names its own code."""
    src = tmp_path / "src"
    for package in ("harness", "backends"):
        shutil.copytree(REPO / package, src / package, ignore=shutil.ignore_patterns("__pycache__"))
    git = ["git", "-C", str(src), "-c", "user.name=t", "-c", "user.email=t@t"]
    subprocess.run([*git, "init", "-q"], check=True)
    subprocess.run([*git, "add", "-A"], check=True)
    subprocess.run([*git, "commit", "-qm", "as released"], check=True)
    recorder = src / "harness" / "recording.py"
    text = recorder.read_text()
    anchor = "        row = len(self._rows)\n"
    assert anchor in text
    forced = '        if "goal_dist" in self.names:\n'
    forced += '            matrix[:, self.names.index("goal_dist")] = 0.0\n'
    recorder.write_text(text.replace(anchor, forced + anchor))
    campaign = write_campaign(tmp_path, rollouts=4, max_steps=40)
    out = tmp_path / "run"
    env = {**os.environ, "PYTHONPATH": f"{src}{os.pathsep}{REPO}"}
    argv = ["run", str(campaign), "--executor", "inprocess", "--out", str(out)]
    done = subprocess.run(
        [sys.executable, "-m", "harness", *argv, "--key", str(keys.private_path), "--quiet"],
        cwd=src, env=env, capture_output=True, text=True, timeout=300, check=False,
    )  # fmt: skip
    assert done.returncode == outcome_status(out), done.stderr
    code = statement_of(out / "verdict.json")["predicate"]["code"]
    assert code["dirty"] is True
    assert code["digest"] != code_identity().digest
    assert read_parquet(out / "traces" / "rollout-00000.parquet").signals["goal_dist"].max() == 0
    capsys.readouterr()
    assert verify(out, keys) == 0  # the archive agrees with itself ...
    shown = capsys.readouterr().out
    assert f"code {code['digest']} ({code['files']} files" in shown
    assert "dirty checkout; NOT the code running this verify" in shown
    assert verify(out, keys, "--require-code", code_identity().digest) == 1  # ... not our code
    assert "NOT MET --require-code" in capsys.readouterr().out
    assert verify(out, keys, "--replay", "1") == 1  # and the released code does not reproduce it
    assert "'goal_dist' archived 0.0, replayed" in capsys.readouterr().out


# 4 --------------------------------------------------------------------------------------------
def _swap_failing_for_copies(run: Path, keys, nudge: float) -> list[int]:
    """Failing traces replaced by relabelled (optionally nudged) copies of passing ones, then a
    genuine ``run --resume`` signs the result."""
    from harness.execution import RolloutResult, RolloutStatus, RunDir

    ok, bad = passing_and_failing(run)
    traces = archived(run)
    for n, i in enumerate(bad):
        source = traces[ok[n % len(ok)]]
        signals = {k: v.copy() for k, v in source.signals.items()}
        signals["goal_dist"] = signals["goal_dist"] + nudge
        nudged = replace(source, signals=signals)
        copy = relabel(nudged, traces[i])
        RunDir(run).persist(RolloutResult(i, int(copy.meta["seed"]), RolloutStatus.OK, trace=copy))
    for name in ("verdict.json", "metrics.json", "manifest.json", "status.json"):
        (run / name).unlink()
    argv = ["run", str(run / "campaign.yaml"), "--executor", "inprocess", "--resume", str(run)]
    assert main([*argv, "--quiet", "--key", str(keys.private_path)]) == 0  # CERTIFIED, for real
    return bad


def test_copied_traces_under_other_scenarios_are_invalid_without_replay(
    run: Path, keys, capsys
) -> None:
    # Identical signal data under a different recorded goal cannot come from a deterministic
    # simulator: a copy, rejected from the archive alone.
    bad = _swap_failing_for_copies(run, keys, nudge=0.0)
    capsys.readouterr()
    assert verify(run, keys) == 1
    out = capsys.readouterr().out
    assert out.startswith(f"INVALID {run}")
    assert re.search(
        rf"rollout {bad[0]} holds the same signal data as rollout \d+, whose recorded scenario "
        "differs: a copied trace",
        out,
    )


def test_replay_catches_traces_that_are_not_what_the_policy_does(run: Path, keys, capsys) -> None:
    _swap_failing_for_copies(run, keys, nudge=1e-9)  # no longer byte-for-byte copies
    capsys.readouterr()
    assert verify(run, keys) == 0  # the archive is self-consistent ...
    assert verify(run, keys, "--replay", "12") == 1  # ... but not reproducible
    out = capsys.readouterr().out
    assert "replay of rollout" in out
    assert "archived" in out
    assert "replayed" in out


def test_replaying_a_genuine_run_is_bit_identical(failing: Path, keys, capsys) -> None:
    capsys.readouterr()
    assert verify(failing, keys, "--replay", "3") == 0
    assert verify(failing, keys, "--replay", "12") == 0  # every unit, rollouts side by side
    out = capsys.readouterr().out
    assert "(chosen here at random)" in out
    assert "batch 2" in out  # the effective batch the verdict records


# 5 --------------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("change", "key"),
    [("confidence: 0.9", "confidence: 0.000001"), ("threshold: 0.5", "threshold: 0")],
)
def test_weak_claims_are_refused_unless_the_campaign_allows_them(
    tmp_path: Path, keys, capsys, change: str, key: str
) -> None:
    campaign = write_campaign(tmp_path, rollouts=4, max_steps=40)
    campaign.write_text(campaign.read_text().replace(change, key))
    argv = ["run", str(campaign), "--executor", "inprocess", "--quiet"]
    argv += ["--key", str(keys.private_path), "--out", str(tmp_path / "r")]
    assert main(argv) == 2
    assert "allow_weak_claims: true" in capsys.readouterr().err
    assert not (tmp_path / "r").exists()
    campaign.write_text(campaign.read_text() + "allow_weak_claims: true\n")
    assert main(argv) == outcome_status(tmp_path / "r")
    capsys.readouterr()
    assert verify(tmp_path / "r", keys) == 0
    out = capsys.readouterr().out
    assert "WARNING the campaign allows weak claims" in out
    assert "the bounds are not simultaneous" in out


def test_a_resigned_weak_claim_does_not_follow_from_the_campaign(run: Path, keys, capsys) -> None:
    def weaken(st: dict) -> None:
        p = st["predicate"]
        content = p["campaign"]["content"]
        content["requirements"][0]["confidence"] = 0.000001
        set_campaign_content(p, content)
        p["requirements"][0]["confidence"] = 0.000001
        redecide(p, {RULE: (6, 12)}, 0)

    st = resign(run / "verdict.json", keys.private_path, weaken)
    assert st["predicate"]["outcome"] == "certified"
    capsys.readouterr()
    assert verify(run / "verdict.json", keys) == 1
    assert "campaign.content is not the campaign" in capsys.readouterr().out

    def weaken_the_file_too(st: dict) -> None:
        source = st["predicate"]["campaign"]["source"]
        source["text"] = source["text"].replace("confidence: 0.9", "confidence: 0.000001")
        source["sha256"] = hashlib.sha256(source["text"].encode()).hexdigest()

    resign(run / "verdict.json", keys.private_path, weaken_the_file_too)
    capsys.readouterr()
    assert verify(run / "verdict.json", keys) == 1
    out = capsys.readouterr().out
    assert "the campaign file embedded in the verdict does not load" in out
    assert "verdict.json#campaign.source.text:" in out
    assert "allow_weak_claims: true" in out


# 6 --------------------------------------------------------------------------------------------
def test_the_effective_campaign_is_rederived_from_the_campaign_file(
    run: Path, keys, capsys
) -> None:
    def lower(st: dict) -> None:
        p = st["predicate"]
        content = p["campaign"]["content"]
        content["requirements"][0]["min_satisfaction"] = 0.05
        set_campaign_content(p, content)
        p["requirements"][0]["threshold"] = 0.05
        redecide(p, {RULE: (6, 12)}, 0)

    st = resign(run / "verdict.json", keys.private_path, lower)
    assert st["predicate"]["outcome"] == "certified"
    capsys.readouterr()
    assert verify(run, keys) == 1
    out = capsys.readouterr().out
    assert (
        "campaign.content is not the campaign the embedded campaign file and overrides give" in out
    )
    assert "requirements: the verdict says" in out


# 7 --------------------------------------------------------------------------------------------
def test_only_the_canonical_base64_we_write_verifies(run: Path, keys, capsys) -> None:
    verdict = run / "verdict.json"
    envelope = json.loads(verdict.read_text())
    payload = envelope["payload"]
    assert "+" in payload or "/" in payload
    for swapped in (
        payload.replace("+", "-"),
        payload.replace("/", "_"),
        payload.rstrip("=") + "A",
    ):
        if swapped == payload:
            continue
        verdict.write_text(
            json.dumps({**envelope, "payload": swapped}, indent=2, sort_keys=True) + "\n"
        )
        capsys.readouterr()
        assert verify(run, keys) == 1
        assert "base64" in capsys.readouterr().out


# 8 --------------------------------------------------------------------------------------------
def test_a_verdict_lists_the_registered_runs_of_its_claim_and_verify_registry_checks_them(
    failing: Path, keys, tmp_path: Path, capsys
) -> None:
    again = tmp_path / "elsewhere" / "renamed"  # another --out root and name hide nothing
    argv = ["run", str(failing / "campaign.yaml"), "--executor", "inprocess", "--out", str(again)]
    status = main([*argv, "--set", "sampling.seed=8", "--quiet", "--key", str(keys.private_path)])
    assert status == outcome_status(again)
    p = statement_of(again / "verdict.json")["predicate"]
    first = statement_of(failing / "verdict.json")["predicate"]["registry"]["run"]
    listed = {r["run"]: r for r in p["registry"]["registered"]}
    assert listed[first]["outcome"] == "not_certified"
    assert listed[first]["spends"]
    assert p["registry"]["registered"][-1]["run"] == p["registry"]["run"]
    assert p["registry"]["spent"]["dont_linger_near_obstacle"] >= 0.2 - 1e-9  # 2 runs at α 0.1
    capsys.readouterr()
    assert verify(again, keys) == 0
    out = capsys.readouterr().out
    assert f"issued {p['issued_at']}" in out
    assert f"registry: run {p['registry']['run']}; {len(listed)} registered run(s)" in out
    assert f"run {first} registered " in out
    assert "outcome not_certified" in out
    registry = keys.private_path.with_name("rover.runs.jsonl")
    assert verify(again, keys, "--registry", str(registry)) == 0
    assert "lines checked, chain and signatures valid" in capsys.readouterr().out
    lines = registry.read_bytes().splitlines(keepends=True)
    dropped = tmp_path / "dropped.jsonl"
    dropped.write_bytes(b"".join(lines[:1] + lines[2:]))
    assert verify(again, keys, "--registry", str(dropped)) == 1
    assert "the run registry is INVALID: line 2" in capsys.readouterr().out


# 9 --------------------------------------------------------------------------------------------
def test_exit_status_is_validity_and_require_outcome_gates(failing: Path, keys, tmp_path) -> None:
    assert verify(failing, keys) == 0  # a valid NOT_CERTIFIED verdict is valid
    assert verify(failing, keys, "--require-outcome", "not_certified") == 0
    assert verify(failing, keys, "--require-outcome", "certified") == 1
    assert verify(tmp_path / "nothing", keys) == 2
    bad_key = tmp_path / "bad.pub"
    bad_key.write_text("not a key")
    assert main(["verify", str(failing), "--key", str(bad_key)]) == 2
    assert verify(failing / "verdict.json", keys, "--replay", "-1") == 2


# archive ---------------------------------------------------------------------------------------
def test_a_verdict_whose_run_directory_is_incomplete_is_invalid(run: Path, keys, capsys) -> None:
    shutil.rmtree(run / "traces")
    (run / "metrics.json").unlink()
    for target in (run, run / "verdict.json"):
        capsys.readouterr()
        assert verify(target, keys) == 1
        out = capsys.readouterr().out
        assert "the run directory is incomplete: missing metrics.json, traces/" in out


@pytest.mark.parametrize(
    ("edit", "fragment"),
    [
        (lambda p: p["campaign"].pop("source"), ": predicate.campaign.source: required key"),
        (lambda p: p.update(rules=["x"]), ": predicate.rules: expected an object, found ['x']"),
        (lambda p: p["code"].update(dirty="no"), ": predicate.code.dirty: expected"),
        (lambda p: p["requirements"][0].update(k=True), ": predicate.requirements[0].k: expected"),
        (lambda p: p.update(extra=1), ": predicate.extra: unknown key 'extra'; expected one of"),
    ],
)
def test_malformed_but_signed_predicates_are_invalid_with_the_key_path(
    run: Path, keys, capsys, edit, fragment: str
) -> None:
    resign(run / "verdict.json", keys.private_path, lambda st: edit(st["predicate"]))
    capsys.readouterr()
    assert verify(run, keys) == 1
    out = capsys.readouterr().out
    assert "does not follow the predicate schema" in out
    assert fragment in out


def test_replay_command_reproduces_one_rollout_and_names_the_first_difference(
    run: Path, keys, tmp_path: Path, capsys
) -> None:
    record = tmp_path / "again.parquet"
    argv = ["replay", str(run), "rollout-00003", "--key", str(keys.public_path)]
    argv.append("--trust-policy-code")  # the run's callable is code: it runs in the sandbox
    assert main([*argv, "--record", str(record)]) == 0
    assert "IDENTICAL rollout 3" in capsys.readouterr().out
    original = read_parquet(run / "traces" / "rollout-00003.parquet")
    assert read_parquet(record).digest() == original.digest()
    signals = {k: v.copy() for k, v in original.signals.items()}
    signals["obstacle_dist"][5] = np.nextafter(signals["obstacle_dist"][5], np.inf)
    changed = replace(original, signals=signals)
    traces = archived(run)
    traces[3] = changed
    rebuild(run, keys.private_path, traces)
    capsys.readouterr()
    assert main(["replay", str(run), "3", "--trust-policy-code"]) == 1  # without --key: read
    out = capsys.readouterr().out
    assert "read without checking its signature" in out
    assert "DIFFERENT rollout 3" in out
    assert "sample 5 (t = " in out
    assert "'obstacle_dist' archived" in out
    assert main(["replay", str(run), "12"]) == 2  # not planned
    assert main(["replay", str(run), "x7"]) == 2


def test_a_run_archived_before_structured_parameters_still_verifies(
    run: Path, keys, capsys
) -> None:
    """Traces written as rover.trace version 2 (parameters as JSON text in meta) verify, and a
    parameter that is not the plan's is still caught in that older form."""
    import pyarrow.parquet as pq

    traces = archived(run)
    assert all(t.params for t in traces.values())  # the campaign varies start_yaw
    rebuild(run, keys.private_path, traces, write=write_parquet_v2)
    first = run / "traces" / "rollout-00000.parquet"
    meta = json.loads(pq.read_schema(first).metadata[b"rover.trace"])
    assert (meta["version"], "params" in meta, isinstance(meta["meta"]["params"], str)) == (
        2,
        False,
        True,
    )
    capsys.readouterr()
    assert verify(run, keys) == 0
    traces[0] = replace(traces[0], params={**traces[0].params, "start_yaw": 0.125})
    rebuild(run, keys.private_path, traces, write=write_parquet_v2)
    capsys.readouterr()
    assert verify(run, keys) == 1
    assert '"start_yaw": 0.125' in capsys.readouterr().out
