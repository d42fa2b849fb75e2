"""The scenario population a claim is about: the env's declaration combined with ``sampling``."""

from __future__ import annotations

import pytest

from harness.campaign import (
    Choice,
    Grid,
    Sampling,
    ScenarioDraw,
    ScenarioPopulation,
    Strategy,
    Uniform,
    declared_population,
    describe_population,
    population_claim,
    population_record,
)
from harness.errors import BackendConfigError

GOALS = ScenarioPopulation(
    draws=(ScenarioDraw(name="goal", kind="finite", values=12, description="one of 12 cells"),),
    fixed=("start (0, 0)",),
)


def test_a_vary_uniform_campaign_is_about_a_continuous_population() -> None:
    sampling = Sampling(rollouts=5, seed=1, vary={"start_yaw": Uniform(uniform=(-3.0, 3.0))})
    record = population_record(sampling, GOALS)
    assert record.declared
    assert record.size is None  # continuous: no finite number of scenarios
    assert [(v.name, v.by, v.kind) for v in record.varies] == [
        ("goal", "env", "finite"),
        ("start_yaw", "campaign", "continuous"),
    ]
    assert record.fixed == ("start (0, 0)",)
    assert population_claim(record) == (
        "the claim is about a rollout drawn from: goal one of 12 cells (from the rollout's "
        "seed); start_yaw uniform on [-3, 3) (set by the campaign); fixed: start (0, 0); the "
        "rollouts drawn independently, with replacement"
    )


def test_finite_parts_multiply_into_the_number_of_scenarios() -> None:
    sampling = Sampling(
        rollouts=6,
        seed=1,
        strategy=Strategy.GRID,
        vary={"layout": Grid(grid=("a", "b", "c"))},
    )
    record = population_record(sampling, GOALS)
    assert record.size == 36
    assert record.strategy == "grid"
    text = describe_population(record)
    assert text.startswith("36 scenarios: goal one of 12 cells")
    assert "layout one of 3 values ('a', 'b', 'c'), a grid axis" in text
    assert text.endswith("the rollouts taking the grid cells in turn")
    choice = Sampling(rollouts=2, seed=1, vary={"n": Choice(choice=(1, 2))})
    assert population_record(choice, ScenarioPopulation()).size == 2


def test_a_population_without_a_count_has_no_size() -> None:
    unknown = ScenarioPopulation(
        draws=(ScenarioDraw(name="goal", kind="finite", description="a free cell"),)
    )
    assert population_record(Sampling(rollouts=2, seed=1), unknown).size is None


class _Undeclared:
    """An env with no ``scenario_population``."""


def test_an_env_that_declares_nothing_gets_a_population_that_says_so() -> None:
    assert declared_population(_Undeclared(), ()) is None
    record = population_record(Sampling(rollouts=3, seed=1), None)
    assert not record.declared
    assert record.size is None
    assert record.varies == ()
    assert record.fixed == ()
    assert population_claim(record) == (
        "the claim is about a rollout drawn from: what the env draws from the seed is not "
        "declared by the env; the rollouts drawn independently, with replacement"
    )


def test_a_verdict_without_a_population_says_it_is_not_recorded() -> None:
    assert "not recorded" in population_claim(None)


class _Declares:
    def __init__(self, answer: object) -> None:
        self.answer = answer
        self.asked: object = None

    def scenario_population(self, varied: frozenset[str]) -> object:
        self.asked = varied
        if isinstance(self.answer, Exception):
            raise self.answer
        return self.answer


def test_the_env_is_told_what_the_campaign_varies_and_may_answer_a_mapping() -> None:
    env = _Declares({"draws": [{"name": "x", "kind": "continuous", "description": "u"}]})
    got = declared_population(env, ["start_yaw"])
    assert env.asked == frozenset({"start_yaw"})
    assert got is not None
    assert got.draws[0].name == "x"


@pytest.mark.parametrize(
    ("answer", "message"),
    [
        ({"draws": [{"name": "x", "kind": "maybe", "description": "u"}]}, "no valid population"),
        ("everything", "no valid population"),
        (RuntimeError("boom"), r"failed: RuntimeError\('boom'\)"),
    ],
)
def test_a_bad_declaration_is_a_backend_config_error(answer: object, message: str) -> None:
    with pytest.raises(BackendConfigError, match=message):
        declared_population(_Declares(answer), ())


def test_what_an_env_declares_is_bounded_and_shown_as_text() -> None:
    hostile = ScenarioPopulation(
        draws=(ScenarioDraw(name="goal\x1b[2J", kind="finite", values=1, description="x\x1b[31m"),)
    )
    text = population_claim(population_record(Sampling(rollouts=1, seed=0), hostile))
    assert "\x1b" not in text
    assert "goal\\x1b[2J x\\x1b[31m" in text
    with pytest.raises(ValueError, match="at most 64"):
        ScenarioPopulation(fixed=("f",) * 65)
    with pytest.raises(ValueError, match="at most 500"):
        ScenarioDraw(name="g", kind="continuous", description="d" * 501)
