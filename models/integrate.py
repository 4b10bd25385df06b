"""The one classical Runge-Kutta (RK4) step of the project.

Used by the plant (the AUV truth over each sampling period, `rrmpc.models.auv.integrate_zoh`)
and by the AUV MPC (the nominal model (2.5) and the error dynamics (2.15) inside the NLP), on
numpy floats and CasADi symbols alike. The operation order is fixed: every caller gets
bit-identical results to the integrators this replaces.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any


def rk4_stages(f: Callable[[Any, Any], Any], x: Any, h: float, start: Any, mid: Any, end: Any) -> Any:
    """One RK4 step of x' = f(x, s) with the stage arguments given explicitly.

    Parameters
    ----------
    f : callable
        Right-hand side ``f(x, s)``; `s` is whatever identifies the stage time (a time in
        seconds, or an index into pre-sampled signals).
    x : Any
        State at the start of the step (numpy array or CasADi column).
    h : float
        Step length in seconds (may be negative).
    start, mid, end : Any
        Values passed as `s` for the stage at the start (k1), the midpoint (k2 and k3) and
        the end (k4) of the step.

    Returns
    -------
    Any
        ``x + (h / 6) (k1 + 2 k2 + 2 k3 + k4)``, of the same kind as `x`.
    """
    k1 = f(x, start)
    k2 = f(x + 0.5 * h * k1, mid)
    k3 = f(x + 0.5 * h * k2, mid)
    k4 = f(x + h * k3, end)
    return x + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


def rk4(f: Callable[[Any, float], Any], x: Any, t: float, h: float) -> Any:
    """One classical Runge-Kutta step of x' = f(x, t) from t to t + h.

    Parameters
    ----------
    f : callable
        Right-hand side ``f(x, t)`` with `t` the continuous time in seconds.
    x : Any
        State at time `t` (numpy array or CasADi column).
    t : float
        Start time of the step.
    h : float
        Step length (may be negative).

    Returns
    -------
    Any
        The RK4 approximation of x(t + h).
    """
    return rk4_stages(f, x, h, t, t + 0.5 * h, t + h)


__all__ = ["rk4", "rk4_stages"]
