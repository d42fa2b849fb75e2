"""``make_state``: boot the user's Super Mario Kart ROM and save a Mario Circuit 1 time-trial state.

A start state cannot ship without the game (it embeds the game's memory), so users who own the
ROM make it once. The routine presses through the menus with a fixed script (title -> 1P game ->
time trial -> Mario -> Mushroom Cup -> Mario Circuit 1), then waits for the race to start, read
off the RAM (``game_mode`` 0x1C = racing, from our ``data.json``). It refuses to save anything
that is not a race: a ROM revision whose menus differ gives a clear error instead of a wrong
state. Written without the game at hand: only the error paths are tested here (see
``docs/backends-retro.md``).
"""

from __future__ import annotations

import gzip
from pathlib import Path
from typing import Any

from backends.retro._roms import check_rom, setup_paths, user_dir
from harness._files import atomic_write
from harness._lazy import require
from harness.errors import BackendError

__all__ = ["MENU_SCRIPT", "SMK", "STATE_NAME", "make_state"]

SMK = "SuperMarioKart-Snes-v0"
#: The state's name (``metadata.json``'s ``default_state``).
STATE_NAME = "MarioCircuit1.TimeTrial"
#: ``game_mode`` while a race is running.
RACING = 0x1C

#: (buttons held, frames held, frames released afterwards), from power-on.
MENU_SCRIPT: tuple[tuple[tuple[str, ...], int, int], ...] = (
    ((), 1, 420),  # logos
    (("START",), 4, 90),  # title screen
    (("B",), 4, 60),  # 1P game
    (("DOWN",), 4, 20),  # mario kart GP -> time trial
    (("B",), 4, 60),
    (("B",), 4, 90),  # Mario (first driver)
    (("B",), 4, 60),  # confirm
    (("B",), 4, 60),  # Mushroom Cup
    (("B",), 4, 60),  # Mario Circuit 1 (first course)
    (("B",), 4, 60),  # confirm
)

#: Frames to wait for the race after the script.
_RACE_WAIT = 1200


def _press(env: Any, buttons: tuple[str, ...], frames: int) -> None:
    import numpy as np

    mask = np.zeros(len(env.buttons), dtype=np.uint8)
    for b in buttons:
        mask[env.buttons.index(b)] = 1
    for _ in range(frames):
        env.step(mask)


def make_state(out: Path | None = None, *, game: str = SMK) -> Path:
    """Drive the menus to a Mario Circuit 1 time trial and save the state; returns its path.

    Raises:
        MissingRomError: the ROM is not imported (the message says how).
        BackendError: the menus did not reach a race.
    """
    retro = require("stable_retro", "retro", "rover-harness retro make-state")
    setup_paths(retro)
    check_rom(retro, game)
    env = retro.make(
        game,
        state=retro.State.NONE,
        inttype=retro.data.Integrations.ALL,
        use_restricted_actions=retro.Actions.ALL,
        render_mode=None,
    )
    try:
        env.reset()
        for buttons, held, released in MENU_SCRIPT:
            _press(env, buttons, held)
            _press(env, (), released)
        mode = int(env.data.lookup_value("game_mode"))
        for _ in range(_RACE_WAIT):
            if mode == RACING:
                break
            _press(env, (), 1)
            mode = int(env.data.lookup_value("game_mode"))
        if mode != RACING:
            raise BackendError(
                f"{game}: the menu script did not reach a race (game_mode {mode:#04x}, expected "
                f"{RACING:#04x}); your ROM's menus may differ. Make the state by hand with a "
                "stable-retro recording, or adjust backends.retro._make_state.MENU_SCRIPT"
            )
        state = env.em.get_state()
    finally:
        env.close()
    path = out or user_dir() / game / f"{STATE_NAME}.state"
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write(path, gzip.compress(state))
    return path
