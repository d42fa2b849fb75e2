"""Plain ``module:function`` policies: code, run only under ``trust: code``.

A callable is bound to the files of its whole top-level package (:func:`package_digest`), found
without importing anything (:func:`callable_root`): the folder or module file ``policy.path``
names, else where the installed environment has it. The process that loads a callable compares
that digest with the certified one before it imports anything of the package, then imports the
package from that place alone and from its sources alone (never from ``__pycache__``, which the
digest does not cover).
"""

from __future__ import annotations

import hashlib
import importlib
import importlib.abc
import importlib.machinery
import importlib.util
import os
import stat
import sys
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np

from harness._files import hash_file
from harness.errors import PolicyError
from harness.policy._protocol import ActionSpec, RowGenerators, Seeded, check_obs

#: Folders the package digest leaves out: compiled files Python writes beside the sources (the
#: loader never reads them, see ``_SourceOnlyLoader``).
_SKIPPED = ("__pycache__",)


def _split(target: str) -> tuple[str, str]:
    module_name, sep, attr = target.partition(":")
    if not sep or not module_name or not attr:
        raise PolicyError(f"callable policy: expected 'module:function', found {target!r}")
    return module_name, attr


def callable_root(target: str, path: str | Path | None = None) -> Path:
    """The folder of ``target``'s top-level package, or its module file, found without
    importing anything.

    ``path`` (the campaign's ``policy.path``) names that folder or file itself; its name must be
    the top-level module's. Without it the installed environment's ``sys.path`` is searched for
    the top-level name only (a dotted name's parents are never imported to find it).

    Raises:
        PolicyError: the target is malformed, or its top-level module is not there, or is a
            namespace package spread over several folders.
    """
    top = _split(target)[0].partition(".")[0]
    if path is not None:
        root = Path(path)
        if root.is_symlink():
            raise PolicyError(f"{root}: policy.path is a symbolic link; name the package itself")
        if root.is_dir() and root.name == top and (root / "__init__.py").is_file():
            return root.absolute()
        if root.is_file() and root.suffix == ".py" and root.stem == top:
            return root.absolute()
        raise PolicyError(
            f"{root}: expected policy.path to be the package folder {top}/ (with __init__.py) "
            f"or the module file {top}.py that target {target!r} imports, found "
            f"{'a folder' if root.is_dir() else 'a file' if root.exists() else 'nothing'}"
        )
    try:
        found = module_root(top)
    except ImportError as err:
        raise PolicyError(f"policy target {target!r}: cannot find {top!r}: {err}") from err
    except SplitPackageError as err:
        raise PolicyError(
            f"policy target {target!r}: {err}; give its package folder as policy.path"
        ) from err
    if found is None:
        raise PolicyError(
            f"policy target {target!r}: no module {top!r} in the installed environment; give "
            "its package folder or module file as policy.path"
        )
    if isinstance(found, str):
        raise PolicyError(f"policy target {target!r}: module {top!r} has no file to digest")
    return found


class SplitPackageError(ValueError):
    """A namespace package spread over several folders: no one digest binds its code."""


def module_root(top: str) -> Path | str | None:
    """The folder of the installed top-level package ``top``, or its module file, found without
    importing it (its real path); ``None`` when there is no such module, and the module's
    origin text when it has no file (a built-in module).

    Raises:
        ImportError: finding it failed.
        SplitPackageError: ``top`` is a namespace package in several folders.
    """
    try:
        spec = importlib.util.find_spec(top)
    except ValueError as err:
        raise ImportError(str(err)) from err
    if spec is None:
        return None
    if spec.submodule_search_locations is not None:
        folders = list(dict.fromkeys(os.path.realpath(p) for p in spec.submodule_search_locations))
        if len(folders) != 1:
            raise SplitPackageError(
                f"{top!r} is a namespace package in {len(folders)} folders ({', '.join(folders)})"
            )
        return Path(folders[0])
    if spec.origin and os.path.isfile(spec.origin):
        return Path(os.path.realpath(spec.origin))
    return str(spec.origin)


def package_files(root: Path) -> list[tuple[str, Path]]:
    """Every file of a package folder (or the one module file), as ``(relative path, path)``
    sorted by relative path, leaving out ``__pycache__`` folders.

    Raises:
        PolicyError: a symbolic link, or anything but folders and regular files, is in it.
    """
    if not root.is_dir():
        return [(root.name, root)]
    found: list[tuple[str, Path]] = []
    for folder, dirs, files in os.walk(root):
        dirs[:] = [d for d in dirs if d not in _SKIPPED]
        for name in (*dirs, *files):
            entry = Path(folder, name)
            mode = entry.lstat().st_mode
            if stat.S_ISLNK(mode):
                raise PolicyError(f"{entry}: a symbolic link in the policy's package")
            if not (stat.S_ISDIR(mode) or stat.S_ISREG(mode)):
                raise PolicyError(f"{entry}: neither a file nor a folder, in the policy's package")
            if stat.S_ISREG(mode):
                found.append((entry.relative_to(root).as_posix(), entry))
    return sorted(found)


def package_digest(root: str | Path) -> str:
    """SHA-256 (hex) of a callable's package: one line ``<file sha256>  <relative path>`` per
    file of :func:`package_files`, in that order; of a module file (or any other file, such as
    a checkpoint), the file's own sha256.

    >>> import tempfile
    >>> with tempfile.TemporaryDirectory() as tmp:
    ...     (Path(tmp) / "pkg").mkdir()
    ...     _ = (Path(tmp) / "pkg" / "__init__.py").write_text("")
    ...     package_digest(Path(tmp) / "pkg")[:12]
    'b1522d29eaf5'
    """
    if not Path(root).is_dir():
        return hash_file(hashlib.sha256(), root).hexdigest()
    lines = [
        f"{hash_file(hashlib.sha256(), path).hexdigest()}  {rel}\n"
        for rel, path in package_files(Path(root))
    ]
    return hashlib.sha256("".join(lines).encode()).hexdigest()


class _SourceOnlyLoader(importlib.machinery.SourceFileLoader):
    """Compiles each module from its source: ``path_stats`` failing makes importlib neither read
    nor write its ``__pycache__`` copy (which the package digest does not cover)."""

    def path_stats(self, path: str) -> Mapping[str, Any]:
        raise OSError(f"{path}: compiled from its source only")


class _PackageFinder(importlib.abc.MetaPathFinder):
    """Finds ``top`` and its submodules at ``root`` alone (nothing beside it is importable)."""

    def __init__(self, top: str, root: Path) -> None:
        self.top = top
        self.root = root

    def find_spec(
        self, fullname: str, path: Sequence[str] | None = None, target: ModuleType | None = None
    ) -> importlib.machinery.ModuleSpec | None:
        del path, target
        if fullname != self.top and not fullname.startswith(f"{self.top}."):
            return None
        file: Path | None = None
        folder: Path | None = None
        if not self.root.is_dir():
            file = self.root if fullname == self.top else None
        else:
            base = self.root.joinpath(*fullname.split(".")[1:])
            if (base / "__init__.py").is_file():
                file, folder = base / "__init__.py", base
            else:
                file = base.with_name(f"{base.name}.py")
        if file is None or not file.is_file():
            return None  # extension modules and the like: the package's own __path__ finds them
        return importlib.util.spec_from_file_location(
            fullname,
            file,
            loader=_SourceOnlyLoader(fullname, str(file)),
            submodule_search_locations=None if folder is None else [str(folder)],
        )


def _import_from(root: Path, module_name: str) -> ModuleType:
    """Import ``module_name`` from the package (or module file) at ``root`` only."""
    top = module_name.partition(".")[0]
    loaded = sys.modules.get(top)
    if loaded is not None:
        where = getattr(loaded, "__file__", None)
        origin = Path(where).parent if where and root.is_dir() else where
        if origin is None or os.path.realpath(origin) != os.path.realpath(root):
            raise PolicyError(
                f"{root}: this process has already imported a module {top!r} from {where}; "
                "rename the policy's package"
            )
    elif not any(
        isinstance(f, _PackageFinder) and f.top == top and f.root == root for f in sys.meta_path
    ):
        sys.meta_path.insert(0, _PackageFinder(top, root))
    return importlib.import_module(module_name)


def _resolve(target: str, root: Path | None) -> Callable[..., Any]:
    module_name, attr = _split(target)
    try:
        obj: Any = (
            importlib.import_module(module_name)
            if root is None
            else _import_from(root, module_name)
        )
    except ImportError as err:
        raise PolicyError(
            f"callable policy {target!r}: cannot import {module_name!r}: {err}"
        ) from err
    for part in attr.split("."):
        if not hasattr(obj, part):
            raise PolicyError(f"callable policy {target!r}: module {module_name!r} has no {attr!r}")
        obj = getattr(obj, part)
    if not callable(obj):
        raise PolicyError(
            f"callable policy {target!r}: expected a callable, found {type(obj).__name__}"
        )
    return obj  # type: ignore[no-any-return]


class CallablePolicy(Seeded):
    """A plain function from a batch of observations to a batch of actions.

    The function is named ``"module:function"`` or passed directly. A name is imported from
    ``path`` (the package folder or module file of its top-level module) when given, else from
    the installed environment. With ``sha256`` the package's :func:`package_digest` must equal
    it, checked before anything of the package is imported. If the function accepts a keyword
    ``rng``, it receives one ``numpy.random.Generator`` per batch row, seeded by :meth:`reset`,
    so a stochastic function stays reproducible however rows are batched.

    >>> pol = CallablePolicy("numpy:sign", action_spec=ActionSpec.box([-1.0], [1.0]))
    >>> pol.predict(np.array([[-3.0], [2.0]]))
    array([[-1.],
           [ 1.]])

    Raises:
        PolicyError: the target is malformed or missing, or its package's digest is not
            ``sha256``.
    """

    def __init__(
        self,
        target: str | Callable[..., Any],
        *,
        path: str | Path | None = None,
        sha256: str | None = None,
        action_spec: ActionSpec | None = None,
        observation_shape: tuple[int, ...] | None = None,
    ) -> None:
        if isinstance(target, str):
            root = None if path is None and sha256 is None else callable_root(target, path)
            found = None if root is None or sha256 is None else package_digest(root)
            if found != sha256:
                raise PolicyError(
                    f"{root}: the package of callable {target!r} has sha256 {found}, but the "
                    f"campaign certifies {sha256}; nothing of it was imported"
                )
            self._fn = _resolve(target, None if path is None else root)
            self.target = target
        else:
            self._fn = target
            self.target = _qualname(target)
        self.action_spec = action_spec
        self.observation_shape = observation_shape
        self._wants_rng = _accepts_rng(self._fn)
        self._rng = RowGenerators()

    def __repr__(self) -> str:
        return f"CallablePolicy({self.target!r})"

    def predict(self, obs: np.ndarray) -> np.ndarray:
        obs = check_obs(obs, self.observation_shape, self.target)
        kwargs = {"rng": self._rng.rows(obs.shape[0], where=self.target)} if self._wants_rng else {}
        try:
            out = np.asarray(self._fn(obs, **kwargs))
        except PolicyError:
            raise
        except Exception as err:  # user code: report where it failed
            raise PolicyError(f"{self.target}: failed on a batch {obs.shape}: {err!r}") from err
        if self.action_spec is None:
            if out.ndim == 0 or out.shape[0] != obs.shape[0]:
                raise PolicyError(
                    f"{self.target}: expected {obs.shape[0]} actions, found shape {out.shape}"
                )
            return out
        return self.action_spec.check(out, where=self.target, rows=obs.shape[0])


def _qualname(fn: Callable[..., Any]) -> str:
    return f"{getattr(fn, '__module__', '?')}:{getattr(fn, '__qualname__', repr(fn))}"


def _accepts_rng(fn: Callable[..., Any]) -> bool:
    import inspect

    try:
        return "rng" in inspect.signature(fn).parameters
    except (TypeError, ValueError):  # builtins without a signature
        return False
