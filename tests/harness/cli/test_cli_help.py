"""The command line's help and the README's usage block, checked against the parser."""

from __future__ import annotations

import argparse
import re
import shlex
from pathlib import Path

import pytest

from harness.cli import build_parser

ROOT = Path(__file__).resolve().parents[3]


def _subparsers() -> dict[str, argparse.ArgumentParser]:
    parser = build_parser()
    (sub,) = (a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return dict(sub.choices)


def test_every_option_of_every_subcommand_says_its_default() -> None:
    missing = []
    for name, sub in _subparsers().items():
        for action in sub._actions:
            if not action.option_strings or isinstance(action, argparse._HelpAction):
                continue
            text = action.help or ""
            if not action.required and "default" not in text.lower():
                missing.append(f"{name} {action.option_strings[0]}")
            if not text:
                missing.append(f"{name} {action.option_strings[0]} (no help)")
    assert missing == []


def _readme_commands() -> list[str]:
    text = (ROOT / "README.md").read_text()
    blocks = re.findall(r"```bash\n(.*?)```", text, flags=re.S)
    lines = [line.split("  #")[0].strip() for block in blocks for line in block.splitlines()]
    return [line for line in lines if line.startswith("rover-harness ")]


@pytest.mark.parametrize("command", _readme_commands())
def test_every_readme_command_parses_as_written(command: str) -> None:
    """Each ``rover-harness ...`` line of the README is accepted by the parser as written."""
    args = shlex.split(command)[1:]
    build_parser().parse_args(args)  # SystemExit(2) on a missing or unknown argument


def test_the_readme_has_usage_commands() -> None:
    assert len(_readme_commands()) >= 6


def test_every_positional_argument_is_shown_in_one_style() -> None:
    """Positional names read the same way in every usage line: upper case (``RUN_DIR``,
    ``CAMPAIGN``), as the docs write them."""
    shown = {
        f"{name} {action.metavar or action.dest}"
        for name, sub in _subparsers().items()
        for action in sub._actions
        if not action.option_strings and not isinstance(action, argparse._SubParsersAction)
    }
    assert shown
    assert sorted(s for s in shown if not s.split(" ", 1)[1].isupper()) == []
