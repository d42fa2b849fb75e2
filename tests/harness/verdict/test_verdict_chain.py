"""The hash-chained, signed JSON Lines under the run registry and the nightly ledger: a line
dropped, duplicated, moved, forged or cut short is found, and a broken chain is never extended."""

from __future__ import annotations

import base64
import json
import os
import threading
from pathlib import Path

import pytest

from harness.errors import VerificationError
from harness.verdict import generate_keypair, load_private_key, locked_chain, read_chain

KIND = "test/chain"


@pytest.fixture(scope="module")
def keys(tmp_path_factory: pytest.TempPathFactory):
    pair = generate_keypair(tmp_path_factory.mktemp("chain-keys"))
    other = generate_keypair(tmp_path_factory.mktemp("chain-other"))
    return load_private_key(pair.private_path), load_private_key(other.private_path)


def write(path: Path, key, n: int) -> list[bytes]:
    with locked_chain(path, KIND, key) as chain:
        for i in range(n):
            chain.append({"i": i})
    return path.read_bytes().splitlines(keepends=True)


def check(path: Path, key):
    return read_chain(path, KIND, key.public_key())


def test_a_chain_reads_back_every_line_in_order_with_its_number(tmp_path: Path, keys) -> None:
    key, _ = keys
    write(tmp_path / "c.jsonl", key, 3)
    with locked_chain(tmp_path / "c.jsonl", KIND, key) as chain:  # a second writer goes on
        chain.append({"i": 3})
    read = check(tmp_path / "c.jsonl", key)
    assert read.valid
    assert read.checked == 4
    assert [(line.seq, line.body["i"]) for line in read.lines] == [(1, 0), (2, 1), (3, 2), (4, 3)]


@pytest.mark.parametrize(
    ("edit", "line", "why"),
    [
        (lambda ls: [ls[0], ls[2], ls[3]], 2, "dropped, duplicated or moved"),  # dropped
        (lambda ls: [ls[0], ls[1], ls[1], ls[2], ls[3]], 3, "dropped, duplicated or moved"),
        (lambda ls: [ls[0], ls[2], ls[1], ls[3]], 2, "dropped, duplicated or moved"),  # swapped
        (lambda ls: [*ls[:3], ls[3][:-40]], 4, "cut short"),  # truncated mid-line
        (lambda ls: [ls[0], b"\n", *ls[1:]], 2, "a blank line"),
    ],
)
def test_a_dropped_duplicated_reordered_or_truncated_line_breaks_the_chain_there(
    tmp_path: Path, keys, edit, line: int, why: str
) -> None:
    key, _ = keys
    path = tmp_path / "c.jsonl"
    path.write_bytes(b"".join(edit(write(path, key, 4))))
    read = check(path, key)
    assert not read.valid
    assert read.problems[0][0] == line
    assert why in read.problems[0][1]
    with pytest.raises(VerificationError, match="the chain is broken, nothing is appended"):
        write(path, key, 1)


def test_a_forged_body_or_a_line_of_another_key_does_not_verify(tmp_path: Path, keys) -> None:
    key, other = keys
    path = tmp_path / "c.jsonl"
    lines = write(path, key, 2)
    envelope = json.loads(lines[1])
    payload = json.loads(base64.b64decode(envelope["payload"]))
    payload["body"]["i"] = 99  # re-chained correctly, but signed by nobody
    envelope["payload"] = base64.b64encode(json.dumps(payload).encode()).decode()
    path.write_bytes(lines[0] + json.dumps(envelope).encode() + b"\n")
    (problem,) = check(path, key).problems
    assert problem[0] == 2
    assert "invalid signature" in problem[1]
    # the other key's chain of the same kind: no line verifies with ours
    write(tmp_path / "o.jsonl", other, 1)
    assert "no signature by key" in check(tmp_path / "o.jsonl", key).problems[0][1]


def test_a_link_in_the_chain_files_place_is_never_written_through(tmp_path: Path, keys) -> None:
    key, _ = keys
    target = tmp_path / "elsewhere.txt"
    target.write_text("mine\n")
    (tmp_path / "c.jsonl").symlink_to(target)
    with pytest.raises(VerificationError, match="a symbolic link, never written through"):
        write(tmp_path / "c.jsonl", key, 1)
    assert target.read_text() == "mine\n"
    os.mkfifo(tmp_path / "fifo.jsonl")
    with pytest.raises(VerificationError, match="regular file"):
        check(tmp_path / "fifo.jsonl", key)


def test_concurrent_writers_append_under_the_lock_and_the_chain_stays_whole(
    tmp_path: Path, keys
) -> None:
    key, _ = keys
    path = tmp_path / "c.jsonl"
    writers = [threading.Thread(target=write, args=(path, key, 5)) for _ in range(4)]
    for w in writers:
        w.start()
    for w in writers:
        w.join()
    read = check(path, key)
    assert read.valid
    assert [line.seq for line in read.lines] == list(range(1, 21))
