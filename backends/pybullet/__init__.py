"""PyBullet backends: TurtleBot3 Burger navigation, and a kart racing a circuit.

Importing this package registers ``rover/TurtleBot3Nav-v0`` and ``rover/KartCircuit-v1`` with
gymnasium, so ``gymnasium.make("backends.pybullet:rover/TurtleBot3Nav-v0")`` works in a fresh
interpreter (Gymnasium 1.x imports the module named before the colon; it has no plugin entry
points). The harness reaches them only by name (``"pybullet/turtlebot3-nav"`` ->
``backends.pybullet:make_env``, ``"pybullet/kart-circuit"`` ->
``backends.pybullet:make_kart_env``).
See ``docs/backends-pybullet.md``; the task itself (robot, rewards, signals) is
``backends.turtlebot3``'s.
"""

from __future__ import annotations

from collections.abc import Mapping

from harness._lazy import require

require("gymnasium", "pybullet", "the PyBullet TurtleBot3 backend")

import gymnasium  # noqa: E402

from backends.pybullet._config import NavConfig  # noqa: E402
from backends.pybullet._env import TurtleBot3NavEnv  # noqa: E402
from backends.pybullet._kart_config import KartConfig  # noqa: E402
from backends.pybullet._kart_env import (  # noqa: E402
    KART_ACTIONS,
    KART_SIGNAL_UNITS,
    KartCircuitEnv,
)
from backends.pybullet._vec import TurtleBot3NavVecEnv  # noqa: E402
from backends.pybullet._world import LAYOUTS  # noqa: E402
from backends.turtlebot3 import (  # noqa: E402
    ACTION_ANG_VELS,
    BURGER,
    REWARD_PRESETS,
    SIGNAL_UNITS,
    RewardConfig,
    observation_from,
)

__all__ = [
    "ACTION_ANG_VELS",
    "BURGER",
    "ENV_ID",
    "KART_ACTIONS",
    "KART_ENV_ID",
    "KART_SIGNAL_UNITS",
    "LAYOUTS",
    "REWARD_PRESETS",
    "SIGNAL_UNITS",
    "KartCircuitEnv",
    "RewardConfig",
    "TurtleBot3NavEnv",
    "TurtleBot3NavVecEnv",
    "arena",
    "make_env",
    "make_kart_env",
    "make_vec_env",
    "observation_from",
]

#: The gymnasium id registered on import.
ENV_ID = "rover/TurtleBot3Nav-v0"

#: The kart circuit's gymnasium id, registered on import. The version counts changes of the
#: circuit or the dynamics (gymnasium's convention): v1 has the half-speed dirt and the 7 m apron
#: (``docs/reproduction.md``); checkpoints trained on v0 drive another kart.
KART_ENV_ID = "rover/KartCircuit-v1"

if ENV_ID not in gymnasium.registry:
    gymnasium.register(
        id=ENV_ID,
        entry_point="backends.pybullet._env:TurtleBot3NavEnv",
        max_episode_steps=NavConfig().max_steps,
    )
if KART_ENV_ID not in gymnasium.registry:
    gymnasium.register(
        id=KART_ENV_ID,
        entry_point="backends.pybullet._kart_env:KartCircuitEnv",
        max_episode_steps=KartConfig().max_steps,
    )


def make_env(params: Mapping[str, object] | None = None) -> TurtleBot3NavEnv:
    """The factory ``harness.registry`` resolves ``"pybullet/turtlebot3-nav"`` to.

    Args:
        params: any of ``NavConfig.accepted()`` (``layout``, ``max_steps``, ``lin_vel``, ``dt``,
            ``reward``, ``goal_radius``, ...); unknown keys raise ``BackendConfigError``.
    """
    return TurtleBot3NavEnv(**NavConfig.from_params(params).__dict__)


def make_vec_env(num_envs: int, params: Mapping[str, object] | None = None) -> TurtleBot3NavVecEnv:
    """K robots in one client, for batched policy inference (see :class:`TurtleBot3NavVecEnv`)."""
    return TurtleBot3NavVecEnv(num_envs=num_envs, **NavConfig.from_params(params).__dict__)


def make_kart_env(params: Mapping[str, object] | None = None) -> KartCircuitEnv:
    """The factory ``harness.registry`` resolves ``"pybullet/kart-circuit"`` to.

    Args:
        params: any of ``KartConfig.accepted()`` (``layout``, ``laps``, ``max_steps``, ``dt``,
            ``substeps``, ``reward``, ``start_jitter``); unknown keys raise
            ``BackendConfigError``.
    """
    return KartCircuitEnv(**KartConfig.from_params(params).__dict__)


def arena(params: Mapping[str, object] | None = None) -> dict[str, object]:
    """The arena top-down, for drawing (``harness.report`` looks for ``<module>:arena``).

    Returns ``bounds`` (xmin, xmax, ymin, ymax), ``boxes`` (x, y, half_x, half_y), ``circles``
    (x, y, radius, moving: the rotating cylinders at t = 0) and the layout ``name``.
    """
    from backends.pybullet._world import Box, Cylinder, get_layout

    layout = get_layout(NavConfig.from_params(params).layout)
    outer = max(
        max(abs(s.x) + s.half_x, abs(s.y) + s.half_y) for s in layout.static if isinstance(s, Box)
    )
    boxes = [(s.x, s.y, s.half_x, s.half_y) for s in layout.static if isinstance(s, Box)]
    circles = [(s.x, s.y, s.radius, False) for s in layout.static if isinstance(s, Cylinder)]
    circles += [(c.x, c.y, c.radius, True) for c in layout.rotating]
    return {
        "name": layout.name,
        "bounds": (-outer, outer, -outer, outer),
        "boxes": boxes,
        "circles": circles,
    }
