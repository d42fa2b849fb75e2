"""Signals derived from a retro game's RAM variables, declared in the scenario parameters.

A campaign (whose parameters are flat values) lists each derived signal as one line
``name: op(args) unit``::

    signals:
      - "speed: value(kart_speed, scale=0.1) kph"                 # scale * v + offset
      - "yaw_rate: rate(direction, wrap=256, scale=0.0245) rad/s"  # difference over a step, /s
      - "off_track: not_in(surface, 64) 1"                         # 0/1 from category codes
      - "accel: button(B) 1"                                       # 1 while B is held

Python callers may pass the same as a mapping ``{name: {"from": var, "scale": ..., "unit":
...}}`` (keys ``from``, ``button``, ``scale``, ``offset``, ``rate``, ``wrap``, ``in``,
``not_in``, ``unit``).

``wrap`` makes a difference of a wrapping counter (a heading byte) the shortest way round;
``in`` / ``not_in`` turn a categorical code into a 0/1 indicator (their robustness is then a
clean +-0.5 margin instead of a distance between category codes).
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

from harness.errors import BackendConfigError

__all__ = ["SignalSpec", "parse_signals"]

_KEYS = frozenset({"from", "button", "scale", "offset", "rate", "wrap", "in", "not_in", "unit"})


@dataclass(frozen=True)
class SignalSpec:
    """One derived signal (see the module docstring for the fields)."""

    name: str
    unit: str
    source: str | None = None
    button: str | None = None
    scale: float = 1.0
    offset: float = 0.0
    rate: bool = False
    wrap: float | None = None
    members: frozenset[float] | None = None
    negate: bool = False

    def value(
        self,
        now: Mapping[str, float],
        before: Mapping[str, float] | None,
        pressed: frozenset[str],
        dt: float,
    ) -> float:
        """The signal's sample, from this step's and the previous step's variables."""
        if self.button is not None:
            return float(self.button in pressed)
        assert self.source is not None
        v = float(now[self.source])
        if self.members is not None:
            inside = v in self.members
            return float(inside != self.negate)
        if self.rate:
            if before is None:
                return 0.0
            d = v - float(before[self.source])
            if self.wrap is not None:
                d = (d + self.wrap / 2) % self.wrap - self.wrap / 2
            return self.scale * d / dt
        return self.scale * v + self.offset


def _number(where: str, key: str, raw: object) -> float:
    if isinstance(raw, bool) or not isinstance(raw, int | float) or not math.isfinite(raw):
        raise BackendConfigError(f"{where}: {key!r} must be a finite number, found {raw!r}")
    return float(raw)


def _one(name: str, raw: object, variables: Sequence[str], buttons: Sequence[str]) -> SignalSpec:
    where = f"signal {name!r}"
    if not isinstance(raw, Mapping):
        raise BackendConfigError(f"{where}: expected a mapping, found {raw!r}")
    unknown = sorted(str(k) for k in raw if k not in _KEYS)
    if unknown:
        raise BackendConfigError(f"{where}: unknown key(s) {unknown}; accepted: {sorted(_KEYS)}")
    unit = raw.get("unit")
    if not isinstance(unit, str) or not unit:
        raise BackendConfigError(f"{where}: 'unit' must be a non-empty string, found {unit!r}")
    source, button = raw.get("from"), raw.get("button")
    if (source is None) == (button is None):
        raise BackendConfigError(f"{where}: expected exactly one of 'from' or 'button'")
    if button is not None:
        if button not in buttons:
            raise BackendConfigError(
                f"{where}: unknown button {button!r}; expected one of {list(buttons)}"
            )
        if len(raw) > 2:
            raise BackendConfigError(f"{where}: a button signal takes only 'button' and 'unit'")
        return SignalSpec(name, unit, button=str(button))
    if source not in variables:
        raise BackendConfigError(
            f"{where}: 'from' names {source!r}, not a variable of the game; expected one of "
            f"{sorted(variables)}"
        )
    members: frozenset[float] | None = None
    negate = False
    if "in" in raw or "not_in" in raw:
        if "in" in raw and "not_in" in raw:
            raise BackendConfigError(f"{where}: give 'in' or 'not_in', not both")
        key = "in" if "in" in raw else "not_in"
        codes = raw[key]
        if not isinstance(codes, list | tuple) or not codes:
            raise BackendConfigError(f"{where}: {key!r} must be a non-empty list of codes")
        members = frozenset(_number(where, key, c) for c in codes)
        negate = key == "not_in"
        if {"scale", "offset", "rate", "wrap"} & set(raw):
            raise BackendConfigError(f"{where}: an indicator takes no scale, offset, rate or wrap")
    rate = raw.get("rate", False)
    if not isinstance(rate, bool):
        raise BackendConfigError(f"{where}: 'rate' must be true or false, found {rate!r}")
    wrap = None if raw.get("wrap") is None else _number(where, "wrap", raw["wrap"])
    if wrap is not None and (wrap <= 0 or not rate):
        raise BackendConfigError(f"{where}: 'wrap' must be > 0 and needs 'rate: true'")
    return SignalSpec(
        name,
        unit,
        source=str(source),
        scale=_number(where, "scale", raw.get("scale", 1.0)),
        offset=_number(where, "offset", raw.get("offset", 0.0)),
        rate=rate,
        wrap=wrap,
        members=members,
        negate=negate,
    )


_LINE = re.compile(r"^\s*(\w+)\s*:\s*(\w+)\s*\((.*)\)\s*(\S+)\s*$")
_OPS = ("value", "rate", "in", "not_in", "button")


def _from_text(text: str) -> tuple[str, dict[str, object]]:
    """``"name: op(args) unit"`` -> (name, mapping form).

    >>> _from_text("yaw_rate: rate(direction, wrap=256, scale=0.5) rad/s")
    ('yaw_rate', {'unit': 'rad/s', 'from': 'direction', 'wrap': 256.0, 'scale': 0.5, 'rate': True})
    """
    m = _LINE.match(text)
    if m is None or m.group(2) not in _OPS:
        raise BackendConfigError(
            f"signal {text!r}: expected 'name: op(args) unit' with op one of {list(_OPS)}, "
            "e.g. 'speed: value(kart_speed, scale=0.1) kph'"
        )
    name, op, args, unit = m.groups()
    parts = [a.strip() for a in args.split(",") if a.strip()]
    if not parts:
        raise BackendConfigError(f"signal {text!r}: {op}() needs a variable or button first")
    spec: dict[str, object] = {"unit": unit}
    if op == "button":
        spec["button"] = parts[0]
        if len(parts) > 1:
            raise BackendConfigError(f"signal {text!r}: button() takes one button")
        return name, spec
    spec["from"] = parts[0]
    codes: list[float] = []
    for part in parts[1:]:
        key, eq, raw = part.partition("=")
        try:
            number = float(raw if eq else key)
        except ValueError as err:
            raise BackendConfigError(f"signal {text!r}: {part!r} is not a number") from err
        if eq:
            spec[key.strip()] = number
        else:
            codes.append(number)
    if op in ("in", "not_in"):
        spec[op] = codes
    elif codes:
        raise BackendConfigError(
            f"signal {text!r}: {op}() takes keyword arguments after the variable"
        )
    if op == "rate":
        spec["rate"] = True
    return name, spec


def parse_signals(
    raw: object, variables: Sequence[str], buttons: Sequence[str]
) -> tuple[SignalSpec, ...]:
    """Validate the ``signals`` parameter against the game's variables and buttons.

    >>> [s.name for s in parse_signals({"lost": {"from": "lives", "rate": True, "unit": "1/s"}},
    ...                                ["lives"], ["B"])]
    ['lost']
    """
    if raw is None:
        return ()
    if isinstance(raw, str):
        raw = [raw]
    if isinstance(raw, list | tuple):
        pairs = [_from_text(s) if isinstance(s, str) else ("?", s) for s in raw]
        if any(name == "?" for name, _ in pairs):
            raise BackendConfigError(f"parameter 'signals': expected lines of text, found {raw!r}")
        names = [name for name, _ in pairs]
        if len(set(names)) != len(names):
            raise BackendConfigError(f"parameter 'signals': a signal is declared twice: {names}")
        raw = dict(pairs)
    if not isinstance(raw, Mapping):
        raise BackendConfigError(f"parameter 'signals' must be a list of lines, found {raw!r}")
    out = []
    for name, spec in raw.items():
        if not isinstance(name, str) or not name.isidentifier():
            raise BackendConfigError(f"signal name {name!r} must be an identifier")
        if name in variables:
            raise BackendConfigError(
                f"signal {name!r} has the name of a game variable; pick another name"
            )
        out.append(_one(name, spec, variables, buttons))
    return tuple(out)
