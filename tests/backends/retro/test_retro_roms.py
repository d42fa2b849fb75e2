"""ROM import, the missing-ROM error on the command line, and make-state without the game."""

from __future__ import annotations

import hashlib
from pathlib import Path

import pytest

import backends.retro._roms as roms
from harness.cli import main
from tests.harness.cli.json_doc import read_document

pytestmark = pytest.mark.retro

SMK_SHA1 = "47e103d8398cf5b7cbb42b95df3a3c270691163b"


def test_our_super_mario_kart_integration_ships_without_rom_or_state() -> None:
    folder = roms.INTEGRATIONS / "SuperMarioKart-Snes-v0"
    assert sorted(p.name for p in folder.iterdir()) == [
        "data.json",
        "metadata.json",
        "rom.sha",
        "scenario.json",
    ]
    assert (folder / "rom.sha").read_text().split() == [SMK_SHA1]
    assert roms.own_games() == ("SuperMarioKart-Snes-v0",)


def test_import_copies_files_whose_sha1_matches_and_skips_the_rest(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    fake = tmp_path / "integrations" / "Fake-Snes-v0"
    fake.mkdir(parents=True)
    (fake / "data.json").write_text('{"info": {}}')
    rom = tmp_path / "dumps" / "my copy.sfc"
    rom.parent.mkdir()
    rom.write_bytes(b"not really a game" * 100)
    (rom.parent / "other.bin").write_bytes(b"something else")
    (fake / "rom.sha").write_text(hashlib.sha1(rom.read_bytes()).hexdigest() + "\n")
    monkeypatch.setattr(roms, "INTEGRATIONS", tmp_path / "integrations")
    monkeypatch.setenv("ROVER_RETRO_DATA", str(tmp_path / "data"))
    found = roms.import_roms([rom.parent])
    assert found == [("Fake-Snes-v0", tmp_path / "data" / "Fake-Snes-v0" / "rom.sfc")]
    assert found[0][1].read_bytes() == rom.read_bytes()
    assert not list((tmp_path / "data" / "Fake-Snes-v0").glob(".*partial"))


def test_cli_import_without_a_match_and_without_the_folder(tmp_path: Path, capsys) -> None:
    (tmp_path / "junk.sfc").write_bytes(b"\0" * 1024)
    assert main(["retro", "import", str(tmp_path)]) == 1
    assert "python -m stable_retro.import DIR" in capsys.readouterr().out
    assert main(["retro", "import", str(tmp_path / "nope")]) == 2
    assert "no such file or folder" in capsys.readouterr().err


def test_make_state_without_the_rom_says_how_to_import_it(capsys) -> None:
    assert main(["retro", "make-state"]) == 2
    err = capsys.readouterr().err
    assert "SuperMarioKart-Snes-v0" in err
    assert SMK_SHA1 in err
    assert "rover-harness retro import DIR" in err


def test_check_finds_the_shipped_airstriker_rom(capsys) -> None:
    assert main(["retro", "check", "Airstriker-Genesis-v0"]) == 0
    assert "ROM found" in capsys.readouterr().out


def test_the_mario_kart_campaign_without_the_game_stops_naming_the_rom(capsys) -> None:
    campaign = Path(__file__).resolve().parents[3] / "campaigns" / "mariokart_cert.yaml"
    assert main(["run", str(campaign), "--executor", "inprocess", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "mariokart_cert.yaml:" in err
    assert "scenario.params" in err
    assert "rom.sfc" in err
    assert SMK_SHA1 in err


def test_import_into_an_unusable_folder_is_a_clear_error(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from harness.errors import BackendError

    fake = tmp_path / "integrations" / "Fake-Snes-v0"
    fake.mkdir(parents=True)
    (fake / "data.json").write_text('{"info": {}}')
    rom = tmp_path / "dumps" / "game.sfc"
    rom.parent.mkdir()
    rom.write_bytes(b"rom bytes" * 10)
    (rom.parent / "dangling").symlink_to(tmp_path / "missing")  # skipped, not a crash
    (fake / "rom.sha").write_text(hashlib.sha1(rom.read_bytes()).hexdigest())
    not_a_folder = tmp_path / "data"
    not_a_folder.write_text("a file where the ROM folder should be")
    monkeypatch.setattr(roms, "INTEGRATIONS", tmp_path / "integrations")
    monkeypatch.setenv("ROVER_RETRO_DATA", str(not_a_folder))
    with pytest.raises(BackendError, match=r"cannot copy .*ROVER_RETRO_DATA"):
        roms.import_roms([rom.parent])


def test_cli_import_json_lists_the_games_imported_with_their_paths(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys
) -> None:
    fake = tmp_path / "integrations" / "Fake-Snes-v0"
    fake.mkdir(parents=True)
    (fake / "data.json").write_text('{"info": {}}')
    dumps = tmp_path / "dumps\nwith a newline"
    dumps.mkdir()
    (dumps / "game.sfc").write_bytes(b"rom bytes" * 10)
    (fake / "rom.sha").write_text(hashlib.sha1(b"rom bytes" * 10).hexdigest())
    monkeypatch.setattr(roms, "INTEGRATIONS", tmp_path / "integrations")
    monkeypatch.setenv("ROVER_RETRO_DATA", str(tmp_path / "data"))
    status = main(["retro", "import", str(dumps), "--json"])
    doc = read_document(capsys.readouterr().out, "retro import", status)
    assert status == 0
    assert doc["searched"] == [str(dumps)]
    dest = tmp_path / "data" / "Fake-Snes-v0" / "rom.sfc"
    assert doc["imported"] == [{"game": "Fake-Snes-v0", "path": str(dest)}]
    assert dest.read_bytes() == b"rom bytes" * 10


def test_cli_import_json_without_a_match_is_still_a_document(tmp_path: Path, capsys) -> None:
    (tmp_path / "junk.sfc").write_bytes(b"\0" * 1024)
    status = main(["retro", "import", str(tmp_path), "--json"])
    captured = capsys.readouterr()
    doc = read_document(captured.out, "retro import", status)
    assert (status, doc["imported"], doc["searched"]) == (1, [], [str(tmp_path)])
    assert "python -m stable_retro.import DIR" in captured.err
    assert main(["retro", "import", str(tmp_path / "nope"), "--json"]) == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    assert "no such file or folder" in captured.err


def test_check_json_names_the_game_found_and_a_missing_rom_prints_nothing(capsys) -> None:
    status = main(["retro", "check", "Airstriker-Genesis-v0", "--json"])
    doc = read_document(capsys.readouterr().out, "retro check", status)
    assert (status, doc["game"], doc["found"]) == (0, "Airstriker-Genesis-v0", True)
    assert main(["retro", "check", "SuperMarioKart-Snes-v0", "--json"]) == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    assert SMK_SHA1 in captured.err


def test_make_state_json_names_the_state_saved(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys
) -> None:
    import backends.retro._make_state as module

    assert main(["retro", "make-state", "--json"]) == 2  # no ROM here: nothing on stdout
    assert capsys.readouterr().out == ""
    # the game itself cannot ship (docs/backends-retro.md): a stand-in for its menus saves a state
    saved = tmp_path / "state\x01.state"

    def make_state(out: Path | None) -> Path:
        assert out == saved
        saved.write_bytes(b"state")
        return saved

    monkeypatch.setattr(module, "make_state", make_state)
    status = main(["retro", "make-state", "--out", str(saved), "--json"])
    doc = read_document(capsys.readouterr().out, "retro make-state", status)
    assert (status, doc["path"]) == (0, str(saved))
    assert Path(doc["path"]).read_bytes() == b"state"
