"""Operations valid for numpy operands and CasADi symbols alike.

The dynamics in `rrmpc.models` are written once and evaluated both on numpy floats (the
plant's truth) and on CasADi symbols (the controllers' nominal prediction); these helpers
pick the matching namespace for the operand.
"""

from __future__ import annotations

from typing import Any

import casadi as ca
import numpy as np

_CASADI_TYPES = (ca.SX, ca.MX, ca.DM)


def is_casadi(z: Any) -> bool:
    """Whether an operand is a CasADi object.

    Parameters
    ----------
    z : Any
        Any operand.

    Returns
    -------
    bool
        True for a CasADi ``SX``/``MX``/``DM``, False otherwise (numpy, Python numbers).
    """
    return isinstance(z, _CASADI_TYPES)


def ops(z: Any) -> Any:
    """Math namespace for an operand.

    Parameters
    ----------
    z : Any
        A numpy array/float or a CasADi ``SX``/``MX``/``DM``.

    Returns
    -------
    module
        ``casadi`` for a CasADi operand, ``numpy`` otherwise, so that ``ops(z).cos(z)``
        works for both.
    """
    return ca if isinstance(z, _CASADI_TYPES) else np


def abs(z: Any) -> Any:  # noqa: A001 - mirrors numpy/casadi naming on purpose
    """Absolute value of a numpy or CasADi operand.

    Parameters
    ----------
    z : Any
        A numpy array/float or a CasADi ``SX``/``MX``/``DM``.

    Returns
    -------
    Any
        ``casadi.fabs(z)`` for a CasADi operand, ``numpy.abs(z)`` otherwise.
    """
    return ca.fabs(z) if isinstance(z, _CASADI_TYPES) else np.abs(z)


def stack(items: list[Any], like: Any) -> Any:
    """Stack scalar expressions into a column of the operand's kind.

    Parameters
    ----------
    items : list of Any
        The entries, top to bottom.
    like : Any
        The operand that decides the kind (usually the state the entries were computed from).

    Returns
    -------
    Any
        ``casadi.vertcat(*items)`` if `like` is a CasADi operand, otherwise a 1-D float
        ``numpy.ndarray``.
    """
    if isinstance(like, _CASADI_TYPES):
        return ca.vertcat(*items)
    return np.array(items, dtype=float)


__all__ = ["abs", "is_casadi", "ops", "stack"]
