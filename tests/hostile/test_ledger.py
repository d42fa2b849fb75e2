"""Hostile ledgers given to ``rover-harness ledger list|show``: a line duplicated, dropped,
moved or cut short, an emptied ledger, an unchained one; each is INVALID (exit 1) or refused
(exit 2) with the count of the lines checked, never read as a shorter or longer history."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from harness.cli import main
from harness.nightly import append_to_ledger
from harness.verdict import generate_keypair, load_private_key
from tests.harness.verdict.verdict_runs import make_run


@pytest.fixture(scope="module")
def ledger(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path, list[bytes], Path]:
    """A genuine three-line ledger of three verdicts, its public key, its lines and the first
    verdict file."""
    root = tmp_path_factory.mktemp("ledger")
    pair = generate_keypair(root / "keys")
    key = load_private_key(pair.private_path)
    path = root / "ledger.intoto.jsonl"
    for i in range(3):
        run = make_run(root / f"run{i}", key)
        append_to_ledger(path, run.path / "verdict.json", key)
    lines = path.read_bytes().splitlines(keepends=True)
    return path, pair.public_path, lines, root / "run0" / "verdict.json"


def ledger_command(capsys, action: str, path: Path, pub: Path) -> tuple[int, str, str]:
    capsys.readouterr()
    code = main(["ledger", action, str(path), "--key", str(pub)])
    captured = capsys.readouterr()
    return code, captured.out, captured.err


@pytest.mark.hostile("exit_code")
def test_the_genuine_ledger_verifies_and_says_how_many_lines_it_checked(ledger, capsys) -> None:
    path, pub, _, _ = ledger
    code, out, _ = ledger_command(capsys, "list", path, pub)
    assert code == 0
    assert out.splitlines()[-1] == (
        "3 lines checked: 3 verdicts verified, 0 invalid lines, 0 regressions"
    )


@pytest.mark.hostile("exit_code")
@pytest.mark.parametrize(
    ("name", "edit", "bad_line", "checked"),
    [
        ("duplicated", lambda ls: [ls[0], ls[1], ls[1], ls[2]], 3, 4),
        ("dropped", lambda ls: [ls[0], ls[2]], 2, 2),
        ("reordered", lambda ls: [ls[0], ls[2], ls[1]], 2, 3),
        ("truncated", lambda ls: [ls[0], ls[1], ls[2][: len(ls[2]) // 2]], 3, 3),
    ],
)
@pytest.mark.parametrize("action", ["list", "show"])
def test_a_duplicated_dropped_reordered_or_truncated_line_makes_the_ledger_invalid(
    ledger, tmp_path: Path, capsys, name: str, edit, bad_line: int, checked: int, action: str
) -> None:
    _, pub, lines, _ = ledger
    hostile = tmp_path / f"{name}.intoto.jsonl"
    hostile.write_bytes(b"".join(edit(lines)))
    code, out, err = ledger_command(capsys, action, hostile, pub)
    assert code == 1
    where = out if action == "list" else err
    assert f"{bad_line:>4}  INVALID  breaks the chain" in where or (
        f"INVALID line {bad_line}: breaks the chain" in where
    )
    assert f"{checked} lines checked:" in out
    assert out.rstrip().endswith("the ledger is INVALID")


@pytest.mark.hostile("exit_code")
@pytest.mark.parametrize("content", [b"", b"\n\n"], ids=["empty", "blank-lines"])
def test_an_empty_ledger_is_refused_not_an_empty_history(
    tmp_path: Path, ledger, capsys, content: bytes
) -> None:
    _, pub, _, _ = ledger
    empty = tmp_path / "empty.intoto.jsonl"
    empty.write_bytes(content)
    code, out, err = ledger_command(capsys, "list", empty, pub)
    if content:
        assert code == 1  # two blank lines: INVALID, both counted
        assert "2 lines checked" in out
    else:
        assert code == 2
        assert "the ledger is empty: no line to check" in err


@pytest.mark.hostile("exit_code")
def test_an_unchained_ledger_of_bare_verdicts_is_refused_line_by_line(
    ledger, tmp_path: Path, capsys
) -> None:
    _, pub, _, verdict = ledger
    old = tmp_path / "old.intoto.jsonl"  # what nightly wrote before ledgers were chained
    line = json.dumps(json.loads(verdict.read_text()), separators=(",", ":")) + "\n"
    old.write_text(line * 2)
    code, out, _ = ledger_command(capsys, "list", old, pub)
    assert code == 1
    assert "2 lines checked: 0 verdicts verified, 2 invalid lines" in out
    assert "of an unchained ledger" in out


@pytest.mark.hostile("exit_code")
def test_a_ledger_signed_by_another_key_is_invalid_on_every_line(
    ledger, tmp_path: Path, capsys
) -> None:
    path, _, _, _ = ledger
    other = generate_keypair(tmp_path / "other").public_path
    code, out, _ = ledger_command(capsys, "list", path, other)
    assert code == 1
    assert "3 lines checked: 0 verdicts verified, 3 invalid lines" in out
    assert "no signature by key" in out
