"""Read campaign files: YAML with line numbers, ``--set`` overrides, errors that point at the line.

Overrides come as ``--set key.path=value`` texts (what a person types) or as structured values
(``{("policy", "path"): "/x/a #b.zip"}``, what code sets): a value is set as given, never pasted
into YAML text. The campaign records each structured value as an override text that reads back
as exactly that value (checked), so a verifier re-derives the same campaign.

Supported format versions: ``schema: 1``. Any other version is rejected.
"""

from __future__ import annotations

import hashlib
import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from pydantic import ValidationError

from harness._files import read_regular
from harness._validation import explain, suggest
from harness._yaml import (
    KeyPath,
    Problem,
    YamlLoadError,
    format_key_path,
    load_yaml,
    parse_value,
)
from harness.campaign._model import SCHEMA_VERSION, Campaign
from harness.errors import CampaignError

__all__ = ["format_key_path", "load_campaign", "override_text", "parse_campaign", "parse_override"]

_SEGMENT = re.compile(r"([^.\[\]=]+)((?:\[\d+\])*)")


def load_campaign(
    path: str | Path,
    overrides: Sequence[str] = (),
    *,
    values: Mapping[KeyPath, object] | None = None,
) -> Campaign:
    """Load and validate a campaign file, applying ``--set key.path=value`` overrides, then
    ``values`` (key path -> value: a string, number, boolean, ``None``, list or mapping of them),
    each set as given.

    Raises:
        CampaignError: naming the file, the line and the key path of every problem found; a
            value that an override text cannot record faithfully (a string that is not Unicode
            text, such as a file name of non-UTF-8 bytes; NaN).
    """
    source = Path(path).expanduser().resolve()
    try:
        raw = read_regular(source, what="a campaign file")
    except OSError as err:
        raise CampaignError(f"{source}: cannot read campaign file: {err.strerror or err}") from err
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as err:
        raise CampaignError(
            f"{source}: expected UTF-8 text, found byte {raw[err.start]:#04x} at offset {err.start}"
        ) from err
    return parse_campaign(text, source=source, overrides=overrides, values=values, source_bytes=raw)


def parse_campaign(
    text: str,
    *,
    source: Path,
    overrides: Sequence[str] = (),
    values: Mapping[KeyPath, object] | None = None,
    source_bytes: bytes | None = None,
) -> Campaign:
    """Validate campaign YAML ``text`` as if read from ``source`` (paths resolve against it),
    with ``overrides`` and then ``values`` applied as :func:`load_campaign` does."""
    data, lines, columns = _compose(text, source)
    set_paths = _apply_overrides(data, overrides, source)
    recorded = []
    for path, value in (values or {}).items():
        recorded.append(override_text(path, value, source))
        _set(data, path, value, recorded[-1], source)
        set_paths[path] = recorded[-1]
    _check_schema(data, source, lines)
    digest = hashlib.sha256(source_bytes if source_bytes is not None else text.encode()).hexdigest()
    context = {
        "source": source,
        "source_bytes_digest": digest,
        "overrides": (*overrides, *recorded),
        "locations": {format_key_path(p): line for p, line in lines.items()},
    }
    try:
        return Campaign.model_validate(data, context=context)
    except ValidationError as err:
        problems = [_describe(e, source, lines, columns, set_paths) for e in err.errors()]
        raise CampaignError("\n".join(problems)) from err


# --- YAML with line numbers ---------------------------------------------------------------


def _compose(text: str, source: Path) -> tuple[Any, dict[KeyPath, int], dict[KeyPath, int]]:
    """The data, and the 1-based line and column of every key path's value."""
    try:
        doc = load_yaml(text, source=source)
    except YamlLoadError as err:
        raise CampaignError(_yaml_problem(err, source)) from err
    if doc.is_empty:
        raise CampaignError(f"{source}:1: expected a campaign mapping, found an empty file")
    lines = {path: at.line for path, at in doc.positions.items()}
    columns = {path: at.column for path, at in doc.positions.items()}
    lines[()] = 1  # top-level problems point at the file's first line
    return doc.data, lines, columns


def _yaml_problem(err: YamlLoadError, source: Path) -> str:
    if err.kind is Problem.SYNTAX:
        return str(err)  # file:line:column: invalid YAML: ...
    if err.kind is Problem.DUPLICATE_KEY:
        return (
            f"{source}:{err.line}: {format_key_path(err.path)}: duplicate key "
            f"(first given on line {err.first_line})"
        )
    return f"{source}:{err.line}: {format_key_path(err.path)}: {err.problem}"


# --- overrides ----------------------------------------------------------------------------


def parse_override(text: str, source: Path) -> tuple[KeyPath, Any]:
    """The key path and value of one ``--set key.path=value`` (``source`` prefixes errors).

    Raises:
        CampaignError: no ``=``, a key path that is not one, or a value that is not YAML.
    """
    key, sep, value = text.partition("=")
    path: list[str | int] = []
    for part in key.strip().split("."):
        m = _SEGMENT.fullmatch(part)
        if not sep or m is None:
            raise CampaignError(
                f"{source}: --set {text!r}: expected key.path=value "
                "(e.g. sampling.rollouts=20 or requirements[0].threshold=0.9)"
            )
        path.append(m.group(1))
        path.extend(int(i) for i in re.findall(r"\[(\d+)\]", m.group(2)))
    try:
        parsed = parse_value(value)
    except YamlLoadError as err:
        raise CampaignError(f"{source}: --set {text!r}: the value is not valid YAML") from err
    return tuple(path), parsed


def _apply_overrides(data: Any, overrides: Sequence[str], source: Path) -> dict[KeyPath, str]:
    set_paths: dict[KeyPath, str] = {}
    for text in overrides:
        path, value = parse_override(text, source)
        _set(data, path, value, text, source)
        set_paths[path] = text
    return set_paths


def _set(data: Any, path: KeyPath, value: Any, text: str, source: Path) -> None:
    """Set ``value`` at ``path`` in ``data`` (``text`` names the override in errors)."""
    node = data
    for depth, part in enumerate(path):
        here = format_key_path(path[:depth]) if depth else "the top level"
        last = depth == len(path) - 1
        if isinstance(part, int):
            if not isinstance(node, list):
                raise CampaignError(
                    f"{source}: --set {text!r}: expected a list at {here} to index [{part}], "
                    f"found {type(node).__name__}"
                )
            if part >= len(node):
                raise CampaignError(
                    f"{source}: --set {text!r}: index [{part}] out of range; {here} has "
                    f"{len(node)} entries"
                )
        elif not isinstance(node, dict):
            raise CampaignError(
                f"{source}: --set {text!r}: expected a mapping at {here} to set {part!r}, "
                f"found {type(node).__name__}"
            )
        if last:
            # a threshold override replaces the threshold however the file spells it
            spellings = ("threshold", "min_satisfaction")
            if path[0] == "requirements" and part in spellings and isinstance(node, dict):
                for other in spellings:
                    node.pop(other, None)
            node[part] = value
        elif isinstance(part, str) and node.get(part) is None:
            node[part] = {}  # a new section; validation rejects it if unknown
            node = node[part]
        else:
            node = node[part]


def override_text(path: KeyPath, value: object, source: Path = Path("<values>")) -> str:
    """The ``--set`` text that sets ``value`` at ``path``: strings double-quoted with every
    character but printable ASCII escaped, so no ``#``, ``:``, quote, newline or line separator
    in a value can change what the text reads as. The text is read back and must give exactly
    ``(path, value)``.

    >>> print(override_text(("policy", "path"), "/c/x.zip #.zip"))
    policy.path="/c/x.zip #.zip"
    >>> print(override_text(("sampling", "rollouts"), 20))
    sampling.rollouts=20

    Raises:
        CampaignError: no override text gives ``value`` back (a string holding surrogates, as
            a file name of non-UTF-8 bytes does; NaN; a type YAML has no literal for).
    """
    text = f"{format_key_path(path)}={_literal(value, path, source)}"
    if parse_override(text, source) != (path, value):
        raise CampaignError(
            f"{source}: {format_key_path(path)}: the value {value!r} cannot be recorded as an "
            "override that reads back as itself"
        )
    return text


def _literal(value: object, path: KeyPath, source: Path) -> str:
    """``value`` as a YAML flow literal (see :func:`override_text`)."""
    if value is None or isinstance(value, bool):
        return {None: "null", True: "true", False: "false"}[value]
    if isinstance(value, int | float):
        return repr(value)
    if isinstance(value, str):
        if any(0xD800 <= ord(c) <= 0xDFFF for c in value):
            raise CampaignError(
                f"{source}: {format_key_path(path)}: the value {value!r} is not Unicode text "
                "(a file name that is not UTF-8?); it cannot be recorded"
            )
        return '"' + "".join(_escaped(c) for c in value) + '"'
    if isinstance(value, list):
        return "[" + ", ".join(_literal(v, path, source) for v in value) + "]"
    if isinstance(value, Mapping) and all(isinstance(k, str) for k in value):
        items = (
            f"{_literal(k, path, source)}: {_literal(v, path, source)}" for k, v in value.items()
        )
        return "{" + ", ".join(items) + "}"
    raise CampaignError(
        f"{source}: {format_key_path(path)}: expected a string, number, boolean, null, list or "
        f"mapping with string keys, found {type(value).__name__}"
    )


_SHORT_ESCAPES = {'"': '\\"', "\\": "\\\\", "\n": "\\n", "\t": "\\t", "\r": "\\r"}


def _escaped(char: str) -> str:
    """One character inside a YAML double-quoted scalar: printable ASCII as itself, the rest as
    an escape (``\\"``, ``\\n``, ``\\xXX``, ``\\uXXXX``, ``\\UXXXXXXXX``)."""
    code = ord(char)
    if char in _SHORT_ESCAPES:
        return _SHORT_ESCAPES[char]
    if 0x20 <= code < 0x7F:
        return char
    if code < 0x100:
        return f"\\x{code:02x}"
    return f"\\u{code:04x}" if code < 0x10000 else f"\\U{code:08x}"


# --- validation errors --------------------------------------------------------------------


def _check_schema(data: Any, source: Path, lines: Mapping[KeyPath, int]) -> None:
    if not isinstance(data, dict):
        raise CampaignError(
            f"{source}:1: expected a mapping of campaign keys at the top level, "
            f"found {type(data).__name__}"
        )
    if "schema" not in data:
        close = suggest("schema", [k for k in data if isinstance(k, str)])
        hint = f"; did you mean to write 'schema' instead of {close!r}?" if close else ""
        raise CampaignError(
            f"{source}:1: schema: expected `schema: {SCHEMA_VERSION}` (the campaign format "
            f"version), found no schema key{hint}"
        )
    version = data["schema"]
    if type(version) is not int or version != SCHEMA_VERSION:
        raise CampaignError(
            f"{source}:{lines.get(('schema',), 1)}: schema: unsupported campaign schema "
            f"{version!r}; this rover-harness reads schema {SCHEMA_VERSION}"
        )


def _where(path: KeyPath, lines: Mapping[KeyPath, int], columns: Mapping[KeyPath, int]) -> str:
    """``line:column`` of ``path`` itself, else the line of its nearest ancestor."""
    if path in lines and path in columns:
        return f"{lines[path]}:{columns[path]}"
    while path not in lines:  # the top level () always has a line
        path = path[:-1]
    return str(lines[path])


def _describe(
    error: Mapping[str, Any],
    source: Path,
    lines: Mapping[KeyPath, int],
    columns: Mapping[KeyPath, int],
    set_paths: Mapping[KeyPath, str],
) -> str:
    path, message, _ = explain(error, Campaign)
    where = str(source)
    # the override that set this key, a key above it or a key below it
    via = next((t for p, t in set_paths.items() if p[: len(path)] == path[: len(p)]), None)
    if via is None or path in lines:
        where += f":{_where(path, lines, columns)}"
    suffix = f" (after --set {via})" if via else ""
    return f"{where}: {format_key_path(path)}: {message}{suffix}"
