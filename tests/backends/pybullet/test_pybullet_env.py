"""The single TurtleBot3 navigation env against real PyBullet."""

from __future__ import annotations

import math
from collections.abc import Iterator

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import backends.pybullet as bp
from backends.pybullet import ENV_ID, LAYOUTS, TurtleBot3NavEnv, make_env
from backends.pybullet._world import ARENA_HALF
from backends.turtlebot3._robot import FRONT_ANGLES
from harness.errors import BackendConfigError, BackendError, PolicyError

pytestmark = pytest.mark.pybullet

STRAIGHT, LEFT_SLOW, LEFT_FAST = 2, 1, 0
CM = 0.01


@pytest.fixture
def env() -> Iterator[TurtleBot3NavEnv]:
    e = make_env({})
    yield e
    e.close()


@pytest.fixture
def empty() -> Iterator[TurtleBot3NavEnv]:
    e = make_env({"layout": "empty"})
    yield e
    e.close()


def _drive(env: TurtleBot3NavEnv, action: int, limit: int = 2000) -> tuple[int, dict]:
    for n in range(1, limit + 1):
        _, _, terminated, truncated, info = env.step(action)
        if terminated or truncated:
            return n, info
    raise AssertionError(f"episode did not end in {limit} steps")


@pytest.mark.parametrize("layout", sorted(LAYOUTS))
def test_registered_env_passes_gymnasium_check_env(layout: str) -> None:
    env = gymnasium.make(ENV_ID, layout=layout)
    try:
        check_env(env.unwrapped)
        assert isinstance(env.unwrapped, TurtleBot3NavEnv)
    finally:
        env.close()


def test_spaces_match_the_paper(env: TurtleBot3NavEnv) -> None:
    assert env.observation_space.shape == (26,)
    assert env.observation_space.dtype == np.float32
    assert env.action_space == gymnasium.spaces.Discrete(5)
    assert bp.ACTION_ANG_VELS == (1.5, 0.75, 0.0, -0.75, -1.5)
    assert env.dt == 0.1


def test_ranges_to_walls_match_the_arena_geometry(empty: TurtleBot3NavEnv) -> None:
    for start, yaw in [((0.0, 0.0), 0.0), ((1.5, -0.5), 0.7)]:
        obs, _ = empty.reset(seed=0, options={"start": start, "start_yaw": yaw, "goal": (0, 1)})
        theta = yaw + FRONT_ANGLES
        c, s = np.cos(theta), np.sin(theta)
        with np.errstate(divide="ignore"):
            tx = np.where(c > 0, (ARENA_HALF - start[0]) / c, (-ARENA_HALF - start[0]) / c)
            ty = np.where(s > 0, (ARENA_HALF - start[1]) / s, (-ARENA_HALF - start[1]) / s)
        expected = np.minimum(np.minimum(np.abs(tx), np.abs(ty)), 3.5)
        np.testing.assert_allclose(obs[:24], expected, atol=CM)


def test_ray_pointing_at_a_cylinder_reads_its_surface(env: TurtleBot3NavEnv) -> None:
    # Turn the robot so that front ray 12 points exactly at the cylinder at (1, 1).
    yaw = math.pi / 4 - FRONT_ANGLES[12]
    obs, info = env.reset(seed=0, options={"start_yaw": yaw, "goal": (-1.5, -1.5)})
    assert obs[12] == pytest.approx(math.sqrt(2) - 0.15, abs=CM)
    # Nearest surface all around (the four cylinders are equally far from the centre).
    assert info["signals"]["obstacle_dist"] == pytest.approx(math.sqrt(2) - 0.15, abs=1e-3)
    assert info["signals"]["clearance"] == pytest.approx(math.sqrt(2) - 0.15 - 0.105, abs=1e-3)


def test_reaching_the_goal_terminates_with_the_goal_reward(env: TurtleBot3NavEnv) -> None:
    env.reset(seed=0, options={"goal": (1.0, 0.0), "start_yaw": 0.0})
    n, info = _drive(env, STRAIGHT)
    sig = info["signals"]
    assert info["outcome"] == "goal"
    assert sig["goal_reached"] == 1.0
    assert sig["collided"] == 0.0
    assert sig["goal_dist"] < 0.20
    # 0.15 m/s * 0.1 s per step: the first pose closer than 0.2 m to x = 1.0 is step 54.
    assert n == 54
    assert info["reward_terms"].terminal == 100.0


def test_driving_into_a_cylinder_is_a_collision(env: TurtleBot3NavEnv) -> None:
    env.reset(seed=0, options={"goal": (-1.5, -1.5), "start_yaw": math.pi / 4})
    _, info = _drive(env, STRAIGHT)
    sig = info["signals"]
    assert info["outcome"] == "collision"
    assert sig["collided"] == 1.0
    assert sig["obstacle_dist"] < 0.15
    assert math.hypot(sig["x"] - 1.0, sig["y"] - 1.0) < 0.15 + 0.15 + 0.01
    assert info["reward_terms"].terminal == -50.0
    with pytest.raises(BackendError, match="after the episode ended"):
        env.step(STRAIGHT)


def test_an_obstacle_hitting_the_robot_from_behind_is_a_collision() -> None:
    # Robot parked on the orbit of the moving cylinders, 15 degrees ahead of the one starting at
    # (1, 1), facing along the orbit: that cylinder runs into its back, where no front ray looks.
    orbit, ahead = math.sqrt(2), math.radians(60)
    start = (orbit * math.cos(ahead), orbit * math.sin(ahead))
    env = make_env({"layout": "moving", "lin_vel": 0.0})
    try:
        options = {"start": start, "start_yaw": ahead + math.pi / 2, "goal": (-1.5, 0.0)}
        env.reset(seed=0, options=options)
        n, terminated = 0, False
        while not terminated and n < 40:
            obs, _, terminated, _, info = env.step(STRAIGHT)
            n += 1
        assert info["outcome"] == "collision"
        assert info["signals"]["obstacle_dist"] < 0.15
        assert obs[:24].min() > 0.15  # no front ray saw it
        assert 3 <= n <= 10
    finally:
        env.close()


def test_timeout_truncates() -> None:
    env = make_env({"max_steps": 5})
    try:
        env.reset(seed=3)
        for _ in range(4):
            assert env.step(LEFT_SLOW)[3] is False
        _, reward, terminated, truncated, info = env.step(LEFT_SLOW)
        assert (terminated, truncated, info["outcome"]) == (False, True, "timeout")
        assert info["reward_terms"].terminal == -50.0
        assert reward == info["reward_terms"].total
    finally:
        env.close()


def test_same_seed_same_actions_give_bit_identical_trajectories() -> None:
    actions = np.random.default_rng(42).integers(5, size=300)

    def rollout(seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        env = make_env({"layout": "moving"})
        try:
            obs, info = env.reset(seed=seed)
            o, r, s = [obs], [], [list(info["signals"].values())]
            for a in actions:
                obs, rew, term, trunc, info = env.step(a)
                o.append(obs)
                r.append(rew)
                s.append(list(info["signals"].values()))
                if term or trunc:
                    obs, info = env.reset()
            return np.array(o), np.array(r), np.array(s)
        finally:
            env.close()

    first, second = rollout(7), rollout(7)
    for a, b in zip(first, second, strict=True):
        assert np.array_equal(a, b)
    assert not np.array_equal(first[0], rollout(8)[0])


def test_signals_present_with_units_at_reset_and_every_step(env: TurtleBot3NavEnv) -> None:
    _, info = env.reset(seed=1)
    units = env.signal_units
    assert set(info["signals"]) == set(units)
    assert {"t", "x", "y", "yaw", "yaw_rate", "obstacle_dist", "goal_reached"} <= set(units)
    assert units["yaw_rate"] == "rad/s"
    assert units["obstacle_dist"] == "m"
    assert info["outcome"] == "running"
    assert info["signals"]["action"] == -1.0
    for step in range(1, 4):
        _, _, _, _, info = env.step(LEFT_SLOW)
        sig = info["signals"]
        assert set(sig) == set(units)
        assert all(type(v) is float for v in sig.values())
        assert sig["t"] == pytest.approx(0.1 * step)
        assert sig["yaw_rate"] == pytest.approx(0.75)
        assert sig["ang_vel"] == 0.75
        assert sig["action"] == 1.0


def test_yaw_rate_is_the_measured_turn_rate_after_wheel_saturation(env: TurtleBot3NavEnv) -> None:
    env.reset(seed=1)
    sig = env.step(LEFT_FAST)[4]["signals"]
    assert sig["ang_vel"] == 1.5  # commanded
    assert sig["yaw_rate"] == pytest.approx(1.1875)  # outer wheel clipped at 0.22 m/s
    assert sig["lin_vel"] == pytest.approx(0.125)


@pytest.mark.parametrize("name", sorted(LAYOUTS))
def test_every_layout_draws_goals_in_free_space(name: str) -> None:
    env = make_env({"layout": name})
    layout = LAYOUTS[name]
    try:
        goals = set()
        for seed in range(20):
            _, info = env.reset(seed=seed)
            goal = info["goal"]
            goals.add(goal)
            assert layout.surface_distance(goal, swept=True)[0] >= 0.3
            assert -2.1 <= goal[0] <= 2.0
            assert -2.1 <= goal[1] <= 2.0
            assert round(goal[0] * 10) == pytest.approx(goal[0] * 10)
        assert len(goals) > 10
        at_centre = float(layout.surface_distance((0.0, 0.0))[0])
        assert info["signals"]["obstacle_dist"] == pytest.approx(min(at_centre, 3.5), abs=1e-3)
    finally:
        env.close()


def test_moving_cylinders_turn_about_the_centre() -> None:
    yaw = math.pi / 4 - FRONT_ANGLES[12]
    ranges = {}
    for name in ("stage2", "moving"):
        env = make_env({"layout": name, "lin_vel": 0.0, "max_steps": 1000})
        try:
            obs, _ = env.reset(seed=0, options={"start_yaw": yaw, "goal": (1.5, -0.5)})
            before = float(obs[12])
            for _ in range(100):  # 10 s: an eighth of a turn
                obs, *_, info = env.step(STRAIGHT)
            ranges[name] = (before, float(obs[12]), info["signals"]["obstacle_dist"])
        finally:
            env.close()
    assert ranges["stage2"][0] == ranges["stage2"][1]
    assert ranges["moving"][0] == pytest.approx(math.sqrt(2) - 0.15, abs=CM)
    assert ranges["moving"][1] > 2.0  # the cylinder has moved out of the ray
    # Rotation about the centre keeps the distance to the robot at the centre.
    assert ranges["moving"][2] == pytest.approx(math.sqrt(2) - 0.15, abs=1e-3)


def test_reward_presets() -> None:
    assert bp.REWARD_PRESETS["pre"].ang_change_weight == 0.0
    post = make_env({"reward": "post"})
    pre = make_env({"reward": "pre"})
    try:
        terms = []
        for env in (pre, post):
            env.reset(seed=0, options={"goal": (-1.5, -1.5), "start_yaw": math.pi / 4})
            for _ in range(60):
                env.step(STRAIGHT)
            terms.append(env.step(LEFT_FAST)[4]["reward_terms"])
        t_pre, t_post = terms
        assert t_pre.alpha == 0.0
        assert t_post.alpha == pytest.approx(-0.25 * 1.5)
        assert t_pre.obstacle < 0.0  # the cylinder is within 0.5 m ahead
        assert t_post.obstacle == pytest.approx(2.0 * t_pre.obstacle)
        assert t_post.yaw == t_pre.yaw
    finally:
        pre.close()
        post.close()
    custom = make_env({"reward": {"preset": "post", "goal_reward": 5.0}})
    try:
        assert custom.reward_config.goal_reward == 5.0
        assert custom.reward_config.obstacle_scale == 2.0
    finally:
        custom.close()


@pytest.mark.parametrize(
    ("params", "match"),
    [
        (
            {"layout": "stage9"},
            r"unknown layout 'stage9'; expected one of: 'empty'.*'stage2'.*'moving'.*'dense'",
        ),
        ({"speed": 1.0}, r"unknown parameter\(s\) \['speed'\].*accepted.*'lin_vel'"),
        ({"lin_vel": 0.5}, r"'lin_vel' must be in \[0.0, 0.22\], found 0.5"),
        ({"dt": 0}, r"'dt' must be in \(0.0, 10.0\], found 0"),
        ({"max_steps": 2.5}, r"'max_steps' must be an integer in \[1, 1000000\], found 2.5"),
        ({"max_steps": 10**6 + 1}, r"'max_steps' must be an integer in \[1, 1000000\], found"),
        ({"reward": "best"}, r"unknown reward preset 'best'.*\['post', 'pre'\]"),
        ({"reward": {"yaw": 1}}, r"unknown reward term\(s\) \['yaw'\]"),
    ],
)
def test_bad_parameters_are_refused(params: dict, match: str) -> None:
    with pytest.raises(BackendConfigError, match=match):
        make_env(params)


@pytest.mark.parametrize(
    ("options", "match"),
    [
        ({"goal": (1.0, 1.0)}, r"'goal' = \(1.0, 1.0\) is inside an obstacle in layout 'stage2'"),
        ({"goal": (3.0, 0.0)}, r"'goal' = \(3.0, 0.0\) is outside the arena.*2.35"),
        ({"goal": (1.0,)}, r"'goal' must be \(x, y\)"),
        ({"start": (0.9, 0.9)}, r"'start' = \(0.9, 0.9\) is inside an obstacle"),
        ({"start_yaw": "north"}, r"'start_yaw' must be a number"),
        ({"spawn": 1}, r"unknown reset option\(s\) \['spawn'\]; accepted: \['goal'"),
    ],
)
def test_bad_reset_options_are_refused(env: TurtleBot3NavEnv, options: dict, match: str) -> None:
    env.reset(seed=0)
    with pytest.raises(BackendConfigError, match=match):
        env.reset(seed=0, options=options)
    with pytest.raises(BackendError, match="before reset"):
        env.step(STRAIGHT)  # the failed reset ended the previous episode


@pytest.mark.parametrize("action", [5, -1, 1.0, "2", True, np.array([1, 2])])
def test_actions_outside_the_space_are_refused(env: TurtleBot3NavEnv, action: object) -> None:
    env.reset(seed=0)
    with pytest.raises(PolicyError, match=r"action must be an integer in 0..4"):
        env.step(action)


def test_step_before_reset_is_refused(env: TurtleBot3NavEnv) -> None:
    with pytest.raises(BackendError, match="before reset"):
        env.step(STRAIGHT)


def test_render_modes_are_refused() -> None:
    with pytest.raises(BackendConfigError, match="render_mode 'human'"):
        TurtleBot3NavEnv(render_mode="human")


def test_public_surface_resolves() -> None:
    assert len(set(bp.__all__)) == len(bp.__all__)
    for name in bp.__all__:
        assert getattr(bp, name) is not None, name
    assert ENV_ID in gymnasium.registry


def test_gymnasium_make_in_a_fresh_interpreter_needs_no_import() -> None:
    """``gymnasium.make("backends.pybullet:rover/TurtleBot3Nav-v0")`` with nothing imported."""
    import subprocess
    import sys

    code = (
        "import gymnasium\n"
        "env = gymnasium.make('backends.pybullet:rover/TurtleBot3Nav-v0', layout='empty')\n"
        "obs, info = env.reset(seed=3)\n"
        "print(env.spec.max_episode_steps, obs.shape, sorted(info['signals'])[:2])\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=120
    )
    steps, shape, _ = out.stdout.split(" ", 2)
    assert steps == "800"
    assert shape.startswith("(26")


def test_the_env_declares_the_reset_options_it_reads(env: TurtleBot3NavEnv) -> None:
    """What the pre-flight checks ``sampling.vary`` keys against (``reset_options``)."""
    assert env.reset_options == ("goal", "start", "start_yaw")
    vec = bp.make_vec_env(2, {"layout": "empty"})
    try:
        assert vec.reset_options == env.reset_options
    finally:
        vec.close()
