"""The kart circuit env against real PyBullet: spaces, dynamics, signals, determinism, errors."""

from __future__ import annotations

from collections.abc import Iterator

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from backends.pybullet import KART_ACTIONS, KART_ENV_ID, KartCircuitEnv, make_kart_env
from backends.pybullet._kart_env import RAY_RANGE
from harness.errors import BackendConfigError, BackendError, PolicyError
from harness.metrics import evaluate
from harness.recording import RecordSignals
from harness.registry import make_env
from harness.rules import load_rules

pytestmark = pytest.mark.pybullet

GAS_STRAIGHT, COAST_STRAIGHT, BRAKE_STRAIGHT = 1, 4, 7
GAS_LEFT, GAS_RIGHT = 0, 2


@pytest.fixture
def env() -> Iterator[KartCircuitEnv]:
    e = make_kart_env({})
    yield e
    e.close()


def follow_line(obs: np.ndarray) -> int:
    """A careful scripted driver: aims 10 m down the centre line, slows for bends."""
    ahead10, ahead25, lateral, speed = obs[16], obs[17], obs[10], 40.0 * obs[9]
    target = 0.8 * ahead10 - 0.3 * lateral
    steer = 0 if target > 0.03 else (2 if target < -0.03 else 1)
    limit = 30.0 if abs(ahead25) < 0.2 else (18.0 if abs(ahead25) < 0.6 else 11.0)
    limit = min(limit, 24.0)  # stays under 90 kph
    throttle = 0 if speed < limit - 1 else (1 if speed < limit + 2 else 2)
    return 3 * throttle + steer


def _straight_run(env: KartCircuitEnv, action: int, steps: int) -> list[dict[str, float]]:
    env.reset(seed=0, options={"start_offset": 0.0, "start_yaw": 0.0})
    return [env.step(action)[4]["signals"] for _ in range(steps)]


def test_registered_env_passes_gymnasium_check_env() -> None:
    env = gymnasium.make(KART_ENV_ID)
    try:
        check_env(env.unwrapped)
        assert isinstance(env.unwrapped, KartCircuitEnv)
    finally:
        env.close()


def test_registry_name_builds_the_env() -> None:
    env = make_env("pybullet/kart-circuit", {"max_steps": 50})
    try:
        assert isinstance(env, KartCircuitEnv)
        assert env.config.max_steps == 50
    finally:
        env.close()


def test_actions_are_the_game_pad(env: KartCircuitEnv) -> None:
    assert env.action_space == gymnasium.spaces.Discrete(9)
    assert KART_ACTIONS[GAS_STRAIGHT] == (1, 0)
    assert KART_ACTIONS[COAST_STRAIGHT] == (0, 0)
    assert KART_ACTIONS[BRAKE_STRAIGHT] == (-1, 0)
    assert {t for t, _ in KART_ACTIONS} == {1, 0, -1}


def test_signals_cover_the_racing_rules(env: KartCircuitEnv) -> None:
    _, info = env.reset(seed=3)
    ruleset = load_rules("specs/racing.yaml")
    needed = {s for rule in ruleset for s in rule.formula.signals}
    assert needed <= set(info["signals"])
    assert {"x", "y", "progress", "lap"} <= set(info["signals"])
    assert env.signal_units["speed"] == "kph"
    assert env.signal_units["yaw_rate"] == "rad/s"
    for rule in ruleset:
        for name, unit in rule.signals.items():
            assert env.signal_units[name] == unit


def test_top_speed_on_road_exceeds_the_limit_and_dirt_halves_it(env: KartCircuitEnv) -> None:
    road = _straight_run(env, GAS_STRAIGHT, 110)
    top = max(s["speed"] for s in road[:100])
    assert top > 90.0  # the speed rule binds on the straight
    assert all(s["off_track"] == 0.0 for s in road[:100])
    assert all(s["accel"] == 1.0 for s in road)
    # the same run, but aimed at the apron: on the dirt the kart goes on at about half the
    # road's top speed (slow, as the game's dirt is, but drivable), up to the wall at the
    # apron's edge
    env.reset(seed=0, options={"start_offset": 0.0, "start_yaw": 0.3})
    dirt = [env.step(GAS_STRAIGHT)[4]["signals"] for _ in range(80)]
    first_off = next(i for i, s in enumerate(dirt) if s["off_track"] == 1.0)
    assert dirt[first_off]["surface"] == 84.0
    wall = next(i for i, s in enumerate(dirt) if s["wall_contact"] == 1.0)
    on_dirt = [s["speed"] for s in dirt[first_off:wall]]
    assert len(on_dirt) >= 10
    assert max(on_dirt) < 0.55 * top
    assert min(on_dirt) > 0.3 * top


def test_the_dirt_slows_a_fast_kart_hard(env: KartCircuitEnv) -> None:
    env.reset(seed=0, options={"start_offset": 0.0, "start_yaw": 0.0})
    for _ in range(80):
        signals = env.step(GAS_STRAIGHT)[4]["signals"]
    fast = signals["speed"]
    assert fast > 90.0
    while signals["off_track"] == 0.0:  # steer onto the apron, still accelerating
        signals = env.step(GAS_RIGHT)[4]["signals"]
    for _ in range(10):
        signals = env.step(GAS_STRAIGHT)[4]["signals"]
    assert signals["off_track"] == 1.0
    assert signals["speed"] < 0.65 * fast


def test_braking_stops_and_steering_turns(env: KartCircuitEnv) -> None:
    run = _straight_run(env, GAS_STRAIGHT, 40)
    fast = run[-1]["speed"]
    for _ in range(15):
        signals = env.step(BRAKE_STRAIGHT)[4]["signals"]
    assert signals["speed"] < 0.3 * fast
    assert signals["brake"] == 1.0
    assert signals["accel"] == 0.0
    env.reset(seed=0, options={"start_offset": 0.0, "start_yaw": 0.0})
    for _ in range(20):
        env.step(GAS_STRAIGHT)
    left = [env.step(GAS_LEFT)[4]["signals"]["yaw_rate"] for _ in range(5)]
    assert left[-1] > 0.2  # counter-clockwise positive
    right = [env.step(GAS_RIGHT)[4]["signals"]["yaw_rate"] for _ in range(8)]
    assert right[-1] < -0.2


def test_scripted_driver_finishes_a_lap_and_satisfies_the_rules(env: KartCircuitEnv) -> None:
    rec = RecordSignals(env)
    obs, _ = rec.reset(seed=1)
    for _ in range(env.config.max_steps):
        obs, _, terminated, truncated, info = rec.step(follow_line(obs))
        if terminated or truncated:
            break
    assert info["outcome"] == "finished"
    trace = rec.trace("lap")
    assert trace.signals["progress"][-1] >= 1.0
    assert trace.signals["lap"][-1] == 1.0
    assert trace.signals["checkpoint"][-1] >= env.circuit.length // 5 - 1
    matrix = evaluate(load_rules("specs/racing.yaml"), [trace])
    ids = list(matrix.rule_ids)
    assert matrix.satisfied[0, ids.index("global_speed_limit")]
    assert matrix.satisfied[0, ids.index("stay_on_track")]


def _episode(env: KartCircuitEnv, seed: int, steps: int = 150) -> list[tuple[bytes, float]]:
    obs, _ = env.reset(seed=seed)
    out = []
    rng = np.random.default_rng(seed)
    for _ in range(steps):
        a = int(rng.integers(9)) if rng.random() < 0.3 else follow_line(obs)
        obs, reward, terminated, truncated, info = env.step(a)
        out.append((obs.tobytes() + np.array(list(info["signals"].values())).tobytes(), reward))
        if terminated or truncated:
            break
    return out


def test_bit_identical_under_a_seed_whatever_ran_before(env: KartCircuitEnv) -> None:
    first = _episode(env, 5)
    _episode(env, 9)  # another history, with wall contacts
    other = make_kart_env({})
    try:
        assert _episode(env, 5) == first
        assert _episode(other, 5) == first
    finally:
        other.close()
    assert _episode(env, 6) != first


def test_seed_varies_the_start(env: KartCircuitEnv) -> None:
    starts = {tuple(env.reset(seed=s)[0].tolist()) for s in range(5)}
    assert len(starts) == 5
    a, _ = env.reset(seed=2, options={"start_offset": 1.5, "start_yaw": 0.0})
    b, _ = env.reset(seed=7, options={"start_offset": 1.5, "start_yaw": 0.0})
    assert a.tobytes() == b.tobytes()


def test_rays_see_the_road_edges(env: KartCircuitEnv) -> None:
    obs, _ = env.reset(seed=0, options={"start_offset": 0.0, "start_yaw": 0.0})
    rays = obs[:9] * RAY_RANGE
    # facing straight up the start straight, centred: 6 m to either edge sideways
    assert rays[0] == pytest.approx(6.0, abs=0.05)
    assert rays[8] == pytest.approx(6.0, abs=0.05)
    assert rays[4] == pytest.approx(RAY_RANGE)


def test_episode_is_truncated_after_max_steps() -> None:
    env = make_kart_env({"max_steps": 12})
    try:
        env.reset(seed=0)
        steps = [env.step(COAST_STRAIGHT) for _ in range(12)]
        assert [s[2:4] for s in steps] == [(False, False)] * 11 + [(False, True)]
        assert steps[-1][4]["outcome"] == "timeout"
        with pytest.raises(BackendError, match="after the episode ended"):
            env.step(COAST_STRAIGHT)
    finally:
        env.close()


def test_reward_presets_follow_the_paper(env: KartCircuitEnv) -> None:
    post = make_kart_env({"reward": "post"})
    try:
        for e in (env, post):
            e.reset(seed=0, options={"start_offset": 0.0, "start_yaw": 0.0})
        for _ in range(100):
            pre_terms = env.step(GAS_STRAIGHT)[4]["reward_terms"]
            post_terms = post.step(GAS_STRAIGHT)[4]["reward_terms"]
        assert pre_terms.time < 0.0
        assert post_terms.time == 0.0
        assert pre_terms.speed == 0.0
        assert post_terms.speed < 0.0
    finally:
        post.close()


@pytest.mark.parametrize(
    ("params", "match"),
    [
        ({"layout": "rainbow-road"}, "unknown kart layout"),
        ({"laps": 0}, "'laps' must be an integer"),
        ({"dt": -1}, "'dt' must be in"),
        ({"reward": "fast"}, "unknown reward preset"),
        ({"reward": {"road_weight": -1}}, "finite and >= 0"),
        ({"reward": {"nitro": 1}}, "unknown reward term"),
        ({"wheels": 4}, "unknown parameter"),
    ],
)
def test_bad_parameters_are_named(params: dict[str, object], match: str) -> None:
    with pytest.raises(BackendConfigError, match=match):
        make_kart_env(params)


def test_bad_actions_and_options_are_named(env: KartCircuitEnv) -> None:
    with pytest.raises(BackendError, match="before reset"):
        env.step(0)
    env.reset(seed=0)
    for bad in (9, -1, 1.5, True, "gas"):
        with pytest.raises(PolicyError, match="3 \\* throttle \\+ steer"):
            env.step(bad)
    with pytest.raises(BackendConfigError, match="unknown reset option"):
        env.reset(seed=0, options={"start": (0, 0)})
    with pytest.raises(BackendConfigError, match="start_offset"):
        env.reset(seed=0, options={"start_offset": 40.0})


def _lap(env: KartCircuitEnv, seed: int, obey: bool) -> tuple[str, int, object]:
    """The scripted driver's lap and its trace; ``obey``: it also obeys Wait to Accelerate,
    coasting whenever it steers below 60 kph and, after a sharp turn, until the turn has
    levelled out."""
    rec = RecordSignals(env)
    obs, _ = rec.reset(seed=seed)
    hold, steps = False, 0
    while steps < env.config.max_steps:
        steps += 1
        throttle, steer = divmod(follow_line(obs), 3)
        speed = 40.0 * obs[9]
        if obey and throttle == 0 and (hold or (steer != 1 and 3.0 < speed < 17.0)):
            throttle = 1
        obs, _, terminated, truncated, info = rec.step(3 * throttle + steer)
        yaw_rate = info["signals"]["yaw_rate"]
        hold = (hold or yaw_rate > 1.0) and yaw_rate >= 0.04
        if terminated or truncated:
            break
    return info["outcome"], steps, rec.trace(f"lap-{seed}-{obey}")


def test_wait_to_accelerate_can_be_obeyed_at_the_cost_of_a_slower_lap(env: KartCircuitEnv) -> None:
    """docs/reproduction.md: the rule binds every steering tap in a slow bend; a driver can
    obey it, but its laps take about 40 % longer."""
    ruleset = load_rules("specs/racing.yaml")
    wait = [rule.id for rule in ruleset].index("wait_to_accelerate")
    for seed in (0, 1):
        fast_outcome, fast_steps, fast = _lap(env, seed, obey=False)
        slow_outcome, slow_steps, slow = _lap(env, seed, obey=True)
        assert fast_outcome == slow_outcome == "finished"
        matrix = evaluate(ruleset, [fast, slow])
        assert not matrix.satisfied[0, wait]
        assert matrix.satisfied[1, wait]
        assert slow_steps > 1.25 * fast_steps
    # at 40 kph a full-lock tap, coasting, turns the kart faster than the rule's 1 rad/s
    env.reset(seed=0, options={"start_offset": 0.0, "start_yaw": 0.0})
    signals = env.step(GAS_STRAIGHT)[4]["signals"]
    while signals["speed"] < 40.0:
        signals = env.step(GAS_STRAIGHT)[4]["signals"]
    coast_left = 3
    rates = [env.step(coast_left)[4]["signals"]["yaw_rate"] for _ in range(3)]
    assert max(rates) > 1.0


def test_the_kart_declares_the_reset_options_it_reads(env: KartCircuitEnv) -> None:
    assert env.reset_options == ("start_offset", "start_yaw")
    env.reset(seed=0, options=dict.fromkeys(env.reset_options, 0.0))
