"""One robot's episode: its inlined step math is the public functions' bit for bit."""

from __future__ import annotations

import numpy as np
import pytest

from backends.pybullet._config import NavConfig
from backends.pybullet._episode import RobotEpisode
from backends.turtlebot3._rewards import Outcome, compute_reward
from backends.turtlebot3._robot import (
    ACTION_ANG_VELS,
    BURGER,
    FRONT_ANGLES,
    execute_command,
    goal_polar,
    integrate_pose,
    make_observation,
    wrap_angle,
)


@pytest.mark.parametrize("reward", ["pre", "post"])
def test_a_step_is_the_public_functions_operations(reward: str) -> None:
    """Pose, signals, observation and reward of :meth:`RobotEpisode.advance_terms` against
    :func:`integrate_pose`, :func:`goal_polar`, :func:`make_observation` and
    :func:`compute_reward` over random actions, ranges (some near) and clearances (some in
    contact), until the episode ends (goals near and far); equality, not closeness."""
    cfg = NavConfig.from_params({"layout": "stage2", "max_steps": 300, "reward": reward})
    rng = np.random.default_rng(5)
    ends = set()
    for episode in range(12):
        ep = RobotEpisode(cfg, obs_out=np.zeros(26, np.float32) if episode % 2 else None)
        goal = (0.25, 0.05) if episode % 3 == 0 else (1.6, -0.4)
        ep.reset(rng, {"goal": goal, "start_yaw": float(rng.uniform(-3, 3))})
        pose, prev_w = ep.pose, 0.0
        while not ep.done:
            action = int(rng.integers(len(ACTION_ANG_VELS)))
            v, w = execute_command(cfg.lin_vel, ACTION_ANG_VELS[action], BURGER)
            want_pose = integrate_pose(pose, v, w, cfg.dt)
            assert ep.propose(action) == want_pose
            ranges = rng.uniform(0.2 if rng.random() < 0.3 else 0.6, 3.5, size=24)
            clearance = float(rng.uniform(-0.01, 2.0) if rng.random() < 0.02 else 0.5)
            nearest = float(ranges.min())
            terms = ep.advance_terms(ranges, clearance, nearest)

            dist, heading = goal_polar(want_pose, ep.goal)
            obstacle_dist = min(clearance + BURGER.body_radius, BURGER.range_max)
            collided = clearance <= 0.0 or min(obstacle_dist, nearest) < cfg.collision_range
            reached = not collided and dist < cfg.goal_radius
            outcome = (
                Outcome.COLLISION
                if collided
                else Outcome.GOAL
                if reached
                else Outcome.TIMEOUT
                if ep.steps >= cfg.max_steps
                else Outcome.RUNNING
            )
            want = compute_reward(
                cfg.reward,
                heading=heading,
                front_ranges=ranges,
                front_angles=FRONT_ANGLES,
                outcome=outcome,
                ang_vel=ACTION_ANG_VELS[action],
                prev_ang_vel=prev_w,
                nearest=nearest,
            )
            assert terms == tuple(want)
            assert ep.outcome is outcome
            yaw_rate = wrap_angle(want_pose.yaw - pose.yaw) / cfg.dt
            assert ep.last_values == (
                ep.steps * cfg.dt,
                *want_pose,
                yaw_rate,
                v,
                ACTION_ANG_VELS[action],
                dist,
                heading,
                obstacle_dist,
                clearance,
                float(collided),
                float(reached),
                float(action),
            )
            assert ep.last_obs is not None
            assert ep.last_obs.tobytes() == make_observation(ranges, dist, heading).tobytes()
            pose, prev_w = want_pose, ACTION_ANG_VELS[action]
        ends.add(ep.outcome)
    assert ends == {Outcome.GOAL, Outcome.COLLISION, Outcome.TIMEOUT}
