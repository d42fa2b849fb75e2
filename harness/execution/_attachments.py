"""Files a backend attaches to a rollout's trace (a real robot's rosbag2), archived beside it.

A backend attaches files by ending an episode with ``info["trace_meta"][kind]`` set to a
mapping ``{file name: bytes}`` instead of a scalar (``kind`` names the attachment: ``bag``).
The rollout runner, where the rollout ran (a Ray worker on another node too), digests the
files, carries their bytes to the driver inside the :class:`RolloutResult`, and puts in the
trace's meta, in place of the bytes::

    attachments    "bag"                          the kinds attached, comma-separated, sorted
    bag            "traces/rollout-00007.bag"     the folder in the run directory (POSIX)
    bag_sha256     "<64 hex>"                     the folder's digest (below)
    bag_files      '{"metadata.yaml": "<sha256>", ...}'   each file's sha256 (JSON)

so the trace, whose file's sha256 the verdict signs, vouches for every byte of the folder. The
driver writes the files into that folder (each atomically, through the run folder) before the
trace and its journal line; ``manifest.json`` lists the folder under the trace's entry.

The digest of a folder is the sha256 of the lines ``<sha256 of the file>  <name>\\n``, one per
file sorted by name: exactly what ``sha256sum`` prints, so
``(cd traces/rollout-00007.bag && LC_ALL=C sha256sum -- * | sha256sum)`` recomputes it. Folders
are flat: names are plain file names (``[A-Za-z0-9][A-Za-z0-9._-]*``), never paths.
"""

from __future__ import annotations

import hashlib
import json
import re
import stat
from collections.abc import Mapping
from typing import Annotated, Any

from pydantic import AfterValidator, BaseModel, ConfigDict, ValidationError, model_validator

from harness import _runfolder as runfolder
from harness._files import is_temporary, load_json
from harness._runfolder import RunFolder
from harness._validation import summary
from harness.errors import AttachmentError

__all__ = [
    "Attachment",
    "Kind",
    "attachment_path",
    "attachments_of",
    "folder_digest",
    "parse_attachment",
    "problems",
    "split_meta",
    "write_attachment",
]

_KIND = re.compile(r"[a-z][a-z0-9_]{0,31}")
_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]{0,127}")
#: Kinds that would collide with the harness's own meta keys or the trace file's suffix.
_RESERVED = frozenset(
    {"attachments", "parquet", "index", "seed", "backend", "outcome", "steps", "params"}
)


def folder_digest(files: Mapping[str, str]) -> str:
    """Digest of a folder from its files' sha256 (see the module docstring).

    >>> folder_digest({"b": "0" * 64, "a": "1" * 64}) == hashlib.sha256(
    ...     ("1" * 64 + "  a\\n" + "0" * 64 + "  b\\n").encode()).hexdigest()
    True
    """
    lines = "".join(f"{files[name]}  {name}\n" for name in sorted(files))
    return hashlib.sha256(lines.encode("utf-8")).hexdigest()


def attachment_path(trace_id: str, kind: str) -> str:
    """The folder of a trace's attachment, relative to the run directory.

    >>> attachment_path("rollout-00007", "bag")
    'traces/rollout-00007.bag'
    """
    return f"{runfolder.TRACES}/{trace_id}.{kind}"


def _check_kind(kind: object) -> str:
    if not isinstance(kind, str) or not _KIND.fullmatch(kind) or kind in _RESERVED:
        raise AttachmentError(
            f"attachment kind {kind!r}: expected a lower-case name ([a-z][a-z0-9_]*, at most 32 "
            f"characters) other than {sorted(_RESERVED)}"
        )
    return kind


def _check_name(name: object) -> str:
    if not isinstance(name, str) or not _NAME.fullmatch(name) or is_temporary(name):
        raise AttachmentError(
            f"file name {name!r}: expected a plain file name ([A-Za-z0-9][A-Za-z0-9._-]*), "
            "not a path"
        )
    return name


class Attachment(BaseModel):
    """One archived folder of a trace (its kind is its key in the trace's listing): where it is
    and what each file must hash to; ``sha256`` is :func:`folder_digest` of ``files``."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    path: str  # relative to the run directory, POSIX separators
    sha256: str
    files: dict[Annotated[str, AfterValidator(_check_name)], str]  # name -> sha256, by name

    @model_validator(mode="after")
    def _digest_of_the_files(self) -> Attachment:
        if folder_digest(self.files) != self.sha256:
            raise ValueError(
                f"sha256 {self.sha256} is not the digest of the files it lists "
                f"({folder_digest(self.files)})"
            )
        return self

    @classmethod
    def of(cls, path: str, files: Mapping[str, str]) -> Attachment:
        return cls(path=path, sha256=folder_digest(files), files=dict(sorted(files.items())))


#: The attachments of one trace, by kind.
Kind = Annotated[str, AfterValidator(_check_kind)]


def _meta(kind: str, att: Attachment) -> dict[str, str]:
    """The trace meta entries that vouch for a folder."""
    return {
        kind: att.path,
        f"{kind}_sha256": att.sha256,
        f"{kind}_files": json.dumps(att.files, sort_keys=True),
    }


def parse_attachment(kind: str, doc: Any, where: str) -> Attachment:
    """A manifest's, journal's or trace meta's entry of one attachment.

    Raises:
        AttachmentError: the kind, a file name or the digest is not acceptable.
    """
    _check_kind(kind)
    try:
        return Attachment.model_validate(doc)
    except ValidationError as err:
        raise AttachmentError(f"{where}: attachment {kind!r}: {summary(err, Attachment)}") from err


def split_meta(
    trace_id: str, meta: Mapping[str, Any]
) -> tuple[dict[str, Any], dict[str, dict[str, bytes]]]:
    """A backend's trace meta -> (its scalar entries with the attachments' entries, the files).

    Entries that are neither scalars nor mappings of bytes are dropped, as before attachments.

    Raises:
        AttachmentError: an attachment's kind or a file name is not acceptable.
    """
    scalars: dict[str, Any] = {}
    files: dict[str, dict[str, bytes]] = {}
    for key, value in meta.items():
        if value is None or isinstance(value, str | int | float | bool):
            scalars[str(key)] = value
        elif (
            isinstance(value, Mapping)
            and value
            and all(isinstance(v, bytes) for v in value.values())
        ):
            kind = _check_kind(key)
            try:
                files[kind] = {_check_name(n): bytes(b) for n, b in value.items()}
            except AttachmentError as err:
                raise AttachmentError(f"attachment {kind!r}: {err}") from err
    for kind, content in sorted(files.items()):
        digests = {n: hashlib.sha256(b).hexdigest() for n, b in content.items()}
        scalars.update(_meta(kind, Attachment.of(attachment_path(trace_id, kind), digests)))
    if files:
        scalars["attachments"] = ",".join(sorted(files))
    return scalars, files


def attachments_of(meta: Mapping[str, Any], where: str) -> dict[str, Attachment]:
    """The attachments a trace's meta vouches for, by kind (none without ``attachments``).

    Raises:
        AttachmentError: the meta names an attachment its other entries do not describe.
    """
    kinds = meta.get("attachments")
    if kinds is None:
        return {}
    out = {}
    for kind in str(kinds).split(","):
        try:
            files = load_json(str(meta[f"{kind}_files"]))
            doc = {"path": meta[kind], "sha256": meta[f"{kind}_sha256"], "files": files}
        except (KeyError, json.JSONDecodeError) as err:
            raise AttachmentError(f"{where}: meta of attachment {kind!r}: {err}") from err
        out[kind] = parse_attachment(kind, doc, where)
    return out


def write_attachment(run: RunFolder, att: Attachment, content: Mapping[str, bytes]) -> None:
    """Write an attachment's folder in the run folder: each file atomically, after checking its
    bytes.

    A folder left by an earlier attempt is removed first: only a journal line vouches for a
    folder, and this one has none yet.

    Raises:
        AttachmentError: the bytes are not the ones the trace's meta vouches for.
        OSError: the folder cannot be written.
    """
    want = att.files
    if set(content) != set(want):
        raise AttachmentError(
            f"{att.path}: files {sorted(content)} are not the {sorted(want)} the trace lists"
        )
    for name, data in content.items():
        if hashlib.sha256(data).hexdigest() != want[name]:
            raise AttachmentError(f"{att.path}/{name}: bytes changed on the way to the driver")
    run.remove(att.path)
    run.mkdir(att.path)
    for name, data in sorted(content.items()):
        run.write(f"{att.path}/{name}", data)


def problems(run: RunFolder, kind: str, att: Attachment) -> list[str]:
    """Every way the folder in the run folder differs from ``att`` (empty: it is intact)."""
    folder = run.path / att.path
    try:
        st = run.stat(att.path)
        if st is None or not stat.S_ISDIR(st.st_mode):
            return [f"{folder}: attachment folder {kind!r} is missing"]
        reasons = []
        for name, sha in att.files.items():
            path = f"{att.path}/{name}"
            if not run.is_file(path):
                reasons.append(f"{folder / name}: attached file is missing")
                continue
            found = run.sha256(path)
            if found != sha:
                reasons.append(
                    f"{folder / name}: attached file changed: sha256 {found}, manifest lists {sha}"
                )
        extra = [name for name in run.listdir(att.path) if name not in att.files]
    except OSError as err:  # a link or device on the way: refused, never followed
        return [f"{err.filename or folder}: {err.strerror or err}"]
    if extra:
        reasons.append(f"{folder}: files not listed in the manifest: {', '.join(extra)}")
    return reasons
