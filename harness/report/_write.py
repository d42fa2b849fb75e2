"""Write a run's ``report.html``: by ``rover-harness report``, and at the end of every run.

The signature is checked here with the public key given (or the per-user default key's),
together with the archive's hashes (``harness.verdict.verify_run_dir`` without re-evaluating
the rules: ``rover-harness verify`` does that); the page says which was done.
"""

from __future__ import annotations

import logging
import os
from pathlib import Path
from typing import TYPE_CHECKING

from harness import _runfolder as runfolder
from harness._files import atomic_write
from harness.errors import HarnessError, ReportError

if TYPE_CHECKING:
    from harness.execution import RunDir
    from harness.report._page import Signature

__all__ = [
    "REPORT_FILE",
    "build_report",
    "check_signature",
    "write_checked_report",
    "write_compare",
    "write_report",
    "write_run_report",
]

#: The report's name in a run directory (listed in the manifest as unsigned).
REPORT_FILE = runfolder.REPORT


def _key(path: Path | None) -> object | None:
    """The public key of a public or private PEM file (``load_public_key`` reads both); when
    ``None``, the per-user key's (``rover.pub``, else ``rover.key``), or ``None`` without one."""
    from harness.verdict import default_key_path, load_public_key

    if path is None:
        default = default_key_path()
        path = next((p for p in (default.with_suffix(".pub"), default) if p.is_file()), None)
    return None if path is None else load_public_key(path)


def check_signature(run_dir: Path, key: Path | None) -> Signature:
    """Check the verdict's signature and the archive's hashes with ``key`` (a PEM file).

    Raises:
        KeyFileError: ``key`` was given and is not a readable public or private key (without
            ``key``, an unreadable per-user key leaves the signature "not checked").
    """
    from harness.report._page import Signature
    from harness.verdict import verify_run_dir

    try:
        public = _key(key)
    except HarnessError as err:
        if key is not None:
            raise
        return Signature("not checked", f"the key could not be read: {err}")
    if public is None:
        return Signature("not checked", "no public key given (rover-harness report --key)")
    result = verify_run_dir(run_dir, public)  # type: ignore[arg-type]
    if result.ok:
        return Signature(
            "verified",
            "the DSSE signature, the statement and the SHA-256 of every trace and of "
            "metrics.json check out (rover-harness verify also re-evaluates the rules)",
        )
    return Signature("invalid", "; ".join(result.reasons))


def build_report(run_dir: str | Path, *, key: Path | None = None) -> str:
    """The report page of a finished run directory, from its archive alone."""
    return _build(run_dir, key)[0]


def _build(run_dir: str | Path, key: Path | None) -> tuple[str, Signature]:
    from harness.report._load import load_run
    from harness.report._page import render_report

    signature = check_signature(Path(run_dir), key)
    return render_report(load_run(run_dir), signature), signature


def target(path: Path, *, follow: bool = True) -> Path:
    """Where a page for ``path`` goes (a symlink's target), refusing what must not be replaced.

    ``follow=False`` (a run folder's own page): a symlink is refused, not written through. A
    run folder may come from someone else, and its ``report.html`` could point anywhere.
    """
    path = Path(path)
    if path.is_symlink():
        if not follow:
            raise ReportError(
                f"{path}: cannot write the report: it is a symlink (to {os.readlink(path)}), and "
                "a run folder's page is not written through one; remove it, or give --out"
            )
        path = path.resolve()
    if path.exists() and not path.is_file():
        raise ReportError(f"{path}: cannot write the report: it exists and is not a regular file")
    return path


def write_html(path: Path, html: str) -> Path:
    """Write a page atomically (a reader sees the old page or the new one).

    A symlink is written through (its target gets the page); anything else already there that
    is not a regular file (a folder, a device such as ``/dev/full``) is refused, never replaced.
    """
    path = target(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        atomic_write(path, html.encode("utf-8"))
    except OSError as err:
        raise ReportError(f"{path}: cannot write the report: {err.strerror or err}") from err
    return path


def write_report(run_dir: str | Path, out: Path | None = None, *, key: Path | None = None) -> Path:
    """Build a run's report and write it (default ``RUN_DIR/report.html``)."""
    return write_checked_report(run_dir, out, key=key)[0]


def write_checked_report(
    run_dir: str | Path, out: Path | None = None, *, key: Path | None = None
) -> tuple[Path, Signature]:
    """:func:`write_report`, also returning what the page says of the verdict's signature."""
    # the run folder's own page is never written through a symlink; a page the user names is
    own = Path(run_dir) / REPORT_FILE
    path = target(own, follow=False) if out is None else target(Path(out))
    html, signature = _build(run_dir, key)
    if out is not None:
        return write_html(path, html), signature
    try:
        with runfolder.RunFolder.open(run_dir) as folder:
            return _write_own(folder, html), signature
    except OSError as err:
        raise ReportError(f"{own}: cannot write the report: {err.strerror or err}") from err


def _write_own(folder: runfolder.RunFolder, html: str) -> Path:
    """Write a run folder's own ``report.html`` through the folder (never through a link)."""
    try:
        folder.write(REPORT_FILE, html.encode("utf-8"))
    except OSError as err:
        where = folder.path / REPORT_FILE
        raise ReportError(f"{where}: cannot write the report: {err.strerror or err}") from err
    return folder.path / REPORT_FILE


def write_run_report(run: RunDir, key: Path | None) -> Path | None:
    """The end of ``rover-harness run``, once the verdict is signed: write ``report.html``.

    A failure is logged (``run.log``, and a warning on the ``harness.report`` logger, which
    reaches the terminal), never raised: the verdict stands, and ``rover-harness report`` can
    try again.
    """
    try:
        path = _write_own(run.folder, _build(run.path, key)[0])
    except (HarnessError, ImportError, OSError) as err:
        message = f"report.html not written: {err} (rebuild it with: rover-harness report)"
        run.log(message)
        logging.getLogger("harness.report").warning("%s", message)
        return None
    run.log(f"wrote {path.name}")
    return path


def write_compare(
    run_a: str | Path,
    run_b: str | Path,
    out: Path,
    *,
    allow_different_rules: bool = False,
    key: Path | None = None,
) -> tuple[Path, object]:
    """Write the comparison page of two runs; returns its path and the ``Comparison``."""
    from harness.report._compare import build_compare, compare_runs

    target(Path(out))
    c = compare_runs(run_a, run_b, allow_different_rules=allow_different_rules)
    html = build_compare(c, check_signature(c.a.path, key), check_signature(c.b.path, key))
    return write_html(Path(out), html), c
