"""Read campaign files: YAML with line numbers, ``--set`` overrides, errors that point at the line.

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

__all__ = ["format_key_path", "load_campaign", "parse_campaign"]

_SEGMENT = re.compile(r"([^.\[\]=]+)((?:\[\d+\])*)")


def load_campaign(path: str | Path, overrides: Sequence[str] = ()) -> Campaign:
    """Load and validate a campaign file, applying ``--set key.path=value`` overrides.

    Raises:
        CampaignError: naming the file, the line and the key path of every problem found.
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
    return parse_campaign(text, source=source, overrides=overrides, source_bytes=raw)


def parse_campaign(
    text: str,
    *,
    source: Path,
    overrides: Sequence[str] = (),
    source_bytes: bytes | None = None,
) -> Campaign:
    """Validate campaign YAML ``text`` as if read from ``source`` (paths resolve against it)."""
    data, lines, columns = _compose(text, source)
    set_paths = _apply_overrides(data, overrides, source)
    _check_schema(data, source, lines)
    digest = hashlib.sha256(source_bytes if source_bytes is not None else text.encode()).hexdigest()
    context = {
        "source": source,
        "source_bytes_digest": digest,
        "overrides": tuple(overrides),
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


def _parse_override(text: str, source: Path) -> tuple[KeyPath, Any]:
    key, sep, value = text.partition("=")
    path: list[str | int] = []
    for part in key.strip().split("."):
        m = _SEGMENT.fullmatch(part)
        if not sep or m is None:
            raise CampaignError(
                f"{source}: --set {text!r}: expected key.path=value "
                "(e.g. sampling.rollouts=20 or requirements[0].min_satisfaction=0.9)"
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
        path, value = _parse_override(text, source)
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
                node[part] = value
            elif isinstance(part, str) and node.get(part) is None:
                node[part] = {}  # a new section; validation rejects it if unknown
                node = node[part]
            else:
                node = node[part]
        set_paths[path] = text
    return set_paths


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
