"""Each shipped backend declares the population of scenarios its seeds draw from, and the
counts it declares are the counts an independent enumeration finds."""

from __future__ import annotations

from pathlib import Path

import pytest

from harness.campaign import (
    declared_population,
    load_campaign,
    population_claim,
    population_record,
)

REPO = Path(__file__).resolve().parents[2]


def _free_goal_cells(obstacles: list[tuple[int, int]]) -> int:
    """The TurtleBot3 goal grid's free cells counted in integer decimetres: x, y on the 0.1 m
    grid, at least 0.30 m from the walls' inner faces at +-2.35 m (|x| <= 2.05), from each
    cylinder surface (r 0.15 m at ``obstacles``: centre distance >= 0.45 m) and 0.50 m from the
    start (0, 0)."""
    count = 0
    for i in range(-20, 21):
        for j in range(-20, 21):
            near = any((i - a) ** 2 + (j - b) ** 2 < 4.5**2 for a, b in obstacles)
            if not near and i * i + j * j >= 25:
                count += 1
    return count


CORNERS = [(-10, -10), (-10, 10), (10, -10), (10, 10)]


@pytest.mark.pybullet
def test_the_shipped_turtlebot3_campaign_is_about_1336_goal_cells_and_a_fixed_start() -> None:
    from harness.registry import make_env

    campaign = load_campaign(REPO / "campaigns" / "turtlebot_cert.yaml")
    env = make_env(campaign.scenario.backend, dict(campaign.scenario.params))
    try:
        declared = declared_population(env, campaign.sampling.vary)
    finally:
        env.close()
    record = population_record(campaign.sampling, declared)
    assert _free_goal_cells(CORNERS) == 1336
    assert record.size == 1336
    [goal] = record.varies
    assert (goal.name, goal.by, goal.kind, goal.values) == ("goal", "env", "finite", 1336)
    assert "start position (0, 0) m" in record.fixed
    assert "start heading 0 rad (facing +x)" in record.fixed
    assert record.strategy == "random"
    assert population_claim(record) == (  # as docs/verdict-format.md quotes it
        "the claim is about a rollout drawn from: 1,336 scenarios: goal one of 1,336 free cells "
        "(a point of the 0.1 m grid at least 0.3 m from every obstacle surface and 0.5 m from "
        "the start), each equally likely (from the rollout's seed); fixed: layout stage2 (stage "
        "2: walls and four cylinders r=0.15 m at (+-1, +-1)), start position (0, 0) m, start "
        "heading 0 rad (facing +x); the rollouts drawn independently, with replacement"
    )


def _free_of_the_turning_cylinders() -> int:
    """The ``moving`` layout's free cells: the cylinders at radius sqrt(2) m sweep an annulus
    of half-width 0.15 m, so a goal's distance r from the centre keeps |r - sqrt(2)| >= 0.45."""
    count = 0
    for i in range(-20, 21):
        for j in range(-20, 21):
            r2 = i * i + j * j  # decimetres squared
            clear = r2 <= (14.142136 - 4.5) ** 2 or r2 >= (14.142136 + 4.5) ** 2
            if clear and r2 >= 25:
                count += 1
    return count


@pytest.mark.pybullet
def test_each_layout_declares_its_number_of_goal_cells() -> None:
    from backends.pybullet import TurtleBot3NavEnv

    counts = {}
    for layout in ("empty", "stage2", "moving", "dense"):
        env = TurtleBot3NavEnv(layout=layout)
        [goal] = env.scenario_population(frozenset()).draws
        env.close()
        counts[layout] = goal.values
    assert counts["empty"] == _free_goal_cells([]) == 1612
    assert counts["stage2"] == _free_goal_cells(CORNERS) == 1336
    assert counts["moving"] == _free_of_the_turning_cylinders() == 812
    assert counts["dense"] == 979  # seven wall segments: counted by the env's own geometry


@pytest.mark.pybullet
def test_the_goals_a_seed_draws_are_among_the_declared_cells() -> None:
    from backends.pybullet import TurtleBot3NavEnv

    env = TurtleBot3NavEnv(layout="stage2")
    try:
        goals = {env.reset(seed=s)[1]["goal"] for s in range(200)}
    finally:
        env.close()
    for x, y in goals:
        i, j = round(x * 10), round(y * 10)
        assert (x, y) == (i / 10, j / 10)
        assert max(abs(i), abs(j)) <= 20
        assert i * i + j * j >= 25
        assert all((i - a) ** 2 + (j - b) ** 2 >= 4.5**2 for a, b in CORNERS)
    assert len(goals) > 150  # 200 draws from 1,336 cells: about 186 distinct


@pytest.mark.pybullet
def test_a_goal_or_start_set_by_the_campaign_is_not_declared_as_drawn() -> None:
    from backends.pybullet import TurtleBot3NavEnv

    env = TurtleBot3NavEnv()
    try:
        assert env.scenario_population(frozenset({"goal"})).draws == ()
        [goal] = env.scenario_population(frozenset({"start"})).draws
        fixed = env.scenario_population(frozenset({"start", "start_yaw"})).fixed
    finally:
        env.close()
    assert goal.kind == "finite"
    assert goal.values is None
    assert not any(f.startswith("start") for f in fixed)


@pytest.mark.pybullet
def test_the_kart_draws_a_continuous_start() -> None:
    from backends.pybullet import KartCircuitEnv

    env = KartCircuitEnv()
    try:
        population = env.scenario_population(frozenset())
        still = KartCircuitEnv(start_jitter=0.0)
        none = still.scenario_population(frozenset())
        still.close()
    finally:
        env.close()
    assert [(d.name, d.kind) for d in population.draws] == [
        ("start_offset", "continuous"),
        ("start_yaw", "continuous"),
    ]
    assert population.draws[0].description == "uniform on [-2, 2) m left of the centre line"
    assert none.draws == ()
    assert "start_offset 0 m left of the centre line" in none.fixed


def test_the_retro_backend_draws_the_no_op_steps() -> None:
    from backends.retro._env import RetroConfig, retro_population

    airstriker = load_campaign(REPO / "campaigns" / "airstriker_cert.yaml")
    params = {"game": "Airstriker-Genesis-v0", **airstriker.scenario.params}
    [noops] = retro_population(RetroConfig.from_params(params)).draws
    assert (noops.name, noops.kind, noops.values) == ("noops", "finite", 31)  # noop_max: 30
    none = retro_population(RetroConfig.from_params({"game": "Airstriker-Genesis-v0"}))
    assert none.draws == ()


def test_the_real_robot_draws_its_goal_from_the_cells_it_declares() -> None:
    """The robot backend (ROS 2 and Zenoh) draws goals in the start frame on a 0.1 m grid."""
    from backends.robot._config import RobotConfig
    from backends.robot._env import goal_cells, robot_population

    config = RobotConfig.from_params({"reset": "return"})  # arena 2.5 m, margin 0.25 m
    [goal] = robot_population(config, frozenset()).draws
    # |x|, |y| <= 1.0 m on the 0.1 m grid, at least 0.5 m from the start
    independent = sum(1 for i in range(-10, 11) for j in range(-10, 11) if i * i + j * j >= 25)
    assert goal.values == len(goal_cells(config)) == independent == 372
    assert robot_population(config, frozenset({"goal"})).draws == ()
    assert any("reset: return" in f for f in robot_population(config, frozenset()).fixed)


def test_at_100_draws_from_1336_cells_a_repeat_is_almost_certain() -> None:
    """docs/campaign-format.md: at N = 100 a cell repeats with probability 97.8 %."""
    import math

    no_repeat = math.prod((1336 - i) / 1336 for i in range(100))
    assert round(1 - no_repeat, 3) == 0.978
