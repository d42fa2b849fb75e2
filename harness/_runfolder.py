"""The names of a run folder's files: the one place that knows them.

A run folder (documented in ``docs/run-output.md``) is written by ``harness.execution`` and
``harness.certification``, checked by ``harness.verdict``, drawn by ``harness.report``, found by
``harness.nightly``, the command line and the pytest plugin; all of them take its file names
from here::

    RUN_DIR/
      campaign.yaml        the campaign file as given (byte copy)
      campaign.json        the effective campaign (overrides applied), with its digest
      rules.yaml           the rule file as read (byte copy), so the archive is self-contained
      traces/rollout-00000.parquet ...
      traces/rollout-00000.rosbag2/ ...  files a backend attached to that trace (a rosbag2;
                           harness.execution._attachments)
      journal.jsonl        one line per archived trace, appended (and fsynced) after its file
      run.log              what happened, line by line, across every invocation
      manifest.json        every archived trace with its file's SHA-256 and its data digest
      status.json          counts and the rollouts that did not complete, with the reason
      metrics.json         the metrics report
      verdict.json         the signed verdict (DSSE envelope)
      registration.jsonl   the run's line in the run registry (signed; the verdict names its
                           digest), written before the first rollout
      report.html          the run's report: a view rebuilt from the above, listed in the
                           manifest as unsigned, never evidence
      after_stop/          a sequential run's traces that finished after it stopped
      .lock                held (flock) by the one process writing the folder

A run folder is a tree the harness owns: every write, delete and read of its files goes through
:class:`RunFolder`, which holds the folder open and names every entry relative to it without
following a link, so nothing done in a run folder reaches outside it, whatever links, FIFOs or
devices someone put there.

>>> trace_file("rollout-00003"), is_run_folder(Path("/nonexistent"))
('traces/rollout-00003.parquet', False)
"""

from __future__ import annotations

import contextlib
import errno
import os
import shutil
import stat
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from harness._files import (
    MAX_DOCUMENT_BYTES,
    NotRegularFileError,
    append_in,
    file_kind,
    file_sha256,
    is_temporary,
    open_in,
    render_json,
    replace_in,
)

__all__ = [
    "AFTER_STOP",
    "CAMPAIGN_JSON",
    "CAMPAIGN_YAML",
    "JOURNAL",
    "LOCK",
    "LOG",
    "MANIFEST",
    "METRICS",
    "RECORDS",
    "REGISTRATION",
    "REPORT",
    "RULES",
    "STATUS",
    "TRACES",
    "TRACE_SUFFIX",
    "UNSIGNED_FILES",
    "VERDICT",
    "RunFolder",
    "is_run_folder",
    "trace_file",
    "unvouched_files",
]

CAMPAIGN_YAML = "campaign.yaml"
CAMPAIGN_JSON = "campaign.json"
RULES = "rules.yaml"
JOURNAL = "journal.jsonl"
LOG = "run.log"
MANIFEST = "manifest.json"
STATUS = "status.json"
METRICS = "metrics.json"
VERDICT = "verdict.json"
REPORT = "report.html"
TRACES = "traces"
TRACE_SUFFIX = ".parquet"
LOCK = ".lock"
AFTER_STOP = "after_stop"
REGISTRATION = "registration.jsonl"

#: The run's own records beside the verdict, the traces and the metrics: regenerated from the
#: signed statement by ``verify`` and compared byte for byte.
RECORDS = (CAMPAIGN_YAML, CAMPAIGN_JSON, RULES, MANIFEST, STATUS)

#: Files of a run folder that are views of the evidence, rebuilt from it, never signed.
UNSIGNED_FILES = (REPORT,)


def trace_file(trace_id: str) -> str:
    """Where a run folder archives one trace, relative to it (POSIX separators)."""
    return f"{TRACES}/{trace_id}{TRACE_SUFFIX}"


def is_run_folder(path: Path) -> bool:
    """Whether ``path`` holds a run (its ``campaign.json``, a regular file and not a link, is
    written before any rollout)."""
    try:
        return stat.S_ISREG(os.lstat(Path(path) / CAMPAIGN_JSON).st_mode)
    except OSError:
        return False


#: Every name the harness writes at a run folder's top level (``traces/`` is checked file by file
#: against the verdict by ``harness.verdict.verify_run_dir``).
_OWN = frozenset(
    (*RECORDS, METRICS, VERDICT, *UNSIGNED_FILES, LOG, JOURNAL, LOCK, TRACES, REGISTRATION)
)
#: The run folder's own folders (everything else of its own is a regular file).
_FOLDERS = frozenset((TRACES, AFTER_STOP))


def unvouched_files(run_dir: Path) -> list[str]:
    """The files beside a run's own, relative to ``run_dir`` and sorted: nothing vouches for
    them and nothing of rover-harness reads or runs them (a planted ``torch.py``, a folder of
    modules). Links are listed, never followed.
    """
    run = Path(run_dir)
    found: list[str] = []
    for entry in sorted(run.iterdir()) if run.is_dir() else ():
        if entry.name in _OWN:
            continue
        if entry.is_dir() and not entry.is_symlink():
            for folder, dirs, files in os.walk(entry):  # never follows links
                found += [Path(folder, f).relative_to(run).as_posix() for f in files]
                found += [
                    Path(folder, d).relative_to(run).as_posix()
                    for d in dirs
                    if Path(folder, d).is_symlink()
                ]
        else:
            found.append(entry.name)
    return sorted(found)


class RunFolder:
    """A run folder held open: the one place the harness writes, deletes and reads its files.

    Entries are named relative to the folder with POSIX separators
    (``"traces/rollout-00003.parquet"``); each part is a plain name (never ``..``) opened
    relative to the folder's descriptor without following a link (``O_NOFOLLOW``, ``dir_fd``),
    so nothing done here leaves the folder. Only regular files and the folder's own folders are
    used: a link, FIFO, device or socket in an entry's place is refused
    (:class:`~harness._files.NotRegularFileError`, naming it), never followed, opened or
    replaced. Writes are :func:`~harness._files.replace_in` (atomic, durable) and
    :func:`~harness._files.append_in` (one ``write``, ``fsync``ed).

    The folder itself is the one the caller names (a link to it is the user's own naming).

    >>> import tempfile
    >>> with tempfile.TemporaryDirectory() as tmp, RunFolder.open(Path(tmp), create=True) as f:
    ...     f.mkdir(TRACES); f.write("traces/a.txt", b"hi")
    ...     f.listdir(TRACES), f.read("traces/a.txt")
    (['a.txt'], b'hi')
    """

    def __init__(self, path: Path, fd: int) -> None:
        self.path = Path(path)
        self._fd: int | None = fd

    @classmethod
    def open(cls, path: str | os.PathLike[str], *, create: bool = False) -> RunFolder:
        """Hold the folder ``path`` open (``create``: making it, and its parents, if missing).

        Raises:
            FileNotFoundError: there is no such folder (and not ``create``).
            NotRegularFileError: ``path`` is something other than a folder.
        """
        folder = Path(path)
        if create:
            folder.parent.mkdir(parents=True, exist_ok=True)
            with contextlib.suppress(FileExistsError):
                os.mkdir(folder)
        try:
            fd = os.open(folder, os.O_RDONLY | os.O_DIRECTORY | os.O_NONBLOCK | os.O_CLOEXEC)
        except NotADirectoryError as err:
            found = file_kind(os.stat(folder).st_mode)
            raise NotRegularFileError(
                errno.ENOTDIR, f"expected a folder, found {found}", str(folder)
            ) from err
        return cls(folder, fd)

    def close(self) -> None:
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None

    def __enter__(self) -> RunFolder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def fd(self) -> int:
        if self._fd is None:
            raise ValueError(f"{self.path}: the run folder was closed")
        return self._fd

    # -- names ----------------------------------------------------------------------------

    def _split(self, name: str) -> list[str]:
        parts = name.split("/")
        if any(part in ("", ".", "..") for part in parts):
            raise NotRegularFileError(
                errno.EINVAL,
                "expected a name inside the run folder, found one that leaves it",
                str(self.path / name),
            )
        return parts

    def _open_folder(self, parts: list[str]) -> int:
        """A new descriptor of the folder ``parts`` (each part opened without following)."""
        fd = os.dup(self.fd)
        for i, part in enumerate(parts):
            try:
                inner = os.open(
                    part, os.O_RDONLY | os.O_DIRECTORY | os.O_NOFOLLOW | os.O_CLOEXEC, dir_fd=fd
                )
            except OSError as err:
                where = self.path.joinpath(*parts[: i + 1])
                st = _lstat_in(fd, part)
                os.close(fd)
                if st is not None and not stat.S_ISDIR(st.st_mode):
                    raise NotRegularFileError(
                        errno.ENOTDIR,
                        f"expected a folder of the run folder, found {file_kind(st.st_mode)}",
                        str(where),
                    ) from err
                raise
            os.close(fd)
            fd = inner
        return fd

    def _parent(self, name: str) -> tuple[int, str]:
        """``(descriptor of the folder holding name, its last part)``; close the descriptor."""
        *folders, last = self._split(name)
        return self._open_folder(folders), last

    # -- reading --------------------------------------------------------------------------

    def stat(self, name: str) -> os.stat_result | None:
        """What is at ``name`` (a link is not followed), or ``None``."""
        fd, last = self._parent(name)
        try:
            return _lstat_in(fd, last)
        finally:
            os.close(fd)

    def is_file(self, name: str) -> bool:
        st = self.stat(name)
        return st is not None and stat.S_ISREG(st.st_mode)

    def listdir(self, name: str = "") -> list[str]:
        """The names in the folder ``name`` (``""``: the run folder), sorted."""
        fd = self._open_folder(self._split(name) if name else [])
        try:
            return sorted(os.listdir(fd))
        finally:
            os.close(fd)

    def read(self, name: str, *, max_bytes: int = MAX_DOCUMENT_BYTES, what: str = "file") -> bytes:
        """The bytes of the regular file ``name``, at most ``max_bytes`` of them."""
        fd = self._open_regular(name, os.O_RDONLY)
        try:
            size = os.fstat(fd).st_size
            with os.fdopen(os.dup(fd), "rb") as fh:
                data = fh.read(max_bytes + 1)
        finally:
            os.close(fd)
        if max(size, len(data)) > max_bytes:
            found = f"{what} is more than the {max_bytes} bytes accepted"
            raise NotRegularFileError(errno.EFBIG, found, str(self.path / name))
        return data

    def sha256(self, name: str) -> str:
        """SHA-256 (hex) of the regular file ``name``'s bytes."""
        fd, last = self._parent(name)
        try:
            return file_sha256(last, dir_fd=fd)
        except NotRegularFileError as err:
            raise NotRegularFileError(err.errno, err.strerror, str(self.path / name)) from err
        finally:
            os.close(fd)

    def _open_regular(self, name: str, flags: int) -> int:
        fd, last = self._parent(name)
        try:
            return open_in(fd, last, flags, self.path / name)
        finally:
            os.close(fd)

    # -- writing --------------------------------------------------------------------------

    def write(self, name: str, data: bytes) -> None:
        """Replace the file ``name`` with ``data``, atomically and durably."""
        fd, last = self._parent(name)
        try:
            replace_in(fd, last, data, self.path / name)
        finally:
            os.close(fd)

    def write_json(self, name: str, doc: Mapping[str, Any] | list[Any]) -> Path:
        """:meth:`write` of ``render_json(doc)``; returns the file's path."""
        self.write(name, render_json(doc))
        return self.path / name

    def append(self, name: str, data: bytes) -> None:
        """Append ``data`` to the file ``name`` (created if missing) in one ``write``."""
        fd, last = self._parent(name)
        try:
            append_in(fd, last, data, self.path / name)
        finally:
            os.close(fd)

    def open_lock(self, name: str = LOCK) -> int:
        """A read-only descriptor of the lock file ``name`` (created if missing), to ``flock``."""
        return self._open_regular(name, os.O_RDONLY | os.O_CREAT)

    def overwrite(self, name: str, data: bytes) -> None:
        """Write ``data`` over the regular file ``name`` in place (the same file, truncated:
        a lock's note, where a replaced file would not be the one locked)."""
        fd = self._open_regular(name, os.O_WRONLY | os.O_TRUNC)
        try:
            with os.fdopen(os.dup(fd), "wb") as fh:
                fh.write(data)
        finally:
            os.close(fd)

    def mkdir(self, name: str) -> None:
        """Make the folder ``name`` unless it is one already (a link there is refused)."""
        fd, last = self._parent(name)
        try:
            try:
                os.mkdir(last, dir_fd=fd)
            except FileExistsError:
                st = _lstat_in(fd, last)
                if st is not None and not stat.S_ISDIR(st.st_mode):
                    raise NotRegularFileError(
                        errno.ENOTDIR,
                        f"expected a folder of the run folder, found {file_kind(st.st_mode)}",
                        str(self.path / name),
                    ) from None
        finally:
            os.close(fd)

    def remove(self, name: str) -> None:
        """Remove the entry ``name`` if there is one: a file, a link (never what it points to)
        or a folder with everything in it (``shutil.rmtree`` by descriptor: links inside are
        removed, not followed)."""
        fd, last = self._parent(name)
        try:
            st = _lstat_in(fd, last)
            if st is None:
                return
            if stat.S_ISDIR(st.st_mode):
                shutil.rmtree(last, dir_fd=fd)
            else:
                os.unlink(last, dir_fd=fd)
        finally:
            os.close(fd)

    def rename(self, source: str, target: str) -> None:
        """Move the entry ``source`` to ``target`` (replacing a file there), inside the folder."""
        src_fd, src = self._parent(source)
        try:
            dst_fd, dst = self._parent(target)
            try:
                os.replace(src, dst, src_dir_fd=src_fd, dst_dir_fd=dst_fd)
                os.fsync(dst_fd)
            finally:
                os.close(dst_fd)
        finally:
            os.close(src_fd)

    # -- what the harness refuses to touch ------------------------------------------------

    def foreign_entry(self) -> str | None:
        """The first of the harness's own entries that is not what the harness writes there
        (``"traces is a symbolic link"``), or ``None``.

        Checked: every top-level name of the layout and every temporary file, which must be
        regular files (``traces/`` and ``after_stop/`` folders), and everything under the
        folders, which must be regular files or folders. What else lies at the top level is
        the user's (:func:`unvouched_files`) and is never touched.
        """
        todo: list[str] = []
        for name in self.listdir():
            if name not in _OWN and name != AFTER_STOP and not is_temporary(name):
                continue
            st = self.stat(name)
            if st is None:
                continue
            want_folder = name in _FOLDERS
            if stat.S_ISDIR(st.st_mode) if want_folder else stat.S_ISREG(st.st_mode):
                if want_folder:
                    todo.append(name)
                continue
            return f"{name} is {file_kind(st.st_mode)}{self._link_target(name, st)}"
        while todo:  # no recursion: a hostile tree may be deep
            folder = todo.pop()
            for name in self.listdir(folder):
                entry = f"{folder}/{name}"
                st = self.stat(entry)
                if st is None or stat.S_ISREG(st.st_mode):
                    continue
                if stat.S_ISDIR(st.st_mode):
                    todo.append(entry)
                    continue
                return f"{entry} is {file_kind(st.st_mode)}{self._link_target(entry, st)}"
        return None

    def _link_target(self, name: str, st: os.stat_result) -> str:
        if not stat.S_ISLNK(st.st_mode):
            return ""
        fd, last = self._parent(name)
        try:
            return f" (to {os.readlink(last, dir_fd=fd)})"
        finally:
            os.close(fd)


def _lstat_in(dir_fd: int, name: str) -> os.stat_result | None:
    try:
        return os.stat(name, dir_fd=dir_fd, follow_symlinks=False)
    except FileNotFoundError:
        return None
