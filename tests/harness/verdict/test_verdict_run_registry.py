"""The run registry's spending rule: every registered run of a policy and claim spends its α,
a run certifies only while Σα ≤ α, a same-seed repeat on a deterministic simulator spends
nothing, ``certification.runs: R`` splits the error, and ``verify --registry`` finds a list
that leaves a run out."""

from __future__ import annotations

from pathlib import Path

import pytest

from harness.campaign import load_campaign
from harness.verdict import (
    Outcome,
    decide,
    generate_keypair,
    hold_for_spent_error,
    judged_requirements,
    load_private_key,
    read_registry,
    record_outcome,
    register_run,
    registry_reasons,
    registry_record,
    spent_note,
)
from tests.harness.execution.conftest import write_campaign

POLICY = "ab" * 32
RULES = "cd" * 32


@pytest.fixture
def key(tmp_path: Path):
    return load_private_key(generate_keypair(tmp_path / "keys").private_path)


def campaign(folder: Path, *overrides: str, backend: str | None = None):
    path = write_campaign(folder, rollouts=60)
    if backend is not None:
        path.write_text(path.read_text().replace("pybullet/turtlebot3-nav", backend))
    return load_campaign(path, overrides=overrides)


def register(tmp_path: Path, key, c, folder: str, copy: bytes | None = None):
    registration = register_run(
        tmp_path / "runs.jsonl",
        key,
        c,
        policy_sha256=POLICY,
        rules_sha256=RULES,
        folder=tmp_path / folder,
        copy=copy,
    )
    record = registry_record(
        read_registry(tmp_path / "runs.jsonl", key.public_key()), registration, c
    )
    return registration, record


def judged(c, record):
    """The outcome of a run whose every rollout passed, under the registry's rule."""
    results, _ = decide(
        judged_requirements(c), {"dont_linger_near_obstacle": (60, 60)}, incomplete=0
    )
    return hold_for_spent_error(results, record, 0)


def test_the_first_run_is_judged_as_before_and_a_second_of_the_claim_is_inconclusive(
    tmp_path: Path, key
) -> None:
    first = campaign(tmp_path)
    _, record = register(tmp_path, key, first, "a")
    results, outcome = judged(first, record)
    assert outcome is Outcome.CERTIFIED
    assert results[0].confidence == 0.9
    assert record.claim_confidence == {"dont_linger_near_obstacle": pytest.approx(0.9)}
    # a new seed (or another N, another name, another folder) is another chance of the same claim
    second = campaign(tmp_path, "sampling.seed=8", "sampling.rollouts=70", "name=renamed")
    _, record = register(tmp_path, key, second, "b")
    assert [r.spends for r in record.registered] == [True, True]
    assert record.spent == {"dont_linger_near_obstacle": pytest.approx(0.2)}
    results, outcome = judged(second, record)
    assert outcome is Outcome.INCONCLUSIVE
    assert results[0].status.value == "undecided"
    assert "spent by 1 earlier registered run" in (spent_note(record) or "")


def test_an_aborted_run_stays_registered_and_counts(tmp_path: Path, key) -> None:
    aborted, _ = register(tmp_path, key, campaign(tmp_path), "a")  # Ctrl-C: no outcome line
    _, record = register(tmp_path, key, campaign(tmp_path, "sampling.seed=9"), "b")
    assert next((r.run, r.outcome) for r in record.registered) == (aborted.run, None)
    assert judged(campaign(tmp_path), record)[1] is Outcome.INCONCLUSIVE


def test_a_same_seed_repeat_on_pybullet_spends_nothing_and_is_judged_as_the_first(
    tmp_path: Path, key
) -> None:
    c = campaign(tmp_path)
    first, _ = register(tmp_path, key, c, "a")
    record_outcome(tmp_path / "runs.jsonl", key, first.run, Outcome.CERTIFIED)
    register(tmp_path, key, campaign(tmp_path, "sampling.seed=8"), "b")  # a new chance
    _, record = register(tmp_path, key, c, "c")  # the first experiment again, elsewhere
    assert [r.spends for r in record.registered] == [True, True, False]
    assert record.registered[0].outcome == "certified"
    assert record.spent == {"dont_linger_near_obstacle": pytest.approx(0.1)}  # as run 1 was
    assert judged(c, record)[1] is Outcome.CERTIFIED


def test_on_a_real_robot_backend_every_run_is_a_new_draw(tmp_path: Path, key) -> None:
    c = campaign(tmp_path, backend="zenoh/turtlebot3-nav")
    register(tmp_path, key, c, "a")
    _, record = register(tmp_path, key, c, "b")
    assert [r.spends for r in record.registered] == [True, True]
    assert judged(c, record)[1] is Outcome.INCONCLUSIVE


def test_runs_3_lets_three_runs_certify_at_a_third_of_alpha_each_and_not_a_fourth(
    tmp_path: Path, key
) -> None:
    outcomes = []
    for seed in (1, 2, 3, 4):
        c = campaign(tmp_path, "certification.runs=3", f"sampling.seed={seed}")
        _, record = register(tmp_path, key, c, f"run{seed}")
        results, outcome = judged(c, record)
        assert results[0].confidence == pytest.approx(1 - 0.1 / 3)
        assert record.registered[-1].alpha == {"dont_linger_near_obstacle": pytest.approx(0.1 / 3)}
        outcomes.append(outcome)
    assert outcomes == [Outcome.CERTIFIED] * 3 + [Outcome.INCONCLUSIVE]
    # declaring runs: 3 after a run of runs: 1 does not undo what that run spent
    fresh = tmp_path / "fresh"
    fresh.mkdir()
    register(fresh, key, campaign(fresh), "x")
    _, record = register(
        fresh, key, campaign(fresh, "certification.runs=3", "sampling.seed=2"), "y"
    )
    assert judged(campaign(fresh), record)[1] is Outcome.INCONCLUSIVE


def test_a_resumed_run_is_not_registered_again_unless_its_copy_is_not_its_own(
    tmp_path: Path, key
) -> None:
    c = campaign(tmp_path)
    first, _ = register(tmp_path, key, c, "a")
    copy = first.line.raw + b"\n"
    again, record = register(tmp_path, key, c, "a", copy=copy)
    assert (again.new, again.run, len(record.registered)) == (False, first.run, 1)
    # the same copy in another folder, or for another experiment, is a new registration
    moved, _ = register(tmp_path, key, c, "elsewhere", copy=copy)
    other, _ = register(tmp_path, key, campaign(tmp_path, "sampling.seed=3"), "a", copy=copy)
    assert moved.new
    assert other.new
    assert len({first.run, moved.run, other.run}) == 3


def test_a_statement_that_leaves_a_registered_run_out_disagrees_with_the_registry(
    tmp_path: Path, key
) -> None:
    register(tmp_path, key, campaign(tmp_path), "a")
    _, record = register(tmp_path, key, campaign(tmp_path, "sampling.seed=8"), "b")
    chain = read_registry(tmp_path / "runs.jsonl", key.public_key())
    assert registry_reasons(chain, record) == []
    hidden = record.model_copy(update={"registered": record.registered[1:]})
    (reason,) = registry_reasons(chain, hidden)
    assert "lists 1 registered run(s) of this claim" in reason
    assert "the registry 2" in reason
