"""The identity of the code that produces evidence: a digest of the harness and backend sources.

A verdict names the code that rolled the policy out and evaluated the rules, so that a run from an
edited checkout cannot pass for one from the released code. The digest covers every ``.py`` file
of the importable ``harness`` and ``backends`` packages (wherever they are installed), sorted by
path relative to the package root; a checkout additionally reports whether its tree is dirty.

>>> a = code_identity(); b = code_identity()
>>> a.digest == b.digest and len(a.digest) == 64
True
"""

from __future__ import annotations

import hashlib
import importlib.util
import re
import subprocess
from functools import lru_cache
from pathlib import Path
from typing import Annotated

from pydantic import BaseModel, ConfigDict, Field

from harness._files import file_sha256

__all__ = [
    "CODE_DIGEST_RULE",
    "CodeIdentity",
    "code_identity",
    "git_commit",
    "git_output",
    "source_digest",
]

#: How the digest is computed, recorded beside it so a verifier can recompute it.
CODE_DIGEST_RULE = (
    "sha256 over lines '<sha256 of file bytes>  <package>/<relative path>\\n' for every *.py file "
    "of the packages harness and backends, sorted by that path"
)

#: Packages whose sources are the code of record.
PACKAGES = ("harness", "backends")


class CodeIdentity(BaseModel):
    """The digest of the sources, how many files it covers, the checkout's state (``dirty``
    ``None`` outside a git checkout) and how the digest is computed (the statement's ``code``)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    digest: Annotated[str, Field(pattern=r"^[0-9a-f]{64}$")]
    files: Annotated[int, Field(ge=1)]
    git_commit: str | None
    dirty: bool | None
    rule: str = CODE_DIGEST_RULE


def _package_root(name: str) -> Path | None:
    spec = importlib.util.find_spec(name)
    if spec is None or not spec.submodule_search_locations:
        return None
    return Path(next(iter(spec.submodule_search_locations)))


def source_digest(roots: dict[str, Path]) -> tuple[str, int]:
    """Digest (hex) and file count of the ``*.py`` files under each named root."""
    lines: list[str] = []
    for name, root in sorted(roots.items()):
        for path in sorted(root.rglob("*.py")):
            if "__pycache__" in path.parts:
                continue
            rel = f"{name}/{path.relative_to(root).as_posix()}"
            lines.append(f"{file_sha256(path)}  {rel}\n")
    lines.sort(key=lambda line: line.split("  ", 1)[1])
    return hashlib.sha256("".join(lines).encode()).hexdigest(), len(lines)


def git_output(folder: Path, *args: str) -> str | None:
    """stdout of ``git -C folder ARGS``, or ``None`` when git fails or is missing."""
    try:
        out = subprocess.run(
            ["git", "-C", str(folder), *args],
            capture_output=True,
            text=True,
            timeout=10,
            check=False,
        )
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout if out.returncode == 0 else None


def git_commit(path: str | Path) -> str | None:
    """``git rev-parse HEAD`` of the repository holding ``path``; None when there is none."""
    folder = Path(path)
    out = git_output(folder if folder.is_dir() else folder.parent, "rev-parse", "HEAD")
    commit = (out or "").strip()
    return commit if re.fullmatch(r"[0-9a-f]{40,64}", commit) else None


def _status(folder: Path) -> str | None:
    return git_output(folder, "status", "--porcelain", "--untracked-files=no", "--", ".")


@lru_cache(maxsize=1)
def code_identity() -> CodeIdentity:
    """The identity of the running code (computed once per process)."""
    roots = {name: root for name in PACKAGES if (root := _package_root(name)) is not None}
    digest, files = source_digest(roots)
    harness_root = roots.get("harness")
    commit = None if harness_root is None else git_commit(harness_root)
    dirty = None
    mine = None if harness_root is None or commit is None else _status(harness_root)
    if mine is not None:  # a backends folder outside the checkout counts as clean
        others = [_status(root) or "" for name, root in roots.items() if name != "harness"]
        dirty = bool(mine.strip() or any(status.strip() for status in others))
    return CodeIdentity(digest=digest, files=files, git_commit=commit, dirty=dirty)
