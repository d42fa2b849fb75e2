"""harness.cli._keygen: ``rover-harness keygen DIR [--force]``."""

from __future__ import annotations

import stat
from pathlib import Path

import pytest

from harness.cli import main
from harness.verdict import load_private_key, load_public_key, sign_statement
from tests.harness.cli.json_doc import read_document


def test_keygen_writes_a_pair_and_prints_both_paths(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["keygen", str(tmp_path / "keys")]) == 0
    out = capsys.readouterr().out
    private, public = tmp_path / "keys" / "rover.key", tmp_path / "keys" / "rover.pub"
    assert str(private) in out
    assert str(public) in out
    assert stat.S_IMODE(private.stat().st_mode) == 0o600
    key = load_private_key(private)
    assert load_public_key(public) == key.public_key()


def test_keygen_refuses_to_overwrite_without_force(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["keygen", str(tmp_path)]) == 0
    before = (tmp_path / "rover.key").read_bytes()
    capsys.readouterr()
    assert main(["keygen", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "already exist" in err
    assert "--force" in err
    assert (tmp_path / "rover.key").read_bytes() == before
    assert main(["keygen", str(tmp_path), "--force"]) == 0
    assert (tmp_path / "rover.key").read_bytes() != before
    assert stat.S_IMODE((tmp_path / "rover.key").stat().st_mode) == 0o600


def test_keygen_json_gives_both_paths_and_the_keyid_verify_names(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    import hashlib

    from cryptography.hazmat.primitives.serialization import Encoding, PublicFormat

    assert main(["keygen", str(tmp_path / "keys"), "--json"]) == 0
    out, err = capsys.readouterr()
    doc = read_document(out, "keygen", 0)
    assert err == ""
    private, public = tmp_path / "keys" / "rover.key", tmp_path / "keys" / "rover.pub"
    assert (doc["private_key"], doc["public_key"]) == (str(private), str(public))
    raw = load_public_key(public).public_bytes(Encoding.Raw, PublicFormat.Raw)
    assert doc["keyid"] == hashlib.sha256(raw).hexdigest()
    (signature,) = sign_statement({"anything": 1}, private).signatures
    assert signature.keyid == doc["keyid"]  # the keyid of every signature the key makes
    assert main(["keygen", str(tmp_path / "keys"), "--force"]) == 0  # the text form says it too
    (signature,) = sign_statement({"anything": 1}, private).signatures
    assert f"key id:      {signature.keyid}\n" in capsys.readouterr().out


def test_keygen_json_refusing_to_overwrite_prints_nothing_on_stdout(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["keygen", str(tmp_path)]) == 0
    before = (tmp_path / "rover.key").read_bytes()
    capsys.readouterr()
    assert main(["keygen", str(tmp_path), "--json"]) == 2
    out, err = capsys.readouterr()
    assert (out, (tmp_path / "rover.key").read_bytes()) == ("", before)
    assert "already exist" in err
