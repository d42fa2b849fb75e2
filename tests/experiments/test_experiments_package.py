"""The ``experiments`` package's boundary: harness reaches it by name only; it uses harness's
public surface only; its data file is the versioned format its driver reads."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

import experiments
import harness

ROOT = Path(__file__).resolve().parents[2]


def _imports(package: Path) -> list[tuple[Path, str]]:
    found = []
    for path in sorted(package.rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and node.module:
                found += [(path, node.module)]
                found += [(path, f"{node.module}.{a.name}") for a in node.names]
            elif isinstance(node, ast.Import):
                found += [(path, a.name) for a in node.names]
    return found


def test_harness_never_imports_experiments() -> None:
    package = Path(harness.__file__).parent
    assert [str(p) for p, name in _imports(package) if name.split(".")[0] == "experiments"] == []


def test_experiments_imports_only_harness_public_modules() -> None:
    package = Path(experiments.__file__).parent
    harness_names = [n for _, n in _imports(package) if n.split(".")[0] == "harness"]
    assert harness_names  # it does use harness
    assert [n for n in harness_names if any(part.startswith("_") for part in n.split("."))] == []


def test_the_paper_file_is_versioned() -> None:
    text = (Path(experiments.__file__).parent / "paper.json").read_text()
    assert set(experiments.load_experiments(text)) == {"turtlebot3-prepost", "kart-prepost"}
    with pytest.raises(ValueError, match="rover-harness/paper-experiments version 1"):
        experiments.load_experiments(text.replace('"version": 1', '"version": 2'))
