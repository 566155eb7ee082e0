"""Configuration objects that check themselves: each field's default and bounds written once,
side by side (:func:`bounded`), and every value checked when the object is built
(:func:`check_fields`, from ``__post_init__``), so that a config from a file, from code or from a
command-line override is held to the same rules. A bad value is a ``ConfigError`` naming
``SECTION.FIELD`` (``procedure.window_s: must be > 0, got -1``).

The type a field takes is its default's: a float (any finite number, stored as a float), an int
(an integer, not a bool), a bool, a string, a tuple of 3 numbers, or None (then a tuple of 3
numbers or None).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import Field, field, fields
from typing import Any

from cableref.base.errors import ConfigError

_RANGE = "range"


def bounded(
    default: float,
    lo: float = 0.0,
    hi: float = math.inf,
    *,
    lo_closed: bool = False,
    hi_open: bool = False,
) -> Any:
    """A dataclass field with ``default`` and its bounds: above ``lo`` (or at it, with
    ``lo_closed``) and up to ``hi`` (below it, with ``hi_open``)."""
    return field(default=default, metadata={_RANGE: (lo, hi, lo_closed, hi_open)})


def check_fields(obj: Any, section: str) -> None:
    """Check (and convert) every field of the frozen dataclass ``obj``; call it from
    ``__post_init__``."""
    for f in fields(obj):
        object.__setattr__(obj, f.name, check_field(f, getattr(obj, f.name), f"{section}.{f.name}"))


def checked(cls: type, name: str, value: object, key: str) -> Any:
    """``value`` checked as field ``name`` of the dataclass ``cls``, or a ``ConfigError`` naming
    ``key`` (a command-line option that sets the field names itself: ``--window-s``)."""
    return check_field({f.name: f for f in fields(cls)}[name], value, key)


def from_table(cls: type, section: str, table: object) -> Any:
    """``cls`` built from the table ``[section]`` of a file (None: every default); an unknown key
    is a ``ConfigError`` naming it, a bad value one naming its field (by ``cls`` itself)."""
    if table is None:
        return cls()
    if not isinstance(table, Mapping):
        raise ConfigError(f"{section}: must be a table")
    known = {f.name for f in fields(cls)}
    for k in table:
        if k not in known:
            raise ConfigError(f"{section}.{k}: unknown key (allowed: {', '.join(sorted(known))})")
    return cls(**table)


def check_field(f: Field[Any], v: Any, key: str) -> Any:
    default = f.default
    if isinstance(default, bool):
        if not isinstance(v, bool):
            raise ConfigError(f"{key}: must be true or false, got {v!r}")
        return v
    if isinstance(default, str):
        if not isinstance(v, str):
            raise ConfigError(f"{key}: must be a string, got {v!r}")
        return v
    if default is None and v is None:
        return None
    if isinstance(default, tuple) or default is None:
        if isinstance(v, str | bytes) or not hasattr(v, "__len__") or len(v) != 3:
            raise ConfigError(f"{key}: must be a list of 3 numbers, got {v!r}")
        return tuple(number(f"{key}[{i}]", x) for i, x in enumerate(v))
    if isinstance(default, int):
        if isinstance(v, bool) or not isinstance(v, int):
            raise ConfigError(f"{key}: must be an integer, got {v!r}")
    else:
        v = number(key, v)
    bounds = f.metadata.get(_RANGE)
    if bounds is None:
        return v
    lo, hi, lo_closed, hi_open = bounds
    if (v < lo) if lo_closed else (v <= lo):
        raise ConfigError(f"{key}: must be {'>=' if lo_closed else '>'} {lo:g}, got {v:g}")
    if (v >= hi) if hi_open else (v > hi):
        interval = f"{'[' if lo_closed else '('}{lo:g}, {hi:g}{')' if hi_open else ']'}"
        raise ConfigError(f"{key}: must be in {interval}, got {v:g}")
    return v


def number(key: str, v: Any) -> float:
    """``v`` as a finite float, or a ``ConfigError`` naming ``key``."""
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        raise ConfigError(f"{key}: must be a finite number, got {v!r}")
    return float(v)


__all__ = ["bounded", "check_field", "check_fields", "checked", "from_table", "number"]
