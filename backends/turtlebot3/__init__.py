"""The TurtleBot3 navigation task without a simulator: kinematics, observation, rewards, units.

Plain numpy, shared by ``backends.pybullet`` (simulated physics) and ``backends.robot`` (a real
robot behind ROS 2 or Zenoh), so that both present the same spaces, signals and units.
"""

from __future__ import annotations

from backends.turtlebot3._rewards import (
    POST,
    PRE,
    REWARD_PRESETS,
    Outcome,
    RewardConfig,
    RewardTerms,
    compute_reward,
)
from backends.turtlebot3._robot import (
    ACTION_ANG_VELS,
    BURGER,
    FRONT_ANGLES,
    FRONT_BINS,
    OBS_SIZE,
    WAFFLE_PI,
    Pose,
    RobotSpec,
    execute_command,
    front_ranges_from_scan,
    goal_polar,
    integrate_pose,
    make_observation,
    observation_from,
    wrap_angle,
)
from backends.turtlebot3._task import (
    SIGNAL_UNITS,
    action_index,
    action_space,
    observation_space,
)

__all__ = [
    "ACTION_ANG_VELS",
    "BURGER",
    "FRONT_ANGLES",
    "FRONT_BINS",
    "OBS_SIZE",
    "POST",
    "PRE",
    "REWARD_PRESETS",
    "SIGNAL_UNITS",
    "WAFFLE_PI",
    "Outcome",
    "Pose",
    "RewardConfig",
    "RewardTerms",
    "RobotSpec",
    "action_index",
    "action_space",
    "compute_reward",
    "execute_command",
    "front_ranges_from_scan",
    "goal_polar",
    "integrate_pose",
    "make_observation",
    "observation_from",
    "observation_space",
    "wrap_angle",
]
