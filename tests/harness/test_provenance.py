"""The code digest changes when any source changes and only then."""

from __future__ import annotations

from pathlib import Path

from harness.provenance import code_identity, source_digest


def _tree(root: Path, files: dict[str, str]) -> dict[str, Path]:
    for rel, text in files.items():
        path = root / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
    return {"harness": root / "harness", "backends": root / "backends"}


def test_edit_of_one_source_changes_the_digest(tmp_path: Path) -> None:
    files = {"harness/a.py": "x = 1\n", "harness/sub/b.py": "y = 2\n", "backends/c.py": "z\n"}
    roots = _tree(tmp_path / "one", files)
    digest, count = source_digest(roots)
    assert count == 3
    same, _ = source_digest(_tree(tmp_path / "two", files))
    assert same == digest
    edited, _ = source_digest(_tree(tmp_path / "three", {**files, "backends/c.py": "z = 0\n"}))
    assert edited != digest


def test_renaming_a_file_changes_the_digest(tmp_path: Path) -> None:
    a, _ = source_digest(_tree(tmp_path / "a", {"harness/a.py": "x\n", "backends/b.py": "y\n"}))
    b, _ = source_digest(_tree(tmp_path / "b", {"harness/b.py": "x\n", "backends/b.py": "y\n"}))
    assert a != b


def test_caches_and_bytecode_are_not_code(tmp_path: Path) -> None:
    files = {"harness/a.py": "x\n", "backends/b.py": "y\n"}
    clean, _ = source_digest(_tree(tmp_path / "a", files))
    noisy = {**files, "harness/__pycache__/a.py": "junk\n", "harness/notes.txt": "n\n"}
    assert source_digest(_tree(tmp_path / "b", noisy))[0] == clean


def test_running_code_covers_harness_and_backends() -> None:
    ident = code_identity()
    assert ident.files > 50
    assert ident.model_dump()["digest"] == ident.digest
