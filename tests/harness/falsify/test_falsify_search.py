"""Falsification on PyBullet: counterexamples ranked with seed, parameters and trace; no verdict."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from harness.campaign import load_campaign
from harness.cli import main
from harness.execution import InProcessExecutor, RayExecutor
from harness.falsify import FALSIFICATION_FORMAT, NOTE, falsify
from harness.traces import read_parquet
from tests.harness.cli.json_doc import read_document
from tests.harness.execution.conftest import write_campaign

pytestmark = pytest.mark.pybullet

RULE = "dont_linger_near_obstacle"


@pytest.fixture(scope="module")
def campaign_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    # the campaign varies start_yaw over the full turn; goals are drawn by each rollout's seed
    return write_campaign(tmp_path_factory.mktemp("falsify"), rollouts=6, max_steps=60)


@pytest.fixture(scope="module")
def searched(campaign_file: Path, tmp_path_factory: pytest.TempPathFactory):
    out = tmp_path_factory.mktemp("search") / "run"
    campaign = load_campaign(campaign_file)
    result = falsify(
        campaign, executor=InProcessExecutor(), out_dir=out, rule=RULE, budget=10, population=4
    )
    return result, json.loads((out / "falsification.json").read_text())


def test_the_search_writes_its_own_run_directory_marked_as_search(searched) -> None:
    result, doc = searched
    assert doc["format"] == FALSIFICATION_FORMAT
    assert doc["kind"] == "search"
    assert doc["note"] == NOTE
    assert doc["rule"] == RULE
    assert doc["rollouts"] == 10
    assert [e["index"] for e in doc["evaluations"]] == list(range(10))
    assert [e["generation"] for e in doc["evaluations"]] == [0] * 4 + [1] * 4 + [2] * 2
    assert not (result.run_dir / "verdict.json").exists()  # never a verdict
    assert not (result.run_dir / "metrics.json").exists()  # never a satisfaction rate


def test_counterexamples_are_ranked_with_parameters_seed_and_trace(searched) -> None:
    result, doc = searched
    rho = [e["robustness"] for e in doc["evaluations"] if e["status"] == "ok"]
    ranked = doc["counterexamples"]
    assert [c["robustness"] for c in ranked] == sorted(r for r in rho if r < 0)
    assert [c["rank"] for c in ranked] == list(range(1, len(ranked) + 1))
    for c in ranked:
        trace = read_parquet(result.run_dir / c["trace"])
        assert trace.meta["seed"] == c["seed"]
        assert -3.14 <= c["params"]["start_yaw"] <= 3.14
    first = doc["first_violation"]
    assert first == (min(c["index"] for c in ranked) + 1 if ranked else None)


def test_the_same_seed_gives_the_same_search(searched, campaign_file: Path, tmp_path: Path) -> None:
    _, doc = searched
    again = falsify(
        load_campaign(campaign_file),
        executor=InProcessExecutor(),
        out_dir=tmp_path / "again",
        rule=RULE,
        budget=10,
        population=4,
    )
    assert [e.model_dump(mode="json") for e in again.evaluations] == doc["evaluations"]


@pytest.mark.ray
def test_ray_runs_the_same_search(ray_local, searched, campaign_file: Path, tmp_path: Path) -> None:
    _, doc = searched
    result = falsify(
        load_campaign(campaign_file),
        executor=RayExecutor(workers=2),
        out_dir=tmp_path / "ray",
        rule=RULE,
        budget=10,
        population=4,
    )
    assert [e.model_dump(mode="json") for e in result.evaluations] == doc["evaluations"]


def test_the_command_prints_the_note_and_exits_1_on_a_counterexample(
    campaign_file: Path, tmp_path: Path, capsys
) -> None:
    argv = ["falsify", str(campaign_file), "--budget", "6", "--method", "random"]
    argv += ["--rule", RULE, "--executor", "inprocess", "--out", str(tmp_path / "f")]
    status = main(argv)
    out = capsys.readouterr().out
    doc = json.loads((tmp_path / "f" / "falsification.json").read_text())
    assert status == (1 if doc["counterexamples"] else 0)
    assert "search, not estimation" in out
    assert f"the policy): {len(doc['counterexamples'])}" in out


def test_json_lists_every_counterexample_of_both_kinds_and_exits_1(tmp_path: Path, capsys) -> None:
    # bad_action fails the second rollout of each batch; 40 steps are too few to reach the goal
    # in time, so the other two violate timed_completion with a robustness
    path = write_campaign(tmp_path, policy="bad_action", rollouts=6, max_steps=40)
    out = tmp_path / "f"
    argv = ["falsify", str(path), "--budget", "4", "--population", "4", "--method", "random"]
    argv += ["--rule", "timed_completion", "--executor", "inprocess", "--out", str(out), "--json"]
    status = main(argv)
    captured = capsys.readouterr()
    doc = read_document(captured.out, "falsify", status)
    assert status == 1
    assert captured.err == ""
    written = json.loads((out / "falsification.json").read_text())
    assert doc["falsification"] == str(out / "falsification.json")
    assert doc["run_dir"] == str(out)
    assert (doc["rule"], doc["method"], doc["budget"], doc["rollouts"]) == (
        "timed_completion", "random", 4, 4,
    )  # fmt: skip
    assert doc["note"] == NOTE == written["note"]
    assert doc["first_violation"] == written["first_violation"] == 1
    ranked = doc["counterexamples"]
    assert [c["policy_failed"] for c in ranked] == [True, True, False, False]
    assert [c["robustness"] is None for c in ranked] == [True, True, False, False]
    assert "outside the action space" in ranked[0]["reason"]
    assert ranked[2]["reason"] is None
    for c, w in zip(ranked, written["counterexamples"], strict=True):
        assert (c["rank"], c["index"], c["seed"], c["params"]) == (
            w["rank"], w["index"], w["seed"], w["params"],
        )  # fmt: skip
        assert c["robustness"] == w["robustness"]
        assert read_parquet(Path(c["trace"])).meta["seed"] == c["seed"]
        assert c["trace"] == str(out / w["trace"])


def test_json_with_no_counterexample_exits_0(campaign_file: Path, tmp_path: Path, capsys) -> None:
    out = tmp_path / "f"
    argv = ["falsify", str(campaign_file), "--budget", "2", "--population", "2"]
    argv += ["--method", "random", "--rule", "no_collision", "--executor", "inprocess"]
    argv += ["--set", "scenario.params.max_steps=30"]
    status = main([*argv, "--out", str(out), "--json"])
    doc = read_document(capsys.readouterr().out, "falsify", status)
    written = json.loads((out / "falsification.json").read_text())
    assert status == 0
    assert [e["robustness"] >= 0 for e in written["evaluations"]] == [True, True]
    assert (doc["rollouts"], doc["counterexamples"], doc["first_violation"]) == (2, [], None)


def test_json_bad_input_prints_nothing_on_stdout(campaign_file: Path, tmp_path: Path, capsys):
    argv = ["falsify", str(campaign_file), "--budget", "0", "--executor", "inprocess", "--json"]
    assert main([*argv, "--out", str(tmp_path / "f")]) == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    assert "--budget" in captured.err


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--set", "sampling.vary={}"], "nothing to search"),
        (["--rule", "no_such_rule"], "no_such_rule"),
        (["--budget", "0"], "--budget"),
        (["--budget", "100000000"], "--budget: expected a number of rollouts in 1..1000000"),
        (["--population", "0"], "--population: expected rollouts per generation in 1..200"),
        (["--population", "100000000"], "--population: expected rollouts per generation"),
        (["--seed", "-1"], "--seed: expected an integer >= 0, found -1"),
    ],
)
def test_bad_input_exits_2_before_any_rollout(
    campaign_file: Path, tmp_path: Path, capsys, extra: list[str], message: str
) -> None:
    out = tmp_path / "f"
    argv = ["falsify", str(campaign_file), "--executor", "inprocess", "--out", str(out), *extra]
    assert main(argv) == 2
    assert message in capsys.readouterr().err
    assert not out.exists()


def test_a_rollout_the_policy_fails_is_a_counterexample_ranked_first(tmp_path: Path) -> None:
    # bad_action answers outside the action space for the second row of every batch: those
    # rollouts are the policy's failures, the strongest counterexamples a search can find
    path = write_campaign(tmp_path, policy="bad_action", rollouts=6, max_steps=40)
    out = tmp_path / "run"
    result = falsify(
        load_campaign(path), executor=InProcessExecutor(), out_dir=out, rule=RULE, budget=4,
        population=4,
    )  # fmt: skip
    doc = json.loads((out / "falsification.json").read_text())
    failed = [e for e in doc["evaluations"] if e["status"] == "policy_failed"]
    assert [e["index"] for e in failed] == [1, 3]  # the second slot of each batch of 2
    ranked = doc["counterexamples"]
    assert [c["index"] for c in ranked[:2]] == [1, 3]
    assert all(
        c["robustness"] is None and "outside the action space" in c["error"] for c in ranked[:2]
    )
    for c in ranked[:2]:
        assert read_parquet(out / c["trace"]).meta["seed"] == c["seed"]  # its partial trace
    assert result.first_violation == 2
