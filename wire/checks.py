"""Number checks of untrusted values (decoded packets, status messages, scenario files): one place.

A bool is an int in Python; none of these accept one.
"""

from __future__ import annotations

import math
from typing import TypeGuard

import numpy as np

__all__ = ["is_int", "is_integer", "is_number", "is_finite_number", "is_finite_real"]


def is_int(v: object) -> TypeGuard[int]:
    """True for a Python int that is not a bool."""
    return isinstance(v, int) and not isinstance(v, bool)


def is_integer(v: object) -> bool:
    """True for a Python or numpy integer that is not a bool."""
    return isinstance(v, int | np.integer) and not isinstance(v, bool | np.bool_)


def is_number(v: object) -> TypeGuard[int | float]:
    """True for a Python int or float that is not a bool (NaN and infinities included)."""
    return isinstance(v, int | float) and not isinstance(v, bool)


def is_finite_number(v: object) -> TypeGuard[int | float]:
    """True for a finite Python int or float that is not a bool."""
    return is_number(v) and math.isfinite(v)


def is_finite_real(v: object) -> bool:
    """True for a finite Python or numpy int or float that is not a bool."""
    return (is_integer(v) or isinstance(v, float | np.floating)) and math.isfinite(float(v))  # type: ignore[arg-type]
