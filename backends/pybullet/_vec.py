"""``TurtleBot3NavVecEnv``: K robots in K worlds of one PyBullet client, stepped together.

Made for batched policy inference in the rollout runner: one ``step(actions[K])`` moves every
running robot, casts all K x 24 lidar rays in one ``rayTestBatch`` and returns batched arrays.
There is no auto-reset: a robot whose episode ended stays where it is, its observation and
signals stay those of its last step, its reward is 0 and its done flag stays set;
``info["active"]`` says which robots actually moved in this call.
"""

from __future__ import annotations

import itertools
from collections.abc import Mapping, Sequence
from typing import Any

import gymnasium
import numpy as np
import numpy.typing as npt

from backends.pybullet._config import NavConfig
from backends.pybullet._episode import (
    RUNNING,
    SIGNAL_NAMES,
    TERMINAL_OUTCOMES,
    RobotEpisode,
    TaskProperties,
)
from backends.pybullet._physics import PhysicsWorlds
from backends.turtlebot3._robot import ACTION_ANG_VELS, FRONT_ANGLES, Pose
from backends.turtlebot3._task import observation_space
from harness.errors import BackendConfigError
from harness.recording import SignalTable

__all__ = ["TurtleBot3NavVecEnv"]


class TurtleBot3NavVecEnv(TaskProperties):
    """K independent navigation episodes sharing one PyBullet client.

    Robot k with seed s and actions a_0, a_1, ... follows the same trajectory as a
    :class:`TurtleBot3NavEnv` reset with seed s and given the same actions (poses and signals
    bit-identical; ranges equal up to float rounding of the world offset).

    Returns of :meth:`step`: ``obs`` (K, 26) float32, ``rewards`` (K,) float64, ``terminated``
    and ``truncated`` (K,) bool, and ``infos`` with ``signals`` (name -> (K,) float64),
    ``outcome`` (K strings), ``active`` ((K,) bool) and ``goal`` (K (x, y) tuples).
    """

    def __init__(self, num_envs: int, **params: object) -> None:
        if isinstance(num_envs, bool) or not isinstance(num_envs, int) or num_envs < 1:
            raise BackendConfigError(f"num_envs must be a positive integer, found {num_envs!r}")
        self.config = NavConfig.from_params(params)
        self.num_envs = num_envs
        self.single_observation_space = observation_space()
        self.single_action_space = gymnasium.spaces.Discrete(len(ACTION_ANG_VELS))
        self.observation_space = gymnasium.vector.utils.batch_space(
            self.single_observation_space, num_envs
        )
        self.action_space = gymnasium.spaces.MultiDiscrete([len(ACTION_ANG_VELS)] * num_envs)
        # every robot writes its observation into its row: the batch is one copy per step
        self._obs = np.zeros((num_envs, self.single_observation_space.shape[0]), np.float32)
        self._episodes = [RobotEpisode(self.config, obs_out=row) for row in self._obs]
        self._world = PhysicsWorlds(self._episodes[0].layout, num_envs)
        self._terminated = np.zeros(num_envs, dtype=bool)
        self._truncated = np.zeros(num_envs, dtype=bool)
        #: the robots whose episode runs: ~(terminated | truncated), as a mask and a list
        self._active = np.ones(num_envs, dtype=bool)
        self._running = list(range(num_envs))
        self._labels: tuple[tuple[str, ...], tuple[tuple[float, float], ...]] | None = None

    def _seeds(self, seeds: int | Sequence[int | None] | None) -> list[int | None]:
        k = self.num_envs
        if seeds is None:
            return [None] * k
        if isinstance(seeds, bool):
            raise BackendConfigError(f"seeds must be an int or {k} ints, found {seeds!r}")
        if isinstance(seeds, int | np.integer):
            return [int(seeds) + i for i in range(k)]
        out = list(seeds)
        if len(out) != k:
            raise BackendConfigError(f"expected {k} seeds (one per robot), found {len(out)}")
        return out

    def _options(
        self, options: Mapping[str, object] | Sequence[Mapping[str, object] | None] | None
    ) -> list[Mapping[str, object] | None]:
        k = self.num_envs
        if options is None or isinstance(options, Mapping):
            return [options] * k
        out = list(options)
        if len(out) != k:
            raise BackendConfigError(
                f"expected {k} option mappings (one per robot), found {len(out)}"
            )
        return out

    def reset(
        self,
        *,
        seeds: int | Sequence[int | None] | None = None,
        options: Mapping[str, object] | Sequence[Mapping[str, object] | None] | None = None,
    ) -> tuple[npt.NDArray[np.float32], dict[str, Any]]:
        """Reset every robot; an int seed s gives robot k the seed s + k (gymnasium's rule)."""
        seed_list, opt_list = self._seeds(seeds), self._options(options)
        self._terminated[:] = False
        self._truncated[:] = False
        self._active[:] = True
        self._running = list(range(self.num_envs))
        poses: list[Pose] = []
        for k, ep in enumerate(self._episodes):
            rng, _ = gymnasium.utils.seeding.np_random(seed_list[k])
            pose = ep.reset(rng, opt_list[k])
            self._world.place(k, pose, 0.0)
            poses.append(pose)
        ranges = self._world.scan(range(self.num_envs), poses, FRONT_ANGLES)
        for k, ep in enumerate(self._episodes):
            ep.observe_reset(ranges[k], self._world.clearance(k))
        return self._obs.copy(), self._infos(np.ones(self.num_envs, dtype=bool))

    def step(
        self, actions: npt.ArrayLike
    ) -> tuple[
        npt.NDArray[np.float32],
        npt.NDArray[np.float64],
        npt.NDArray[np.bool_],
        npt.NDArray[np.bool_],
        dict[str, Any],
    ]:
        """Step every robot still running; finished ones are left as they are."""
        acts = np.asarray(actions)
        if acts.shape != (self.num_envs,):
            raise BackendConfigError(
                f"expected {self.num_envs} actions (one per robot), found shape {acts.shape}"
            )
        active = self._active.copy()
        idx = self._running
        episodes, world = self._episodes, self._world
        chosen = acts.tolist() if acts.dtype.kind in "iu" else list(acts)  # ints: Python ints
        poses, times = [], []
        for k in idx:
            ep = episodes[k]
            poses.append(ep.propose(chosen[k]))
            times.append(ep.pending_time)
        clearances = world.place_all(idx, poses, times)
        ranges = world.scan(idx, poses, FRONT_ANGLES)
        nearest: list[float] = ranges.min(axis=1).tolist()
        self._obs[idx, :-2] = ranges  # every robot's ranges at once; the episodes write the rest
        rewards = np.zeros(self.num_envs)
        ended = False
        running = []
        for row, k in enumerate(idx):
            ep = episodes[k]
            yaw, obstacle, terminal, alpha = ep.advance(
                ranges[row], clearances[row], nearest[row], False
            )
            rewards[k] = yaw + obstacle + terminal + alpha  # RewardTerms.total, in its order
            if ep.outcome is RUNNING:
                running.append(k)
                continue
            ended = True
            self._active[k] = False
            if ep.outcome in TERMINAL_OUTCOMES:  # RobotEpisode.terminated, without the call
                self._terminated[k] = True
            else:
                self._truncated[k] = True
        self._running = running
        return (
            self._obs.copy(),
            rewards,
            self._terminated.copy(),
            self._truncated.copy(),
            self._infos(active, ended=ended),
        )

    def _infos(self, active: npt.NDArray[np.bool_], *, ended: bool = True) -> dict[str, Any]:
        """The step's info; outcomes and goals are read again only at a reset or when an
        episode ended (a running robot's outcome is "running", its goal that of its reset)."""
        eps = self._episodes
        if ended or self._labels is None:
            self._labels = (tuple(ep.outcome.value for ep in eps), tuple(ep.goal for ep in eps))
        n = len(SIGNAL_NAMES)
        values = itertools.chain.from_iterable(ep.last_values for ep in eps)
        table = np.fromiter(values, np.float64, len(eps) * n).reshape(len(eps), n)
        return {
            "signals": SignalTable(SIGNAL_NAMES, table),
            "outcome": self._labels[0],
            "active": active,
            "goal": self._labels[1],
        }

    def close(self) -> None:
        """Release the PyBullet client."""
        self._world.close()
