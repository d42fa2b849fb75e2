"""The one atomic write and the bounded reads of regular files (harness._files)."""

from __future__ import annotations

import hashlib
import json
import os
import re
import signal
import stat
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from harness._files import (
    MAX_JSON_DEPTH,
    JsonTooDeepError,
    NotRegularFileError,
    atomic_write,
    atomic_write_json,
    file_sha256,
    hash_file,
    is_temporary,
    load_json,
    read_regular,
    render_json,
)


def _mode(path: Path) -> int:
    return stat.S_IMODE(path.stat().st_mode)


def test_files_written_atomically_respect_the_umask(tmp_path: Path) -> None:
    old = os.umask(0o027)
    try:
        atomic_write(tmp_path / "a.json", b"{}\n")
        atomic_write(tmp_path / "b.bin", lambda p: p.write_bytes(b"x"))
    finally:
        os.umask(old)
    assert _mode(tmp_path / "a.json") == 0o640
    assert _mode(tmp_path / "b.bin") == 0o640
    assert (tmp_path / "a.json").read_bytes() == b"{}\n"


def test_an_explicit_mode_is_kept_whatever_the_umask(tmp_path: Path) -> None:
    old = os.umask(0o077)
    try:
        atomic_write(tmp_path / "pub", b"k", mode=0o644)
    finally:
        os.umask(old)
    assert _mode(tmp_path / "pub") == 0o644


def test_an_exclusive_write_never_replaces_an_existing_file(tmp_path: Path) -> None:
    target = tmp_path / "key"
    atomic_write(target, b"first", exclusive=True)
    with pytest.raises(FileExistsError):
        atomic_write(target, b"second", exclusive=True)
    assert target.read_bytes() == b"first"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["key"]


def test_a_failed_writer_leaves_the_old_file_and_no_temporary(tmp_path: Path) -> None:
    target = tmp_path / "doc"
    target.write_bytes(b"old")

    def broken(path: Path) -> None:
        path.write_bytes(b"half")
        raise RuntimeError("writer failed")

    with pytest.raises(RuntimeError):
        atomic_write(target, broken)
    assert target.read_bytes() == b"old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["doc"]


def test_a_writer_killed_mid_write_leaves_the_old_file_and_a_recognisable_temporary(
    tmp_path: Path,
) -> None:
    """SIGKILL a real process inside atomic_write: the target is intact, the leftover is a
    temporary that is_temporary names (what resume removes)."""
    target = tmp_path / "doc"
    target.write_bytes(b"old")
    script = textwrap.dedent(
        f"""
        import sys, time
        from pathlib import Path
        from harness._files import atomic_write
        def slow(path):
            with open(path, "wb") as fh:
                fh.write(b"partial")
                fh.flush()
                print("writing", flush=True)
                time.sleep(60)
        atomic_write(Path({str(target)!r}), slow)
        """
    )
    with subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE) as proc:
        assert proc.stdout is not None
        assert proc.stdout.readline() == b"writing\n"
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)
    assert target.read_bytes() == b"old"
    left = [p.name for p in tmp_path.iterdir() if p.name != "doc"]
    assert len(left) == 1, left
    assert is_temporary(left[0]), left


def test_writing_into_a_read_only_folder_is_an_oserror_and_leaves_nothing(tmp_path: Path) -> None:
    folder = tmp_path / "ro"
    folder.mkdir()
    _bind_read_only_or_skip(folder)
    try:
        with pytest.raises(OSError, match=r"Read-only file system|Permission denied"):
            atomic_write(folder / "doc", b"x")
        assert list(folder.iterdir()) == []
    finally:
        subprocess.run(["umount", str(folder)], check=False)


def _bind_read_only_or_skip(folder: Path) -> None:
    """Make ``folder`` a real read-only mount (root can write through chmod 0555)."""
    done = subprocess.run(
        ["mount", "--bind", "-o", "ro", str(folder), str(folder)], capture_output=True
    )
    if done.returncode != 0:
        os.chmod(folder, 0o555)
        if os.access(folder, os.W_OK):
            pytest.skip(f"cannot make a read-only folder here: {done.stderr.decode().strip()}")


def test_reads_refuse_a_symlink_to_dev_zero_at_once(tmp_path: Path) -> None:
    link = tmp_path / "trace.parquet"
    link.symlink_to("/dev/zero")
    t0 = time.monotonic()
    with pytest.raises(NotRegularFileError, match="found a character device"):
        read_regular(link, what="a trace")
    assert time.monotonic() - t0 < 5


def test_reads_refuse_a_fifo_without_blocking(tmp_path: Path) -> None:
    fifo = tmp_path / "verdict.json"
    os.mkfifo(fifo)
    with pytest.raises(NotRegularFileError, match="found a FIFO"):
        read_regular(fifo, what="a verdict")


def test_reads_refuse_a_file_larger_than_the_bound(tmp_path: Path) -> None:
    big = tmp_path / "campaign.yaml"
    big.write_bytes(b"#" * 2000)
    with pytest.raises(NotRegularFileError, match="2000 bytes, more than the 1000"):
        read_regular(big, max_bytes=1000)
    assert read_regular(big, max_bytes=2000) == b"#" * 2000


def _readers() -> dict[str, object]:
    from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey

    from harness.campaign import load_campaign
    from harness.nightly import read_ledger
    from harness.rules import load_rules
    from harness.traces import read_parquet, read_traces
    from harness.verdict import verify_envelope

    key = Ed25519PrivateKey.generate().public_key()
    return {
        "campaign.yaml": load_campaign,
        "rules.yaml": load_rules,
        "rollout-00000.parquet": read_parquet,
        "trace.csv": lambda p: read_traces([p]),
        "verdict.json": lambda p: verify_envelope(p, key),
        "ledger.intoto.jsonl": lambda p: read_ledger(p, key),
    }


@pytest.mark.parametrize("special", ["dev-zero", "fifo"])
@pytest.mark.parametrize(
    "name",
    [
        "campaign.yaml",
        "rules.yaml",
        "rollout-00000.parquet",
        "trace.csv",
        "verdict.json",
        "ledger.intoto.jsonl",
    ],
)
def test_every_reader_refuses_a_non_regular_file_at_once(
    tmp_path: Path, name: str, special: str
) -> None:
    """A campaign, rule, trace, verdict or ledger path that is a symlink to /dev/zero or a FIFO
    is refused with the harness's error, before a byte is read (it used to read forever)."""
    from harness.errors import HarnessError

    path = tmp_path / name
    if special == "fifo":
        os.mkfifo(path)
    else:
        path.symlink_to("/dev/zero")
    found = "a FIFO" if special == "fifo" else "a character device"
    with pytest.raises(HarnessError, match=f"found {found}"):
        _readers()[name](path)  # type: ignore[operator]


def test_a_file_digest_is_the_sha256_of_its_bytes_and_refuses_a_fifo(tmp_path: Path) -> None:
    data = os.urandom(3 << 20)  # more than one 1 MiB chunk
    (tmp_path / "policy.pt").write_bytes(data)
    assert file_sha256(tmp_path / "policy.pt") == hashlib.sha256(data).hexdigest()
    both = hash_file(hash_file(hashlib.sha256(), tmp_path / "policy.pt"), tmp_path / "policy.pt")
    assert both.hexdigest() == hashlib.sha256(data + data).hexdigest()
    os.mkfifo(tmp_path / "fifo")
    t0 = time.monotonic()
    with pytest.raises(NotRegularFileError, match="found a FIFO"):
        file_sha256(tmp_path / "fifo")
    with pytest.raises(NotRegularFileError, match="found a directory"):
        file_sha256(tmp_path)
    assert time.monotonic() - t0 < 5
    with pytest.raises(FileNotFoundError):
        file_sha256(tmp_path / "missing.pt")


def test_json_files_have_one_rendering_and_no_nan(tmp_path: Path) -> None:
    atomic_write_json(tmp_path / "new" / "metrics.json", {"b": [1, 2.5], "a": {"z": None}})
    got = (tmp_path / "new" / "metrics.json").read_bytes()
    assert got == b'{\n  "a": {\n    "z": null\n  },\n  "b": [\n    1,\n    2.5\n  ]\n}\n'
    with pytest.raises(ValueError, match="not JSON compliant"):
        atomic_write_json(tmp_path / "nan.json", {"x": float("nan")})
    assert not (tmp_path / "nan.json").exists()
    assert render_json([float("inf")] * 0) == b"[]\n"


#: What only harness/_files.py may do: hash a file, or render or write JSON by hand.
_ONE_PLACE = {
    "hashing a file's bytes": re.compile(
        r"sha256\([^)]*read_bytes\(\)|iter\(lambda: \w+\.read\(|update\(\w+\.read_bytes\(\)\)"
    ),
    "writing a file in place": re.compile(r"\.write_(text|bytes)\(|shutil\.copy"),
    "parsing JSON without a nesting bound": re.compile(r"\bjson\.loads?\("),
}
#: Files allowed a pattern, and why (terminal output; copies into atomic_write).
_ALLOWED = {
    ("harness/cli/_output.py", "rendering JSON for a file"),  # --json: stdout, in key order
    ("harness/examples/__init__.py", "writing a file in place"),  # copyfile into atomic_write
    ("backends/retro/_roms.py", "writing a file in place"),  # copyfile into atomic_write
    ("harness/policy/_callable.py", "writing a file in place"),  # a doctest's temporary package
    # JSON the harness itself just rendered, or sent to its own child process
    ("harness/nightly.py", "parsing JSON without a nesting bound"),  # a round trip of a dict
    ("harness/certification/_reevaluate.py", "parsing JSON without a nesting bound"),  # same
    ("harness/policy/_sandbox_child.py", "parsing JSON without a nesting bound"),  # requests
    ("harness/execution/_rollout.py", "parsing JSON without a nesting bound"),  # its argv
}


def test_file_digests_json_rendering_and_writes_have_one_place_each() -> None:
    root = Path(__file__).resolve().parents[2]
    found = []
    for path in sorted([*root.glob("harness/**/*.py"), *root.glob("backends/**/*.py")]):
        rel = path.relative_to(root).as_posix()
        if rel == "harness/_files.py":
            continue
        code = "\n".join(
            line for line in path.read_text().splitlines() if not line.lstrip().startswith(">>>")
        )
        for what, pattern in _ONE_PLACE.items():
            if pattern.search(code) and (rel, what) not in _ALLOWED:
                found.append(f"{rel}: {what}")
        what = "rendering JSON for a file"
        if _renders_json(path.read_text()) and (rel, what) not in _ALLOWED:
            found.append(f"{rel}: {what}")
    assert found == []


def _renders_json(code: str) -> bool:
    """Whether ``code`` calls ``json.dump``/``json.dumps`` with an ``indent`` (a file's layout)."""
    import ast

    return any(
        isinstance(node, ast.Call)
        and isinstance(node.func, ast.Attribute)
        and isinstance(node.func.value, ast.Name)
        and (node.func.value.id, node.func.attr) in {("json", "dump"), ("json", "dumps")}
        and any(k.arg == "indent" for k in node.keywords)
        for node in ast.walk(ast.parse(code))
    )


def test_an_appended_line_is_one_write_and_keeps_what_was_there(tmp_path: Path) -> None:
    from harness._files import append_durably

    journal = tmp_path / "journal.jsonl"
    append_durably(journal, b'{"index": 0}\n')
    append_durably(journal, b'{"index": 1}\n')
    assert journal.read_bytes() == b'{"index": 0}\n{"index": 1}\n'
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    with pytest.raises(OSError, match="No such device"):  # no reader: ENXIO at once, no wait
        append_durably(fifo, b"x\n")
    reader = os.open(fifo, os.O_RDONLY | os.O_NONBLOCK)
    try:
        with pytest.raises(NotRegularFileError, match="found a FIFO"):
            append_durably(fifo, b"x\n")
    finally:
        os.close(reader)


@pytest.mark.parametrize("kind", ["device", "fifo", "symlink", "folder"])
def test_atomic_write_never_replaces_what_is_not_a_regular_file(tmp_path: Path, kind: str) -> None:
    target = tmp_path / "out.parquet"
    other = tmp_path / "other.txt"
    other.write_bytes(b"the user's")
    if kind == "device":
        target = Path("/dev/full")
    elif kind == "fifo":
        os.mkfifo(target)
    elif kind == "symlink":
        target.symlink_to(other)
    else:
        target.mkdir()
    before = os.lstat(target)
    with pytest.raises(
        NotRegularFileError, match="expected a regular file \\(or none\\) to replace"
    ):
        atomic_write(target, b"new")
    after = os.lstat(target)
    assert (after.st_mode, after.st_ino, after.st_rdev) == (
        before.st_mode,
        before.st_ino,
        before.st_rdev,
    )
    assert other.read_bytes() == b"the user's"
    assert not [p for p in target.parent.iterdir() if p.name.startswith(f".{target.name}.")]


def test_json_nested_to_the_limit_is_read_and_one_level_more_is_refused_at_its_bracket() -> None:
    at_limit = "[" * MAX_JSON_DEPTH + "]" * MAX_JSON_DEPTH
    assert load_json(at_limit) == load_json(at_limit.encode())
    deeper = '{"a": ' * MAX_JSON_DEPTH + "[1]" + "}" * MAX_JSON_DEPTH
    with pytest.raises(JsonTooDeepError, match="nested more than 200 levels deep") as err:
        load_json(deeper)
    assert (err.value.lineno, err.value.colno) == (1, 6 * MAX_JSON_DEPTH + 1)


def test_brackets_inside_strings_are_text_not_nesting() -> None:
    text = '["' + "[{" * 5000 + '", "\\"[[[", {"k]": "}}}"}]'
    assert load_json(text)[2] == {"k]": "}}}"}
    unclosed = '"\\"' * 200_000  # quotes never closed: scanned once, then a JSON error
    with pytest.raises(json.JSONDecodeError) as err:
        load_json(unclosed)
    assert not isinstance(err.value, JsonTooDeepError)


def test_json_options_pass_through() -> None:
    def refuse(name: str) -> float:
        raise ValueError(f"no {name}")

    with pytest.raises(ValueError, match="no NaN"):
        load_json(b"[NaN]", parse_constant=refuse)


def test_a_file_that_cannot_be_made_is_named_as_asked_not_as_its_temporary_file() -> None:
    """``/proc`` takes no new file: the error names ``/proc/x.zip``, never ``.x.zip.<hex>``."""
    with pytest.raises(FileNotFoundError) as caught:
        atomic_write("/proc/x.zip", b"data")
    assert caught.value.filename == "/proc/x.zip"
    assert "no new file can be made in its folder" in str(caught.value)
