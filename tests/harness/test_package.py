"""Package-level guarantees: cheap import, one error tree, a sorted public surface."""

from __future__ import annotations

import ast
import json
import pkgutil
import subprocess
import sys
from pathlib import Path

import pytest

import harness
import harness.errors as errors

HEAVY = (
    "torch",
    "ray",
    "pybullet",
    "rclpy",
    "zenoh",
    "gymnasium",
    "stable_retro",
    "stable_baselines3",
    "cma",
    "matplotlib",
    "jinja2",
)


def _harness_modules() -> list[str]:
    names = ["harness"]
    for info in pkgutil.walk_packages(harness.__path__, prefix="harness."):
        if info.name.endswith("__main__") or info.name == "harness.pytest_plugin":
            continue
        names.append(info.name)
    return names


def _heavy_after_import(modules: list[str], heavy: tuple[str, ...]) -> list[str]:
    code = (
        "import importlib, json, sys\n"
        f"for m in {modules!r}:\n"
        "    importlib.import_module(m)\n"
        f"print(json.dumps(sorted(h for h in {heavy!r} if h in sys.modules)))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    return list(json.loads(out.stdout))


def test_importing_harness_pulls_no_heavy_dependency() -> None:
    assert _heavy_after_import(["harness"], HEAVY) == []


def test_importing_every_harness_module_pulls_no_heavy_dependency() -> None:
    # harness.recording subclasses gymnasium.Wrapper, so gymnasium alone is allowed here.
    heavy = tuple(h for h in HEAVY if h != "gymnasium")
    assert _heavy_after_import(_harness_modules(), heavy) == []


def _imported_modules(node: ast.AST) -> list[str]:
    """The dotted names an import statement may bring in: ``import a.b`` gives ``a.b``;
    ``from a import b`` gives ``a`` and ``a.b`` (``b`` may be a module of package ``a``)."""
    if isinstance(node, ast.Import):
        return [a.name for a in node.names]
    if isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
        return [node.module, *(f"{node.module}.{a.name}" for a in node.names)]
    return []


def _private_imports(package: Path) -> list[str]:
    """``module: imported`` for each import of this harness package's private modules from
    outside it (``harness.<package>._mod``, however spelt)."""
    own = package.name
    found = []
    for path in sorted(Path(harness.__file__).parent.rglob("*.py")):
        rel = path.relative_to(package.parent)
        here = rel.parts[0] if len(rel.parts) > 1 else None
        for node in ast.walk(ast.parse(path.read_text())):
            for name in _imported_modules(node):
                parts = name.split(".")
                if (
                    len(parts) > 2
                    and parts[:2] == ["harness", own]
                    and parts[2].startswith("_")
                    and not parts[2].startswith("__")
                    and here != own
                ):
                    found.append(f"{rel}: {name}")
    return found


def test_the_private_import_check_sees_every_spelling(tmp_path: Path) -> None:
    spellings = {
        "import harness.stl._ast": ["harness.stl._ast"],
        "from harness.stl._ast import Always": ["harness.stl._ast", "harness.stl._ast.Always"],
        "from harness.stl import _ast as A": ["harness.stl", "harness.stl._ast"],
        "from . import _ast": [],  # relative: inside the package itself
    }
    for code, names in spellings.items():
        assert _imported_modules(ast.parse(code).body[0]) == names, code


def test_no_package_imports_another_packages_private_modules() -> None:
    """Certification, the CLI, report and falsify use ``harness.execution``'s public surface,
    and every other package's (``harness.verdict``, ``harness.report`` ...)."""
    root = Path(harness.__file__).parent
    packages = sorted(p for p in root.iterdir() if (p / "__init__.py").is_file())
    assert "execution" in [p.name for p in packages]
    assert [found for p in packages for found in _private_imports(p)] == []


def test_public_all_is_sorted_and_importable() -> None:
    for module in (harness, errors):
        names = list(module.__all__)
        assert names == sorted(names, key=str.lower) or names == sorted(names)
        for name in names:
            assert hasattr(module, name), f"{module.__name__}.__all__ lists missing {name}"


def test_lazy_exports_are_the_public_surface() -> None:
    assert sorted(harness.__all__) == sorted(["HarnessError", "__version__", *harness._EXPORTS])
    assert harness.parse is __import__("harness.stl", fromlist=["parse"]).parse
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        _ = harness.nope  # type: ignore[attr-defined]


def test_every_error_derives_from_the_root_and_a_builtin() -> None:
    classes = [getattr(errors, n) for n in errors.__all__]
    for cls in classes:
        assert issubclass(cls, errors.HarnessError)
        if cls is not errors.HarnessError:
            assert any(
                issubclass(cls, b) for b in (ValueError, RuntimeError, KeyError, ImportError)
            ), cls


def test_spec_error_renders_location_and_caret() -> None:
    err = errors.SpecError("unexpected ')'", text="G(x > 0))", line=1, column=9, source="r.yaml")
    assert str(err).splitlines() == ["r.yaml:1:9: unexpected ')'", "    G(x > 0))", "            ^"]
    assert isinstance(err, ValueError)


def test_missing_extra_error_prints_the_pip_line() -> None:
    err = errors.MissingExtraError("the PyBullet backend", "pybullet", module="pybullet")
    assert "pip install 'rover-harness[pybullet]'" in str(err)
    assert isinstance(err, ImportError)


def test_cli_version(capsys: pytest.CaptureFixture[str]) -> None:
    from harness.cli import main

    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0
    assert capsys.readouterr().out.strip() == f"rover-harness {harness.__version__}"
