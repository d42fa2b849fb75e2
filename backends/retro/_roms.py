"""Where games and ROMs live: our integration files, the user's ROM folder, stable-retro's data.

ROMs never ship with rover-harness. Three places are searched, in this order:

1. ``backends/retro/integrations/<game>/``: our own integration files (``data.json``,
   ``scenario.json``, ``metadata.json``, ``rom.sha``), for games stable-retro does not
   integrate (Super Mario Kart). No ROM and no save state are in the repository.
2. the user's folder (``$ROVER_RETRO_DATA``, else ``$XDG_DATA_HOME/rover-harness/retro``, else
   ``~/.local/share/rover-harness/retro``): ``<game>/rom.<ext>`` imported by
   ``rover-harness retro import DIR`` and states made by ``rover-harness retro make-state``.
3. stable-retro's own data (its integrations, ROMs imported with
   ``python -m stable_retro.import DIR``, and the one ROM it ships, Airstriker-Genesis-v0).
"""

from __future__ import annotations

import hashlib
import os
import shutil
from collections.abc import Iterable
from pathlib import Path
from types import ModuleType

from harness._files import atomic_write, hash_file
from harness.errors import BackendConfigError, BackendError, MissingRomError

__all__ = [
    "INTEGRATIONS",
    "check_rom",
    "import_roms",
    "known_games",
    "own_games",
    "setup_paths",
    "user_dir",
]

#: Our integration folders (one per game).
INTEGRATIONS = Path(__file__).resolve().parent / "integrations"

#: ROM file extension per stable-retro platform suffix.
_EXTENSIONS = {"Snes": ".sfc", "Genesis": ".md", "Nes": ".nes", "Atari2600": ".a26", "Gb": ".gb"}


def user_dir() -> Path:
    """The user's folder of imported ROMs and made states (created by the import)."""
    env = os.environ.get("ROVER_RETRO_DATA")
    if env:
        return Path(env)
    base = os.environ.get("XDG_DATA_HOME") or str(Path.home() / ".local" / "share")
    return Path(base) / "rover-harness" / "retro"


def setup_paths(retro: ModuleType) -> None:
    """Make stable-retro search our integrations and the user's folder (idempotent; the
    user's folder once it exists: stable-retro lists every custom path it is given)."""
    integrations = retro.data.Integrations
    integrations._init()
    for path in (INTEGRATIONS, user_dir()):
        if path.is_dir() and str(path) not in integrations.CUSTOM_PATHS:
            integrations.add_custom_path(str(path))


def own_games() -> tuple[str, ...]:
    """Games with an integration folder of ours."""
    if not INTEGRATIONS.is_dir():
        return ()
    return tuple(sorted(p.name for p in INTEGRATIONS.iterdir() if (p / "data.json").is_file()))


def known_games(retro: ModuleType) -> tuple[str, ...]:
    """Every game stable-retro (with our paths added) has an integration for."""
    setup_paths(retro)
    return tuple(sorted(set(retro.data.list_games(retro.data.Integrations.ALL))))


def _platform(game: str) -> str:
    base = game.rsplit("-v", 1)[0] if game.rsplit("-v", 1)[-1].isdigit() else game
    return base.rsplit("-", 1)[-1]


def _expected_shas(retro: ModuleType, game: str) -> list[str]:
    path = retro.data.get_file_path(game, "rom.sha", retro.data.Integrations.ALL)
    if not path:
        return []
    return [line.strip() for line in Path(path).read_text().splitlines() if line.strip()]


def check_rom(retro: ModuleType, game: str) -> None:
    """Raise :class:`MissingRomError` (game, file name, SHA-1, import command) unless the ROM
    of ``game`` can be found; :class:`BackendConfigError` if the game itself is unknown."""
    setup_paths(retro)
    inttype = retro.data.Integrations.ALL
    try:
        retro.data.get_romfile_path(game, inttype)
        return
    except FileNotFoundError:
        pass
    if retro.data.get_file_path(game, "data.json", inttype) is None:
        games = known_games(retro)
        close = [g for g in games if g.lower().startswith(game.lower()[:6])][:5]
        raise BackendConfigError(
            f"unknown retro game {game!r} (stable-retro and rover-harness integrate "
            f"{len(games)} games{'; similar: ' + ', '.join(close) if close else ''}); "
            "game ids end in -v0, e.g. Airstriker-Genesis-v0"
        )
    ext = _EXTENSIONS.get(_platform(game), ".<ext>")
    shas = _expected_shas(retro, game)
    ours = game in own_games()
    command = "rover-harness retro import DIR" if ours else "python -m stable_retro.import DIR"
    raise MissingRomError(
        f"retro game {game!r}: its ROM is not imported (ROMs never ship with rover-harness). "
        f"Expected a file rom{ext} with SHA-1 {' or '.join(shas) or '(no rom.sha)'} in "
        f"{user_dir() / game if ours else 'stable-retro data'}. If you own the game, put your "
        f"ROM file in a folder DIR and run: {command}"
    )


def import_roms(paths: Iterable[Path]) -> list[tuple[str, Path]]:
    """Copy every file (or file in a folder) whose SHA-1 matches one of our games' ``rom.sha``
    into the user's folder as ``<game>/rom.<ext>``; returns (game, destination) pairs.

    stable-retro's own games are imported by ``python -m stable_retro.import DIR``.
    """
    wanted: dict[str, str] = {}
    for game in own_games():
        for sha in (INTEGRATIONS / game / "rom.sha").read_text().split():
            wanted[sha.strip()] = game
    found: list[tuple[str, Path]] = []
    for root in paths:
        files = [root] if root.is_file() else sorted(p for p in root.rglob("*") if p.is_file())
        for f in files:
            try:
                if f.stat().st_size > 64 << 20:
                    continue
                digest = hash_file(hashlib.sha1(), f).hexdigest()  # rom.sha are SHA-1
            except OSError:
                continue  # unreadable files (a broken link, no permission) are not ROMs
            game = wanted.get(digest)
            if game is None:
                continue
            dest = user_dir() / game / f"rom{_EXTENSIONS.get(_platform(game), f.suffix)}"
            try:
                dest.parent.mkdir(parents=True, exist_ok=True)
                atomic_write(dest, lambda tmp, src=f: shutil.copyfile(src, tmp))
            except OSError as err:
                raise BackendError(
                    f"retro import: cannot copy {f} to {dest}: {err.strerror or err}; set "
                    "ROVER_RETRO_DATA to a writable folder"
                ) from err
            found.append((game, dest))
    return found
