"""stable-retro backend: any retro game and state, headless, as ``retro/<game>``.

The harness reaches it only by name: ``"retro/Airstriker-Genesis-v0"`` ->
``backends.retro:make_env`` with ``game="Airstriker-Genesis-v0"``. Signals are the game's RAM
variables plus the derived signals a campaign declares (``backends.retro._signals``).
stable-retro allows one emulator per process; ``harness.registry`` declares it
(``envs_per_process = 1``) and the execution layer runs one env per worker process.
ROMs never ship: see ``backends.retro._roms`` and ``docs/backends-retro.md``.
"""

from __future__ import annotations

from collections.abc import Mapping

from harness._lazy import require

require("gymnasium", "retro", "the stable-retro backend")
require("stable_retro", "retro", "the stable-retro backend")

from backends.retro._env import RetroConfig, RetroGameEnv  # noqa: E402
from backends.retro._roms import (  # noqa: E402
    INTEGRATIONS,
    check_rom,
    import_roms,
    own_games,
    user_dir,
)

__all__ = [
    "INTEGRATIONS",
    "RetroConfig",
    "RetroGameEnv",
    "check_rom",
    "import_roms",
    "make_env",
    "own_games",
    "user_dir",
]


def make_env(params: Mapping[str, object] | None = None) -> RetroGameEnv:
    """The factory ``harness.registry`` resolves ``"retro/<game>"`` to (``game`` in params)."""
    return RetroGameEnv(**dict(params or {}))
