"""``--json`` on every command that prints a result (docs/json-output.md)."""

from __future__ import annotations

import argparse
import io
import json
import re
from contextlib import redirect_stdout

import pytest

from harness.cli import build_parser
from harness.cli._output import output_format, print_json
from tests.harness.cli.json_doc import PAGE, documented_keys

#: Commands that serve (print an address, then run until stopped) rather than print a result.
SERVERS = {"serve-policy", "robot sim"}


def _leaf_commands() -> dict[str, argparse.ArgumentParser]:
    """Every command a user can run, by its words (``ledger list``)."""
    found: dict[str, argparse.ArgumentParser] = {}

    def walk(parser: argparse.ArgumentParser, words: str) -> None:
        subs = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
        if not subs:
            found[words] = parser
            return
        for name, child in subs[0].choices.items():
            walk(child, f"{words} {name}".strip())

    walk(build_parser(), "")
    return found


def _has_json(parser: argparse.ArgumentParser) -> bool:
    return any("--json" in a.option_strings for a in parser._actions)


def test_every_command_that_prints_a_result_has_json() -> None:
    missing = [w for w, p in _leaf_commands().items() if w not in SERVERS and not _has_json(p)]
    assert missing == []


def test_the_servers_have_no_json() -> None:
    commands = _leaf_commands()
    assert set(commands) >= SERVERS
    assert not any(_has_json(commands[w]) for w in SERVERS)


def test_the_page_has_one_section_per_command_with_json() -> None:
    sections = re.findall(r"^## `(.+) --json`$", PAGE.read_text(), flags=re.M)
    with_json = [w for w, p in _leaf_commands().items() if _has_json(p) and w != "eval"]
    assert sorted(sections) == sorted(with_json)
    assert len(sections) == len(set(sections))
    for words in with_json:
        keys = documented_keys(words)
        assert (keys[0], keys[-1]) == ("format", "exit_status"), words


def test_print_json_puts_format_first_and_exit_status_last() -> None:
    out = io.StringIO()
    with redirect_stdout(out):
        assert print_json("ledger list", {"lines": [], "exit_status": 9}, 1) == 1
    doc = json.loads(out.getvalue())
    assert list(doc) == ["format", "lines", "exit_status"]
    assert doc == {"format": output_format("ledger list"), "lines": [], "exit_status": 1}


def test_print_json_refuses_a_number_that_is_not_finite_before_printing() -> None:
    out = io.StringIO()
    with redirect_stdout(out), pytest.raises(ValueError, match="JSON compliant"):
        print_json("plan", {"n": float("nan")}, 0)
    assert out.getvalue() == ""
