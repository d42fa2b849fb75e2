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


#: One bad input per command with ``--json`` (a path that does not exist, a number out of range).
BAD_INPUT = {
    "run": ["run", "{missing}.yaml"],
    "eval": ["eval", "{missing}.yaml", "{missing}.csv"],
    "verify": ["verify", "{missing}", "--key", "{missing}.pub"],
    "replay": ["replay", "{missing}", "1"],
    "report": ["report", "{missing}"],
    "compare": ["compare", "{missing}", "{missing}"],
    "plan": ["plan", "--threshold", "2", "--confidence", "0.9"],
    "falsify": ["falsify", "{missing}.yaml"],
    "keygen": ["keygen", "/proc/no-keys-here"],
    "nightly": ["nightly", "{missing}.yaml", "--checkpoints", "{missing}", "--key", "{missing}"],
    "ledger list": ["ledger", "list", "{missing}", "--key", "{missing}.pub"],
    "ledger show": ["ledger", "show", "{missing}", "--key", "{missing}.pub"],
    "train": ["train", "--seed", "1", "--steps", "1", "--out", "{missing}.txt"],
    "export-onnx": ["export-onnx", "{missing}.zip", "--out", "{missing}.onnx"],
    "experiment": ["experiment", "kart-prepost", "--rollouts", "0"],
    "robot confirm": ["robot", "confirm", "--timeout", "-1"],
    "retro import": ["retro", "import", "{missing}"],
    "retro make-state": ["retro", "make-state", "--out", "{missing}/state"],
    "retro check": ["retro", "check", "No-Such-Game-v0"],
    "examples": ["examples"],
}


def test_every_command_with_json_is_tried_on_bad_input() -> None:
    with_json = {w for w, p in _leaf_commands().items() if _has_json(p)}
    assert set(BAD_INPUT) == with_json


@pytest.mark.parametrize("words", sorted(BAD_INPUT))
def test_bad_input_under_json_prints_nothing_on_stdout_and_says_why_on_stderr(
    words: str, tmp_path, capsys: pytest.CaptureFixture[str]
) -> None:
    from harness.cli import main

    if words == "retro make-state":
        pytest.importorskip("stable_retro")
    missing = str(tmp_path / "missing")
    argv = [a.replace("{missing}", missing) for a in BAD_INPUT[words]]
    assert main([*argv, "--json"]) == 2
    out, err = capsys.readouterr()
    assert out == ""
    assert err.startswith("rover-harness: error: ")
