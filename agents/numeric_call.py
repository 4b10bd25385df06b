"""CasADi Functions called on NumPy arrays without CasADi's per-call conversions.

Calling a ``ca.Function`` from Python with NumPy arrays converts every argument to a ``DM``
and every result back (SWIG type checks, a ``DM`` built per argument, ``DM.full`` per
result). On the controllers' small problems that costs more than the numerics: sampled on
the vehicle's recorded instances, about 60 % of a solve went to those conversions and to
the solver's ``stats()``, 6 % to the SQP iterations themselves.

`NumericFunction` evaluates the same Function through ``Function.buffer()``: the
arguments are copied into NumPy arrays allocated once, CasADi reads and writes those
arrays' memory in place, and the results are copied out. It is the same evaluation (the
same ``eval`` on the same nonzeros), so the results are bit for bit those of the usual call.
"""

from __future__ import annotations

from typing import Any

import casadi as ca
import numpy as np

__all__ = ["NumericFunction"]


class _Slot:
    """One input or output of a Function: its nonzeros' buffer and how they sit in a dense matrix."""

    def __init__(self, sparsity: ca.Sparsity) -> None:
        self.shape = (int(sparsity.size1()), int(sparsity.size2()))
        self.nnz = int(sparsity.nnz())
        self.dense = bool(sparsity.is_dense())
        self.scalar = self.shape == (1, 1) and self.dense
        self.buffer = np.zeros(self.nnz)
        rows, cols = sparsity.get_triplet()
        self.where = (np.asarray(rows, dtype=np.intp), np.asarray(cols, dtype=np.intp))

    def load(self, name: str, value: Any) -> None:
        """Copy `value` (scalar, vector or matrix of the slot's shape, any orientation of a vector) in."""
        a = np.asarray(value, dtype=float)
        if a.size == 1:
            self.buffer[:] = a.reshape(())
            return
        vector = 1 in self.shape
        if (a.size != self.shape[0] * self.shape[1]) if vector else (a.shape != self.shape):
            raise ValueError(f"input {name!r} has shape {a.shape}, the function takes {self.shape[0]}x{self.shape[1]}")
        dense = a.reshape(-1) if vector else a.reshape(-1, order="F")  # column-major, as CasADi stores them
        self.buffer[:] = dense if self.dense else dense.reshape(self.shape, order="F")[self.where]

    def result(self) -> float | np.ndarray:
        """The slot's value: a float for a 1x1 result, else a new array of its shape."""
        if self.scalar:
            return float(self.buffer[0])
        if self.dense:
            return self.buffer.reshape(self.shape[::-1]).T.copy()
        out = np.zeros(self.shape)
        out[self.where] = self.buffer
        return out


class NumericFunction:
    """A ``ca.Function`` called like CasADi calls it, on NumPy arrays in and out.

    ``f(a, b)`` returns the one result, or a tuple of them; ``f(x0=..., p=...)`` returns a
    dict by output name, and inputs left out take the Function's defaults (as in CasADi).
    Each result is a float where it is 1x1, else a new ``np.ndarray`` of its shape (what
    ``np.array(dm)`` gives). ``stats()`` are those of the last call.

    Parameters
    ----------
    function : ca.Function
        The function; evaluated only through its buffer, one call at a time.
    error_on_fail : bool
        The function's own ``error_on_fail`` option (CasADi has no getter for it): True,
        CasADi's default, raises ``RuntimeError`` when an evaluation reports failure; False
        returns what the evaluation wrote, as CasADi's call does (a solver that did not
        converge, whose ``stats()`` say so).
    keep_stats : bool
        Keep the last call's statistics (a solver's status and iterations). False, for a
        function whose statistics nobody reads (a rollout, a cost): each call skips reading
        the buffer's running totals (a dict conversion of 5-30 us), and `stats` raises.
    """

    def __init__(self, function: ca.Function, error_on_fail: bool = True, keep_stats: bool = True) -> None:
        self.function = function
        self.error_on_fail = error_on_fail
        self.keep_stats = keep_stats
        # The buffer's running totals before the last call, and after it once read (None: not
        # read yet); a fresh memory's are all zero.
        self._totals_before: dict[str, float] = {}
        self._totals_after: dict[str, float] | None = {}
        self._running: list[str] | None = None  # the keys of those totals
        self.names_in = [function.name_in(i) for i in range(function.n_in())]
        self.names_out = [function.name_out(i) for i in range(function.n_out())]
        self._in = [_Slot(function.sparsity_in(i)) for i in range(function.n_in())]
        self._out = [_Slot(function.sparsity_out(i)) for i in range(function.n_out())]
        self._defaults = [float(function.default_in(i)) for i in range(function.n_in())]
        self._buffer, self._trigger = function.buffer()
        # CasADi's stubs list a size argument that its Python binding takes from the buffer itself
        for i, slot in enumerate(self._in):
            self._buffer.set_arg(i, memoryview(slot.buffer))  # type: ignore[call-arg, arg-type]
        for i, slot in enumerate(self._out):
            self._buffer.set_res(i, memoryview(slot.buffer))  # type: ignore[call-arg, arg-type]

    def __call__(self, *args: Any, **named: Any) -> Any:
        if args and named:
            raise TypeError(f"{self.function.name()}: give the inputs by position or by name, not both")
        if named:
            unknown = sorted(set(named) - set(self.names_in))
            if unknown:
                raise TypeError(f"{self.function.name()}: no input named {', '.join(map(repr, unknown))}")
            for name, slot, default in zip(self.names_in, self._in, self._defaults):
                value = named.get(name)
                slot.load(name, default if value is None else value)
        else:
            if len(args) != len(self._in):
                raise TypeError(f"{self.function.name()}: takes {len(self._in)} inputs, got {len(args)}")
            for name, slot, value in zip(self.names_in, self._in, args):
                slot.load(name, value)
        if self.keep_stats:
            if self._totals_after is None:  # the last call's stats were not read
                self.stats()
            assert self._totals_after is not None  # stats() sets them
            self._totals_before = self._totals_after
        self._trigger()
        if self.keep_stats:
            self._totals_after = None
        if self.error_on_fail and self._buffer.ret() != 0:
            raise RuntimeError(f"{self.function.name()}: evaluation failed")
        if named:
            return {name: slot.result() for name, slot in zip(self.names_out, self._out)}
        results = tuple(slot.result() for slot in self._out)
        return results[0] if len(results) == 1 else results

    def stats(self) -> dict[str, Any]:
        """The statistics of the last call (a solver's return status, iterations, timings).

        The buffer's memory keeps its call counts and timers running over the calls, where
        CasADi's own call starts them afresh; they are given here for the last call alone."""
        if not self.keep_stats:
            raise RuntimeError(f"{self.function.name()}: built with keep_stats=False, it keeps no statistics")
        stats = dict(self._buffer.stats())
        if self._running is None:  # the same keys on every call of one function
            self._running = _running_keys(stats)
        totals = {key: stats[key] for key in self._running}
        if self._totals_after is None:
            self._totals_after = totals
        stats.update({key: value - self._totals_before.get(key, 0) for key, value in totals.items()})
        return stats


#: The statistics a buffer's memory keeps running totals of: call counts and timers.
_RUNNING = ("n_call_", "t_wall_", "t_proc_")


def _running_keys(stats: dict[str, Any]) -> list[str]:
    return [key for key, value in stats.items()
            if key.startswith(_RUNNING) and isinstance(value, (int, float)) and not isinstance(value, bool)]
