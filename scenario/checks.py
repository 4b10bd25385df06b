"""Value checkers of the scenario schema: one-line `ConfigError` messages naming the key.

A checker is a callable ``check(key, value) -> value`` that returns the value normalised
(ints stay ints, numbers become floats, lists are copied) or raises
:class:`~rrmpc.wire.errors.ConfigError`. A *spec* maps the keys of a table to
``(checker, default)``; :func:`validate_table` applies it, rejecting unknown keys and
filling in defaults (``REQUIRED`` marks a key without default).
"""

from __future__ import annotations

import copy
from collections.abc import Callable
from typing import Any

from rrmpc.wire.checks import is_finite_number, is_int
from rrmpc.wire.errors import ConfigError

__all__ = [
    "Check",
    "Spec",
    "REQUIRED",
    "is_int",
    "is_finite_number",
    "integer",
    "number",
    "choice",
    "text",
    "vector",
    "table",
    "auto_or",
    "validate_table",
]

#: ``check(key, value) -> normalised value``; raises ConfigError.
Check = Callable[[str, Any], Any]
#: ``{key: (check, default)}`` of one table.
Spec = dict[str, tuple[Check, Any]]

#: The default of a key that must be given.
REQUIRED = object()






def integer(lo: int | None = None, hi: int | None = None) -> Check:
    """An integer in ``[lo, hi]`` (either bound optional)."""

    def check(key: str, v: Any) -> int:
        if not is_int(v):
            raise ConfigError(f"{key}: expected an integer, got {type(v).__name__} {v!r}")
        if lo is not None and v < lo or hi is not None and v > hi:
            raise ConfigError(f"{key}: {v} is out of range [{lo}, {hi if hi is not None else 'inf'}]")
        return v

    return check


def number(lo: float | None = None, hi: float | None = None, *, open_lo: bool = False) -> Check:
    """A finite number in ``[lo, hi]`` (``(lo, hi]`` with ``open_lo``), returned as float."""

    def check(key: str, v: Any) -> float:
        if not is_finite_number(v):
            raise ConfigError(f"{key}: expected a finite number, got {type(v).__name__} {v!r}")
        if lo is not None and (v < lo or (open_lo and v == lo)):
            raise ConfigError(f"{key}: {v} must be {'>' if open_lo else '>='} {lo}")
        if hi is not None and v > hi:
            raise ConfigError(f"{key}: {v} must be <= {hi}")
        return float(v)

    return check


def choice(*options: str) -> Check:
    """One of the strings `options`."""

    def check(key: str, v: Any) -> str:
        if not isinstance(v, str) or v not in options:
            raise ConfigError(f"{key}: expected one of {', '.join(options)}, got {v!r}")
        return v

    return check


def text(key: str, v: Any) -> str:
    """Any string."""
    if not isinstance(v, str):
        raise ConfigError(f"{key}: expected a string, got {type(v).__name__} {v!r}")
    return v


def vector(n: int | None, lo: float | None = None) -> Check:
    """A list of `n` finite numbers (any length when None), each >= `lo` if given."""

    def check(key: str, v: Any) -> list[float]:
        if not isinstance(v, list) or not all(is_finite_number(x) for x in v):
            raise ConfigError(f"{key}: expected a list of finite numbers, got {v!r}")
        if n is not None and len(v) != n:
            raise ConfigError(f"{key}: expected {n} numbers, got {len(v)}")
        if lo is not None and any(x < lo for x in v):
            raise ConfigError(f"{key}: every entry must be >= {lo}")
        return [float(x) for x in v]

    return check


def table(spec: Spec) -> Check:
    """A sub-table validated against `spec` = {key: (check, default)}; defaults filled in."""

    def check(key: str, v: Any) -> dict[str, Any]:
        if not isinstance(v, dict):
            raise ConfigError(f"{key}: expected a table, got {type(v).__name__}")
        return validate_table(key, v, spec)

    return check


def auto_or(check: Check) -> Check:
    """The string "auto" (computed by the design step) or a value accepted by `check`."""

    def inner(key: str, v: Any) -> Any:
        return "auto" if v == "auto" else check(key, v)

    return inner


def validate_table(prefix: str, given: dict[str, Any], spec: Spec) -> dict[str, Any]:
    """The table `given` checked against `spec`, in spec order, with defaults filled in.

    Parameters
    ----------
    prefix : str
        Dotted name of the table for messages ("" for the top level).
    given : dict
        The table as parsed.
    spec : Spec
        ``{key: (check, default)}``; a dict default is itself checked (sub-table defaults).

    Returns
    -------
    dict
        A new table (defaults deep-copied).

    Raises
    ------
    ConfigError
        On the first unknown key, missing required key or invalid value.
    """
    unknown = sorted(set(given) - set(spec))
    if unknown:
        raise ConfigError(f"{prefix or 'top level'}: unknown key '{unknown[0]}' (allowed: {', '.join(sorted(spec))})")
    out: dict[str, Any] = {}
    for key, (check, default) in spec.items():
        name = f"{prefix}.{key}" if prefix else key
        if key in given:
            out[key] = check(name, given[key])
        elif default is REQUIRED:
            raise ConfigError(f"{name}: required key is missing")
        elif isinstance(default, dict):
            out[key] = check(name, copy.deepcopy(default))
        else:
            out[key] = copy.deepcopy(default)
    return out
