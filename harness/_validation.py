"""pydantic validation errors in our words: the one translator behind rule and campaign files.

Each file format validates its YAML with pydantic models at the edge; a pydantic error names a
location in the *model* (with union tags in it) and speaks pydantic's phrases. :func:`explain`
turns one error into the user's key path and a message that says what was expected and what was
found, with the allowed keys and a close match for a misspelt key or value. Where the message
goes (file:line:column, how many problems are reported) stays with each format's loader;
:func:`summary` joins them for the JSON formats (statements, metrics, run records).

>>> from pydantic import BaseModel, ConfigDict, ValidationError
>>> class M(BaseModel):
...     model_config = ConfigDict(extra="forbid")
...     rollouts: int
>>> try:
...     M.model_validate({"rolouts": 3})
... except ValidationError as err:
...     for e in err.errors():
...         print(explain(e, M).message)
required key is missing
unknown key 'rolouts'; expected one of rollouts; did you mean 'rollouts'?
"""

from __future__ import annotations

import difflib
import re
import types
import typing
from collections.abc import Mapping, Sequence
from typing import Any, NamedTuple

from pydantic import BaseModel, Tag, ValidationError

from harness._yaml import KeyPath, format_key_path

__all__ = ["Explanation", "explain", "suggest", "summary"]

#: pydantic's wording -> ours ("expected ..., found ...").
_PHRASES = (
    ("Input should be", "expected"),
    ("String should match", "expected a string matching"),
    ("String should have", "expected a string with"),
    ("List should have", "expected a list with"),
    ("Tuple should have", "expected a list with"),  # YAML has lists; the models hold tuples
    ("a valid tuple", "a valid list"),
)


class Explanation(NamedTuple):
    """One validation problem: where (the user's key path), what, and a close match if any."""

    path: KeyPath
    message: str
    suggestion: str | None


def suggest(word: str, options: Sequence[str]) -> str | None:
    """The option closest to ``word``, if one is close enough."""
    close = difflib.get_close_matches(word, list(options), n=1)
    return close[0] if close else None


def _found(value: object, limit: int = 200) -> str:
    """``repr(value)``, cut to ``limit`` characters: pydantic hands a whole document that is
    not JSON as the input, and a message must not repeat megabytes of it.

    >>> _found("x" * 500)[-24:]
    'xxxx... (502 characters)'
    """
    text = repr(value)
    return text if len(text) <= limit else f"{text[:limit]}... ({len(text)} characters)"


def _hint(close: str | None) -> str:
    return f"; did you mean {close!r}?" if close else ""


def explain(error: Mapping[str, Any], root: type[BaseModel]) -> Explanation:
    """Translate one pydantic error (``ValidationError.errors()`` item) against model ``root``."""
    loc: KeyPath = tuple(error["loc"])
    kind = error["type"]
    ctx = error.get("ctx") or {}
    path, model = _walk(root, loc[:-1] if kind == "extra_forbidden" else loc)
    close: str | None = None
    if kind == "extra_forbidden":
        key = str(loc[-1])
        path = (*path, key)
        allowed = sorted(_aliases(model)) if model else []
        close = suggest(key, allowed)
        message = f"unknown key {key!r}; expected one of {', '.join(allowed)}" + _hint(close)
    elif kind == "missing":
        message = "required key is missing"
    elif "key" in ctx:  # a model's own check, naming the key (or key path) below its location
        key = ctx["key"]
        path = (*path, *(key if isinstance(key, list | tuple) else (key,)))
        message = str(error["msg"])
    elif kind == "value_error":
        message = str(error["msg"]).removeprefix("Value error, ")
    else:
        expected = str(error["msg"])
        for should, say in _PHRASES:
            expected = expected.replace(should, say, 1)
        expected = re.sub(
            r"a valid dictionary( or (object to extract fields from|instance of \w+))?",
            "a mapping",
            expected,
        )
        expected = re.sub(r" after validation, not \d+$", "", expected)
        message = f"{expected}, found {_found(error.get('input'))}"
        if kind in ("literal_error", "enum"):
            options = re.findall(r"'([^']*)'", str(ctx.get("expected", "")))
            if kind == "enum":  # the values as the file writes them
                message = (
                    f"expected one of {', '.join(options)}, found {_found(error.get('input'))}"
                )
            close = suggest(str(error.get("input")), options)
            message += _hint(close)
    return Explanation(path, message, close)


# --- walking the model types along an error location --------------------------------------


def _unwrap(tp: Any) -> Any:
    while True:
        origin = typing.get_origin(tp)
        if origin is typing.Annotated:
            tp = typing.get_args(tp)[0]
        elif origin in (typing.Union, types.UnionType):
            members = [a for a in typing.get_args(tp) if a is not type(None)]
            if len(members) != 1:
                return tp
            tp = members[0]
        else:
            return tp


def _is_model(tp: Any) -> bool:
    return isinstance(tp, type) and issubclass(tp, BaseModel)


def _aliases(model: type[BaseModel]) -> dict[str, Any]:
    return {(f.alias or name): f.annotation for name, f in model.model_fields.items()}


def _union_member(tp: Any, tag: object) -> Any:
    """The member of a tagged union (``Annotated[Model, Tag(tag)]``) that ``tag`` names."""
    for member in typing.get_args(tp):
        if any(isinstance(m, Tag) and m.tag == tag for m in getattr(member, "__metadata__", ())):
            return member
    return None


def _walk(root: type[BaseModel], loc: KeyPath) -> tuple[KeyPath, type[BaseModel] | None]:
    """Map a pydantic error location to the user's key path and the model found there."""
    tp: Any = root
    path: list[str | int] = []
    for part in loc:
        if part == "[key]":  # pydantic's marker of an error in a mapping's key, not a key itself
            continue
        tp = _unwrap(tp)
        origin = typing.get_origin(tp)
        if _is_model(tp):
            tp = _aliases(tp).get(str(part))
        elif origin in (typing.Union, types.UnionType):
            member = _union_member(tp, part)
            if member is not None:  # pydantic puts the discriminator tag in the location
                tp = member
                continue
            tp = None
        elif origin in (list, tuple):  # tuple[X, ...]: a campaign's or rule file's list
            tp = typing.get_args(tp)[0]
        elif origin is dict:
            tp = typing.get_args(tp)[1]
        else:
            tp = None
        path.append(part)
    tp = _unwrap(tp)
    return tuple(path), (tp if _is_model(tp) else None)


def summary(err: ValidationError, root: type[BaseModel], limit: int = 5) -> str:
    """The first ``limit`` problems of ``err`` as ``key.path: message``, joined (JSON formats,
    whose messages name key paths, not lines).

    >>> class M(BaseModel):
    ...     rollouts: int
    >>> try:
    ...     M.model_validate({"rollouts": "many"})
    ... except ValidationError as err:
    ...     print(summary(err, M))
    rollouts: expected a valid integer, unable to parse string as an integer, found 'many'
    """
    problems = [explain(e, root) for e in err.errors()[:limit]]
    more = f" (and {err.error_count() - limit} more)" if err.error_count() > limit else ""
    return "; ".join(f"{format_key_path(p.path)}: {p.message}" for p in problems) + more
