"""``rover-harness examples DIR``: copy the shipped campaigns, rule files and checkpoints out.

After ``pip install rover-harness[pybullet]`` the shipped files live inside the package;
``rover-harness run turtlebot_cert`` runs one by name, and this command copies all of them into
a folder (``DIR/campaigns``, ``DIR/specs``, ``DIR/models``, side by side, so the campaigns'
relative references hold) to read and edit. ``--json`` prints what either form did as one
document (``docs/json-output.md``).
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from harness.cli._output import add_json_option, print_json

__all__ = ["register"]


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "examples",
        help="copy the shipped campaigns, rule files and checkpoints into a folder",
        description=(
            "Copy campaigns/, specs/ and models/ as shipped with the package into DIR "
            "(kept side by side, so the campaigns' relative paths work), or list the shipped "
            "campaigns with --list. Exit status: 0 on success, 2 on bad input."
        ),
    )
    p.add_argument("dest", type=Path, nargs="?", metavar="DIR", help="folder to copy into")
    p.add_argument("--list", action="store_true", help="list the shipped campaigns and exit")
    p.add_argument("--force", action="store_true", help="overwrite folders DIR already holds")
    add_json_option(p, "the campaigns listed or the files copied")
    p.set_defaults(handler=_handle)


def _handle(args: argparse.Namespace) -> int:
    from harness.errors import CampaignError
    from harness.examples import copy_examples, examples_root, shipped_campaigns

    if args.list:
        shipped = shipped_campaigns()
        if args.json:
            return _print_document(shipped, None, None)
        for name, path in shipped.items():
            print(f"{name:28} {path}")
        return 0
    if args.dest is None:
        raise CampaignError("examples: give a folder to copy into (or --list)")
    written = copy_examples(args.dest, force=args.force)
    copies = {name: args.dest / "campaigns" / (name + ".yaml") for name in shipped_campaigns()}
    if args.json:
        return _print_document(copies, args.dest, written)
    print(f"copied {len(written)} files from {examples_root()} into {args.dest}")
    for path in copies.values():
        print(f"  rover-harness run {path}")
    return 0


def _print_document(
    campaigns: dict[str, Path], dest: Path | None, copied: list[Path] | None
) -> int:
    """``examples --json``: the campaigns by name (shipped, or copied into ``dest``) and, after
    a copy, the files written."""
    from harness.examples import examples_root

    doc = {
        "source": str(examples_root()),
        "dest": None if dest is None else str(dest),
        "copied": None if copied is None else [str(p) for p in copied],
        "campaigns": [{"name": name, "path": str(path)} for name, path in campaigns.items()],
    }
    return print_json("examples", doc, 0)
