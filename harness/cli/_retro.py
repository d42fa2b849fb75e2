"""``rover-harness retro``: games for the stable-retro backend that the user brings.

``retro import DIR...`` copies ROM files whose SHA-1 matches one of our integrations (Super Mario
Kart) into the user's ROM folder; ``retro make-state`` boots Super Mario Kart and saves a Mario
Circuit 1 time-trial start state; ``retro check GAME`` says whether a game can run. ROMs never
ship with rover-harness. The backend is reached by module name only (``backends.retro``).
"""

from __future__ import annotations

import argparse
import importlib
from pathlib import Path
from typing import Any

from harness.cli._output import add_json_option, print_json, text_stream
from harness.errors import BackendConfigError


def _backend() -> Any:
    return importlib.import_module("backends.retro")


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "retro",
        help="import ROMs you own and make start states for the stable-retro backend",
        description="Games for the retro/<game> backend. ROMs never ship with rover-harness.",
    )
    sub = p.add_subparsers(dest="retro_command", metavar="COMMAND")
    imp = sub.add_parser(
        "import",
        help="import ROM files (matched by SHA-1) for our integrations (Super Mario Kart)",
        description="Copy every file under DIR whose SHA-1 matches one of rover-harness's game "
        "integrations into the user's ROM folder ($ROVER_RETRO_DATA, else "
        "~/.local/share/rover-harness/retro). stable-retro's own games are imported with "
        "`python -m stable_retro.import DIR`.",
    )
    imp.add_argument("paths", type=Path, nargs="+", metavar="DIR")
    add_json_option(imp, "the games imported")
    imp.set_defaults(handler=_import)
    st = sub.add_parser(
        "make-state",
        help="boot Super Mario Kart and save a Mario Circuit 1 time-trial start state",
    )
    st.add_argument("--out", type=Path, help="state file (default: user folder)")
    add_json_option(st, "the state saved")
    st.set_defaults(handler=_make_state)
    ck = sub.add_parser("check", help="say whether a retro game's ROM is available")
    ck.add_argument("game", help="e.g. Airstriker-Genesis-v0 or SuperMarioKart-Snes-v0")
    add_json_option(ck, "whether the ROM was found")
    ck.set_defaults(handler=_check)
    p.set_defaults(handler=lambda args: _usage(p))


def _usage(parser: argparse.ArgumentParser) -> int:
    parser.print_help()
    return 2


def _import(args: argparse.Namespace) -> int:
    retro = _backend()
    missing = [p for p in args.paths if not p.exists()]
    if missing:
        raise BackendConfigError(f"retro import: no such file or folder: {missing[0]}")
    found = retro.import_roms(args.paths)
    if not found:
        print(
            f"no ROM matching {', '.join(retro.own_games())} found under "
            f"{', '.join(map(str, args.paths))} (for stable-retro's own games use "
            "`python -m stable_retro.import DIR`)",
            file=text_stream(args),
        )
    status = 0 if found else 1
    if args.json:
        doc = {
            "searched": [str(p) for p in args.paths],
            "imported": [{"game": game, "path": str(dest)} for game, dest in found],
        }
        return print_json("retro import", doc, status)
    for game, dest in found:
        print(f"imported {game}: {dest}")
    return status


def _make_state(args: argparse.Namespace) -> int:
    make_state = importlib.import_module("backends.retro._make_state").make_state
    path = make_state(args.out)
    if args.json:
        return print_json("retro make-state", {"path": str(path)}, 0)
    print(f"saved {path}")
    return 0


def _check(args: argparse.Namespace) -> int:
    retro = _backend()
    import stable_retro

    retro.check_rom(stable_retro, args.game)  # raises when the ROM is missing (exit 2)
    if args.json:
        return print_json("retro check", {"game": args.game, "found": True}, 0)
    print(f"{args.game}: ROM found")
    return 0
