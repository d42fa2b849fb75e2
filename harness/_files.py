"""Files the harness writes and reads: one atomic write, and bounded reads of regular files.

Every file rover-harness writes whole (traces, JSON documents, verdicts, keys, checkpoints,
copies of campaign and rule files) goes through :func:`atomic_write`: a fresh temporary file
beside the target (created ``O_EXCL`` with mode 0666 less the umask, like any file the user's
tools create, unless a mode is given), its bytes ``fsync``ed, renamed over the target, and the
directory ``fsync``ed, so that after a crash or power loss a reader finds the old file or the
new one, never a part, and the rename itself is durable. :func:`replace_in` and
:func:`append_in` do the same relative to an open folder (a ``dir_fd``), never following a
link: ``harness._runfolder.RunFolder`` writes a run folder's files with them. Temporary files
are named
``.<name>.<random>.tmp`` (:func:`is_temporary`), so a resumed run can recognise and remove the
ones a killed writer left.

Every file the harness reads from a user or an archive (campaign and rule files, traces,
verdicts) goes through :func:`read_regular`: a symlink to ``/dev/zero``, a FIFO or a device is
refused before a byte is read, and so is a file larger than the format can sensibly be. Every
JSON document read from such a file goes through :func:`load_json`, which refuses one nested
deeper than :data:`MAX_JSON_DEPTH` before Python's parser would run out of stack.
"""

from __future__ import annotations

import contextlib
import errno
import hashlib
import json
import os
import re
import secrets
import stat
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any, Protocol, TypeVar

__all__ = [
    "MAX_DOCUMENT_BYTES",
    "MAX_JSON_DEPTH",
    "MAX_TRACE_BYTES",
    "JsonTooDeepError",
    "NotRegularFileError",
    "append_durably",
    "append_in",
    "atomic_write",
    "atomic_write_json",
    "check_regular",
    "file_kind",
    "file_sha256",
    "hash_file",
    "is_temporary",
    "load_json",
    "open_in",
    "read_regular",
    "render_json",
    "replace_in",
]

#: Largest campaign, rule or verdict file read (a real one is a few kB; a verdict with
#: thousands of rollouts a few MB).
MAX_DOCUMENT_BYTES = 64 << 20
#: Largest trace file read (a rollout of 10^6 samples of 20 signals is ~160 MB).
MAX_TRACE_BYTES = 1 << 30

#: The deepest a JSON document read may nest (arrays and objects inside each other). What the
#: harness writes nests a few levels around a campaign's own data, which YAML's limit of 100
#: bounds; Python's parser fails with a RecursionError near 1000.
MAX_JSON_DEPTH = 200

_TMP_SUFFIX = ".tmp"


class _Hash(Protocol):
    def update(self, data: bytes, /) -> None: ...


_Hasher = TypeVar("_Hasher", bound=_Hash)


class NotRegularFileError(OSError):
    """A path that should name a regular file names something else, or a file too large.

    An ``OSError`` (``strerror`` says what was expected and found, ``filename`` is the path):
    callers that turn unreadable files into their own errors (``CampaignError``,
    ``TraceFileError``) catch it with the others.
    """


def check_regular(path: str | os.PathLike[str], *, max_bytes: int, what: str = "file") -> int:
    """The size of ``path`` after checking it is a regular file of at most ``max_bytes``.

    Symlinks are followed (a link to a regular file is fine); what they lead to must be a
    regular file, not a device (``/dev/zero``), FIFO, socket or directory.

    Raises:
        FileNotFoundError: there is no such file.
        NotRegularFileError: it is not a regular file, or is larger than ``max_bytes``.
    """
    st = os.stat(path)
    _require_regular(path, st, f"expected {what} to be a regular file")
    if st.st_size > max_bytes:
        found = f"{what} is {st.st_size} bytes, more than the {max_bytes} accepted"
        raise NotRegularFileError(errno.EFBIG, found, os.fspath(path))
    return st.st_size


def _require_regular(path: str | os.PathLike[str], st: os.stat_result, expected: str) -> None:
    """Raise :class:`NotRegularFileError` ("<expected>, found a FIFO") unless ``st`` is of a
    regular file."""
    if not stat.S_ISREG(st.st_mode):
        found = f"{expected}, found {file_kind(st.st_mode)}"
        raise NotRegularFileError(errno.EINVAL, found, os.fspath(path))


def _write_all(fd: int, data: bytes) -> None:
    view = memoryview(data)
    while view:
        view = view[os.write(fd, view) :]


def read_regular(
    path: str | os.PathLike[str], *, max_bytes: int = MAX_DOCUMENT_BYTES, what: str = "file"
) -> bytes:
    """The bytes of a regular file of at most ``max_bytes`` (see :func:`check_regular`).

    The file is opened without blocking (a FIFO swapped in after the check cannot hang the
    read) and read at most ``max_bytes + 1`` bytes, so a file growing meanwhile is refused too.
    """
    check_regular(path, max_bytes=max_bytes, what=what)
    fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK)
    try:
        _require_regular(path, os.fstat(fd), f"expected {what} to be a regular file")
        with os.fdopen(os.dup(fd), "rb") as fh:
            data = fh.read(max_bytes + 1)
    finally:
        os.close(fd)
    if len(data) > max_bytes:
        found = f"{what} is more than the {max_bytes} bytes accepted"
        raise NotRegularFileError(errno.EFBIG, found, os.fspath(path))
    return data


_KINDS = {
    stat.S_IFDIR: "a directory",
    stat.S_IFLNK: "a symbolic link",
    stat.S_IFCHR: "a character device",
    stat.S_IFBLK: "a block device",
    stat.S_IFIFO: "a FIFO",
    stat.S_IFSOCK: "a socket",
    stat.S_IFREG: "a regular file",
}


def file_kind(mode: int) -> str:
    """What a file of mode ``mode`` is, for messages.

    >>> file_kind(stat.S_IFIFO), file_kind(stat.S_IFREG)
    ('a FIFO', 'a regular file')
    """
    return _KINDS.get(stat.S_IFMT(mode), "a special file")


def is_temporary(name: str) -> bool:
    """Whether a file name is one :func:`atomic_write` uses for its temporary files.

    >>> is_temporary(".rollout-00003.parquet.1f2e3d4c5b6a.tmp"), is_temporary("rollout-1.parquet")
    (True, False)
    """
    return name.startswith(".") and name.endswith(_TMP_SUFFIX)


def _fsync_directory(path: str | os.PathLike[str]) -> None:
    """``fsync`` a directory, so the names created or renamed in it survive a crash."""
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
    except OSError:  # pragma: no cover - platforms without directory fds
        return
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def open_in(
    dir_fd: int, name: str, flags: int, where: str | os.PathLike[str], *, mode: int = 0o666
) -> int:
    """Open ``name`` in the folder ``dir_fd`` without following a link and without blocking,
    and check it is a regular file; returns the descriptor.

    ``where`` names the file in messages. A symbolic link, FIFO, device, socket or folder in
    ``name``'s place is refused (:class:`NotRegularFileError` "found a symbolic link"), never
    opened through or waited on.

    Raises:
        FileNotFoundError: there is no such file (and ``flags`` has no ``O_CREAT``).
        NotRegularFileError: it is not a regular file.
    """
    flags |= os.O_NOFOLLOW | os.O_NONBLOCK | os.O_CLOEXEC
    try:
        fd = os.open(name, flags, mode, dir_fd=dir_fd)
    except OSError:  # ELOOP (a link), ENXIO (a FIFO), EISDIR, ...: say what is there
        try:
            st = os.stat(name, dir_fd=dir_fd, follow_symlinks=False)
        except OSError:
            st = None
        if st is not None:
            _require_regular(where, st, "expected a regular file")
        raise
    try:
        _require_regular(where, os.fstat(fd), "expected a regular file")
    except BaseException:
        os.close(fd)
        raise
    return fd


def replace_in(
    dir_fd: int,
    name: str,
    data: bytes | Callable[[Path], None],
    where: str | os.PathLike[str],
    *,
    mode: int | None = None,
    exclusive: bool = False,
) -> None:
    """:func:`atomic_write` of the file ``name`` in the folder ``dir_fd`` (``where`` is its
    path, for messages and for a ``data`` that writes by path).

    Every step names the file relative to ``dir_fd`` and never follows a link: the temporary
    file is created ``O_EXCL | O_NOFOLLOW``, and the rename replaces the name itself (a link
    put there meanwhile is replaced, its target untouched).
    """
    where = Path(where)
    with contextlib.suppress(FileNotFoundError):  # only a regular file is ever replaced
        st = os.stat(name, dir_fd=dir_fd, follow_symlinks=False)
        _require_regular(where, st, "expected a regular file (or none) to replace")
    tmp = f".{name}.{secrets.token_hex(6)}{_TMP_SUFFIX}"
    flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW | os.O_CLOEXEC
    try:
        fd = os.open(tmp, flags, 0o666 if mode is None else mode, dir_fd=dir_fd)
    except OSError as err:  # named as the file asked for, never as the temporary one
        said = f"{err.strerror} (no new file can be made in its folder)"
        raise type(err)(err.errno, said, os.fspath(where)) from err
    try:
        try:
            if mode is not None:
                os.fchmod(fd, mode)  # the umask may have taken bits the caller asked for
            if isinstance(data, bytes):
                _write_all(fd, data)
        finally:
            os.close(fd)
        if not isinstance(data, bytes):
            data(where.with_name(tmp))
        fd = open_in(dir_fd, tmp, os.O_RDONLY, where.with_name(tmp))
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
        if exclusive:
            os.link(tmp, name, src_dir_fd=dir_fd, dst_dir_fd=dir_fd, follow_symlinks=False)
            os.unlink(tmp, dir_fd=dir_fd)
        else:
            os.replace(tmp, name, src_dir_fd=dir_fd, dst_dir_fd=dir_fd)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp, dir_fd=dir_fd)
        raise
    os.fsync(dir_fd)


def atomic_write(
    path: str | os.PathLike[str],
    data: bytes | Callable[[Path], None],
    *,
    mode: int | None = None,
    exclusive: bool = False,
) -> None:
    """Replace ``path`` atomically and durably with ``data`` (bytes, or a writer of a path).

    Args:
        path: the file to write; its folder must exist.
        data: the new content, or a function that writes the content to the path it is given
            (for libraries that write files themselves, such as pyarrow or SB3).
        mode: permission bits for the new file; ``None`` gives 0666 less the umask, like
            ``open(path, "w")`` (a private key passes 0o600).
        exclusive: never replace an existing file: the complete new file is linked into place
            only if ``path`` does not exist (``FileExistsError`` otherwise).

    Raises:
        FileExistsError: ``exclusive`` and ``path`` exists.
        NotRegularFileError: ``path`` exists and is not a regular file (a device such as
            ``/dev/full``, a FIFO, a folder, a symbolic link): it is left as it was.
        OSError: the file or its folder cannot be written (read-only, full, missing); the
            temporary file is removed and the old file, if any, is left as it was.
    """
    target = Path(path)
    dir_fd = os.open(target.parent, os.O_RDONLY | os.O_DIRECTORY | os.O_CLOEXEC)
    try:
        replace_in(dir_fd, target.name, data, target, mode=mode, exclusive=exclusive)
    finally:
        os.close(dir_fd)


def append_in(dir_fd: int, name: str, data: bytes, where: str | os.PathLike[str]) -> None:
    """:func:`append_durably` to the file ``name`` in the folder ``dir_fd``, never through a
    link (``where`` names it in messages)."""
    try:
        os.stat(name, dir_fd=dir_fd, follow_symlinks=False)
        new = False
    except FileNotFoundError:
        new = True
    fd = open_in(dir_fd, name, os.O_WRONLY | os.O_APPEND | os.O_CREAT, where)
    try:
        _write_all(fd, data)
        os.fsync(fd)
    finally:
        os.close(fd)
    if new:
        os.fsync(dir_fd)


def append_durably(path: str | os.PathLike[str], data: bytes) -> None:
    """Append ``data`` to ``path`` in one ``write`` on an ``O_APPEND`` file, then ``fsync`` it
    (and its folder when the file is new): the one append of a journal or ledger line.

    A line written in one ``write`` on an ``O_APPEND`` file is never interleaved with another
    process's line; one cut short by a crash is the last line, which readers of journals and
    ledgers recognise and skip. A link at ``path`` is followed (a user's ledger may be one);
    a run folder's own files are appended to with :func:`append_in`, which never follows one.
    """
    target = Path(path)
    new = not target.exists()
    # O_NONBLOCK: a FIFO put in the file's place is refused (ENXIO), not waited on
    fd = os.open(target, os.O_WRONLY | os.O_APPEND | os.O_CREAT | os.O_NONBLOCK, 0o666)
    try:
        _require_regular(path, os.fstat(fd), "expected a regular file to append to")
        _write_all(fd, data)
        os.fsync(fd)
    finally:
        os.close(fd)
    if new:
        _fsync_directory(target.parent)


def render_json(doc: Mapping[str, Any] | list[Any]) -> bytes:
    """The bytes of every JSON document the harness writes to a file.

    Indented by two, keys sorted, one final newline, UTF-8, and no ``NaN``/``Infinity`` (not
    JSON: a ``ValueError``). One rendering, so ``verify`` can regenerate a run directory's files
    and a verdict from what is signed and compare bytes.

    >>> render_json({"b": 1, "a": [1.5]}).decode().splitlines()
    ['{', '  "a": [', '    1.5', '  ],', '  "b": 1', '}']
    """
    return (json.dumps(doc, indent=2, sort_keys=True, allow_nan=False) + "\n").encode("utf-8")


class JsonTooDeepError(json.JSONDecodeError):
    """A JSON document nested deeper than :data:`MAX_JSON_DEPTH`: a ``JSONDecodeError`` (so a
    ``ValueError``) whose ``msg`` says so and whose position is the first bracket too deep."""


# A JSON string, or the rest of the text after an opening quote that is never closed (so a
# text of many unclosed quotes is scanned once, not once per quote).
_JSON_STRING = re.compile(rb'"(?:[^"\\]|\\.)*"?', re.DOTALL)
_JSON_TOKEN = re.compile(rb'"(?:[^"\\]|\\.)*"?|[\[\]{}]', re.DOTALL)
_NOT_BRACKETS = bytes(b for b in range(256) if b not in b"[]{}")


def load_json(data: bytes | str, **options: Any) -> Any:
    """``json.loads(data, **options)`` for text a user or vendor controls, nesting bounded.

    A document nested more than :data:`MAX_JSON_DEPTH` levels is refused before it is parsed
    (Python's parser would raise ``RecursionError``, and every reader that walks the result
    recursively could too). The nesting is counted outside strings, at C speed (a regular
    expression, then numpy over the brackets alone), so checking a large verdict costs little.

    Callers name the file in their message, as they do for any ``JSONDecodeError``.

    >>> load_json(b'{"a": [1, "[[["]}')
    {'a': [1, '[[[']}
    >>> load_json("[" * 201 + "]" * 201)
    Traceback (most recent call last):
    ...
    harness._files.JsonTooDeepError: nested more than 200 levels deep: line 1 column 201 (char 200)

    Raises:
        JsonTooDeepError: nested too deep.
        json.JSONDecodeError: not JSON (``UnicodeDecodeError`` for bytes that are not UTF-8).
    """
    raw = data.encode("utf-8", "surrogatepass") if isinstance(data, str) else data
    brackets = _JSON_STRING.sub(b"", raw).translate(None, _NOT_BRACKETS)
    if brackets.count(b"[") + brackets.count(b"{") > MAX_JSON_DEPTH and _too_deep(brackets):
        raise JsonTooDeepError(
            f"nested more than {MAX_JSON_DEPTH} levels deep",
            raw.decode("utf-8", "replace"),
            _too_deep_at(raw),
        )
    return json.loads(data, **options)


def _too_deep(brackets: bytes) -> bool:
    """Whether a text of brackets alone opens more than ``MAX_JSON_DEPTH`` levels, counted in
    blocks of 1 MiB (a running sum of +1 per opening, -1 per closing bracket)."""
    import numpy as np

    depth = 0
    for start in range(0, len(brackets), 1 << 20):
        codes = np.frombuffer(
            brackets, dtype=np.uint8, count=min(1 << 20, len(brackets) - start), offset=start
        )
        steps = np.where((codes == ord("[")) | (codes == ord("{")), 1, -1).astype(np.int32)
        running = np.cumsum(steps, dtype=np.int32) + depth
        if int(running.max()) > MAX_JSON_DEPTH:
            return True
        depth = int(running[-1])
    return False


def _too_deep_at(raw: bytes) -> int:
    """The offset of the first bracket that opens level ``MAX_JSON_DEPTH + 1`` (only called
    once the document is known to nest that deep)."""
    depth = 0
    for token in _JSON_TOKEN.finditer(raw):
        char = token[0][:1]
        if char in (b"[", b"{"):
            depth += 1
            if depth > MAX_JSON_DEPTH:
                return len(raw[: token.start()].decode("utf-8", "replace"))
        elif char in (b"]", b"}"):
            depth -= 1
    return 0


def canonical_json(value: object) -> bytes:
    """The canonical JSON encoding that digests are taken over.

    Sorted keys, no insignificant whitespace, UTF-8, no NaN or infinity.

    >>> canonical_json({"b": 1, "a": [1.5, "é"]})
    b'{"a":[1.5,"\\xc3\\xa9"],"b":1}'
    """
    text = json.dumps(
        value, sort_keys=True, separators=(",", ":"), ensure_ascii=False, allow_nan=False
    )
    return text.encode("utf-8")


def atomic_write_json(path: str | os.PathLike[str], doc: Mapping[str, Any] | list[Any]) -> None:
    """Write ``doc`` with :func:`render_json` through :func:`atomic_write`, creating its folder."""
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    atomic_write(path, render_json(doc))


def file_sha256(path: str | os.PathLike[str], *, dir_fd: int | None = None) -> str:
    """SHA-256 (hex) of a regular file's bytes: the one digest of a file the harness takes.

    Checkpoints, traces, rule and campaign copies, metrics files and sources are all hashed
    here; digests of canonical JSON or of bytes already in memory are not files.

    ``dir_fd``: ``path`` is a name in that open folder, opened without following a link
    (:func:`open_in`).

    Raises:
        FileNotFoundError: there is no such file.
        NotRegularFileError: it is a FIFO, device or directory (hashing one would hang or
            never end), or with ``dir_fd`` a link.
    """
    return hash_file(hashlib.sha256(), path, dir_fd=dir_fd).hexdigest()


def hash_file(h: _Hasher, path: str | os.PathLike[str], *, dir_fd: int | None = None) -> _Hasher:
    """Feed a regular file's bytes to the hash ``h`` in 1 MiB chunks; returns ``h``.

    For digests over several files (a rosbag folder); :func:`file_sha256` is the one-file case
    (and says what ``dir_fd`` does).

    >>> import tempfile
    >>> with tempfile.NamedTemporaryFile() as f:
    ...     _ = f.write(b"abc"); f.flush()
    ...     hash_file(hashlib.sha256(), f.name).hexdigest()[:12]
    'ba7816bf8f01'
    """
    if dir_fd is not None:
        fd = open_in(dir_fd, os.fspath(path), os.O_RDONLY, path)
    else:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK)
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            os.close(fd)
        _require_regular(path, st, "expected a regular file to hash")
    with os.fdopen(fd, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h
