"""Typed per-step messages: each declared once, its encoding and validation derived from it.

A message is a frozen dataclass whose fields are scalars (``bool``, ``int``, ``float``,
``float | None``, ``str``, the latter optionally ``Annotated`` with `Choices`) or arrays
``Annotated[np.ndarray, Array(kind, *shape)]`` (element kind and shape; a shape entry is a
fixed length, ``None`` for any length >= 1, or a size name such as ``"m"`` given when
decoding). The producer builds the dataclass and sends `to_wire`; the
checker and the recorder both use `from_wire`, which validates every field against the
declaration, so the three can never disagree on what a record holds.

Validation failures raise `PacketError` with code ``bad_status`` and a one-line reason.
"""

from __future__ import annotations

import dataclasses
import types
import typing
from collections.abc import Mapping
from typing import Annotated, Any, TypeVar

import numpy as np

from rrmpc.wire.checks import is_int, is_number
from rrmpc.wire.errors import PacketError

M = TypeVar("M")

#: A shape entry: a fixed length, None (any length >= 1) or the name of a size given at decode time.
Dim = int | str | None


class Array:
    """An array field's declaration: element kind and shape (nested lists on the wire).

    Parameters
    ----------
    kind : type
        bool, int or float.
    *shape : int, str or None
        One entry per dimension: a fixed length, None for any length >= 1, or the name of
        a size given at decode time (e.g. ``"m"``).
    """

    def __init__(self, kind: type, *shape: Dim) -> None:
        self.kind, self.shape = kind, tuple(shape)


class Choices:
    """A string field's allowed values.

    Parameters
    ----------
    *options : str
        The values the field may take.
    """

    def __init__(self, *options: str) -> None:
        self.options = tuple(options)


@dataclasses.dataclass(frozen=True)
class _Field:
    name: str
    base: Any  # the scalar type, or np.ndarray
    optional: bool
    array: Array | None
    choices: tuple[str, ...] | None


def to_wire(message: Any) -> dict[str, Any]:
    """The message as plain msgpack types (arrays as nested lists).

    Parameters
    ----------
    message : dataclass instance
        A message declared as described in the module docstring.

    Returns
    -------
    dict
        Field name to plain value.
    """
    out: dict[str, Any] = {}
    for f in _fields(type(message)):
        value = getattr(message, f.name)
        if f.array is not None:
            out[f.name] = np.asarray(value, dtype=f.array.kind).tolist()
        elif value is None or f.base is str:
            out[f.name] = value
        else:
            out[f.name] = f.base(value)  # numpy scalars to plain bool/int/float
    return out


def from_wire(cls: type[M], body: object, sizes: Mapping[str, int] | None = None) -> M:
    """Validate ``body`` against the declaration of ``cls`` and build the message.

    Parameters
    ----------
    cls : type
        The message dataclass.
    body : object
        The decoded map (untrusted).
    sizes : mapping of str to int, optional
        The values of the named dimensions (e.g. ``{"m": 4}`` agents).

    Returns
    -------
    cls
        The validated message; arrays as numpy arrays of their kind.

    Raises
    ------
    PacketError
        If a field is missing, unknown, of the wrong type or shape.
    """
    name = cls.__name__
    if not isinstance(body, dict):
        raise _bad(f"{name} is not a map")
    fields = _fields(cls)
    unknown = set(body) - {f.name for f in fields}
    if unknown:
        raise _bad(f"{name} has unknown fields {sorted(map(str, unknown))!r:.60}")
    values: dict[str, Any] = {}
    for f in fields:
        if f.name not in body:
            raise _bad(f"{name} lacks '{f.name}'")
        values[f.name] = _check(f, body[f.name], sizes or {})
    return cls(**values)


def _bad(what: str) -> PacketError:
    return PacketError(f"malformed status message: {what}", "bad_status")


_FIELDS: dict[type, tuple[_Field, ...]] = {}


def _fields(cls: type) -> tuple[_Field, ...]:
    """The declared fields of a message class (computed once per class)."""
    cached = _FIELDS.get(cls)
    if cached is not None:
        return cached
    hints = typing.get_type_hints(cls, include_extras=True)
    out = []
    for f in dataclasses.fields(cls):
        hint = hints[f.name]
        extras: tuple[Any, ...] = ()
        if typing.get_origin(hint) is typing.Annotated:
            hint, *rest = typing.get_args(hint)
            extras = tuple(rest)
        args = typing.get_args(hint)
        optional = isinstance(hint, types.UnionType) and type(None) in args
        base = next(a for a in args if a is not type(None)) if optional else hint
        array_ = next((e for e in extras if isinstance(e, Array)), None)
        choices = next((e.options for e in extras if isinstance(e, Choices)), None)
        out.append(_Field(f.name, base, optional, array_, choices))
    _FIELDS[cls] = tuple(out)
    return _FIELDS[cls]






_SCALAR = {bool: (lambda v: isinstance(v, bool), "a bool"), int: (is_int, "an int"),
           float: (is_number, "a number"), str: (lambda v: isinstance(v, str), "a string")}


def _check(f: _Field, value: object, sizes: Mapping[str, int]) -> Any:
    if f.array is not None:
        return _check_array(f.name, f.array, value, sizes)
    if f.optional and value is None:
        return None
    ok, what = _SCALAR[f.base]
    if not ok(value):
        raise _bad(f"'{f.name}' is not {what}{' or nil' if f.optional else ''}")
    if f.choices is not None and value not in f.choices:
        raise _bad(f"'{f.name}' {value!r:.40} is not one of {', '.join(f.choices)}")
    return float(value) if f.base is float else value  # type: ignore[arg-type]


def _check_array(field: str, spec: Array, value: object, sizes: Mapping[str, int]) -> np.ndarray:
    ok, what = _SCALAR[spec.kind]

    def walk(v: object, depth: int) -> None:
        dim = spec.shape[depth]
        want = sizes.get(dim) if isinstance(dim, str) else dim
        if not isinstance(v, list) or not v or (want is not None and len(v) != want):
            raise _bad(f"'{field}' is not an array of shape {_shape_text(spec.shape, sizes)}")
        for item in v:
            if depth + 1 < len(spec.shape):
                walk(item, depth + 1)
            elif not ok(item):
                raise _bad(f"'{field}' holds an item that is not {what}")

    walk(value, 0)
    return np.asarray(value, dtype=spec.kind)


def _shape_text(shape: tuple[Dim, ...], sizes: Mapping[str, int]) -> str:
    parts = [str(sizes.get(d, d)) if isinstance(d, str) else ("n" if d is None else str(d)) for d in shape]
    return "(" + ", ".join(parts) + ")"


# ----------------------------------------------------------------------------- data packets
# The arrays of each data packet, declared once: senders build them, receivers derive the
# shapes they accept from the same declaration (`payload_shapes`). The minimum row count of
# every array is 1: a fixed length is exact, a None (or named) one means "at least one row",
# and `rrmpc.wire.packets.decode` rejects any dimension of length 0 (no empty sequences).


@dataclasses.dataclass(frozen=True)
class AuvMeasurement:
    """auv/sc: the AUV's state x(k) = (x, y, psi, u, v, r) [m, m, rad, m/s, m/s, rad/s]."""

    x: Annotated[np.ndarray, Array(float, 6)]


@dataclasses.dataclass(frozen=True)
class AuvCommand:
    """auv/ca: the whole predicted torque sequence F^a(.|k), one row (X, Y, N) [N, N, N m] per step."""

    F: Annotated[np.ndarray, Array(float, None, 3)]


@dataclasses.dataclass(frozen=True)
class VehicleMeasurement:
    """veh/i/sc: vehicle i's state x_i(k) = (s, v) [m, m/s] (deviation from its set point)."""

    x: Annotated[np.ndarray, Array(float, 2)]


@dataclasses.dataclass(frozen=True)
class VehicleCommand:
    """veh/i/ca: vehicle i's torque sequence T = M R u [N m], row 0 the torque of step k."""

    T: Annotated[np.ndarray, Array(float, None)]


@dataclasses.dataclass(frozen=True)
class NeighbourSequence:
    """veh/j->i: agent j's lengthened state sequence x_j^l(.|k) of (3.9), N + N_a + 1 rows."""

    x: Annotated[np.ndarray, Array(float, "length", 2)]


def payload_shapes(cls: type, sizes: Mapping[str, int] | None = None) -> dict[str, tuple[int | None, ...]]:
    """The array shapes a receiver accepts for a data packet declared by ``cls``.

    Parameters
    ----------
    cls : type
        A data-packet declaration (e.g. `AuvMeasurement`).
    sizes : mapping of str to int, optional
        The values of named dimensions (e.g. ``{"length": 14}``).

    Returns
    -------
    dict
        Array name to shape, None for a free dimension (as `decode` takes it).
    """
    sizes = sizes or {}
    out: dict[str, tuple[int | None, ...]] = {}
    for f in _fields(cls):
        assert f.array is not None, f"{cls.__name__}.{f.name} is not an array"
        out[f.name] = tuple(sizes[d] if isinstance(d, str) else d for d in f.array.shape)
    return out


def payload_arrays(message: Any) -> dict[str, np.ndarray]:
    """The arrays of a data-packet message, as `RoleRuntime.send` takes them.

    Parameters
    ----------
    message : dataclass instance
        A data-packet declaration (e.g. `AuvMeasurement`) holding its arrays.

    Returns
    -------
    dict of str to numpy.ndarray
        Array name to float64 array.
    """
    return {f.name: np.asarray(getattr(message, f.name), dtype=float) for f in _fields(type(message))}


# ----------------------------------------------------------------------------- phase records
# What the roles report with "phase_done" and the orchestrator records.

#: What produced a controller's step (the solver path of its hard NLP, `rrmpc.agents.solvers`):
#: "none" (nothing solved: dual mode, or no measurement), IPOPT, IPOPT from compiled C, SQP,
#: the real-time mode's accepted iterate, SQP that fell back to IPOPT, SQP on compiled C. The
#: recordings code it by its index here (a new path is appended: the codes of old recordings hold).
SOLVE_PATHS = ("none", "ipopt", "ipopt-compiled", "sqp", "sqp-rti", "sqp->ipopt", "sqp-compiled")

#: Controller status codes of the AUV recording (ControlOutput.status, or none sent).
AUV_CONTROL_STATUS = {"none": -1, "optimal": 0, "soft": 1, "shifted": 2, "zero": 3}


@dataclasses.dataclass(frozen=True)
class AuvControlRecord:
    """The AUV controller's step k: how (2.18) was solved and the sequence it sent."""

    status: Annotated[str, Choices(*(s for s in AUV_CONTROL_STATUS if s != "none"))]
    hard_infeasible: bool
    iterations: int
    cost: float | None
    solve_ms: float
    torque_sequence: Annotated[np.ndarray, Array(float, None, 3)]
    solver_path: Annotated[str, Choices(*SOLVE_PATHS)] = "none"


#: What became of a measurement x(k) in the realtime clock (`rrmpc.agents.node`): solved and sent
#: in time; solved, but past its send-by time, so not sent (a budget overrun); taken up by the
#: solver past its send-by time, so not solved; skipped because a newer measurement was there;
#: solved nothing, because the residual test refused x(k) (nothing is sent, as for a lost one).
RT_OUTCOMES = ("sent", "overrun", "late", "stale", "refused")


@dataclasses.dataclass(frozen=True)
class RealtimeRecord:
    """A realtime controller's handling of x(k): the ``realtime`` field of its control report of step k.

    Attributes
    ----------
    outcome : str
        One of `RT_OUTCOMES`.
    newest_step : int
        The newest measurement step the controller had received when it took x(k) up (k
        itself unless the outcome is ``stale``).
    previous_step : int
        The step of the controller's solve before (-1: none): a solve uses a newer
        measurement than every solve before it.
    solve_ms : float or None
        Wall-clock time of the solve (None: not solved).
    slack_ms : float or None
        The send-by time minus the end of the solve, or minus the moment x(k) was taken up
        if it was not solved (negative: past it); None while the controller has not yet
        heard the clock.
    """

    outcome: Annotated[str, Choices(*RT_OUTCOMES)]
    newest_step: int
    previous_step: int
    solve_ms: float | None
    slack_ms: float | None


@dataclasses.dataclass(frozen=True)
class AuvActuationRecord:
    """The AUV actuator and physics at step k: (2.24)/(2.25), saturation (2.19), x(k+1)."""

    F_commanded: Annotated[np.ndarray, Array(float, 3)]
    F_applied: Annotated[np.ndarray, Array(float, 3)]
    saturated: bool
    source: int
    fresh: bool
    x_next: Annotated[np.ndarray, Array(float, 6)]
    exhausted_total: int
    late_packets: int
    stale_packets: int = 0  # duplicates/replays of a step already received (not deadline misses)


@dataclasses.dataclass(frozen=True)
class VehicleControlRecord:
    """Vehicle i's controller at step k: P_i or dual mode (3.13), and what it applied."""

    u0: float
    torque: float
    mode: Annotated[str, Choices("mpc", "feedback")]
    status: str
    hard_infeasible: bool
    iterations: int
    cost: float | None
    solve_ms: float
    buffer_exhausted: int
    in_terminal: bool
    solver_path: Annotated[str, Choices(*SOLVE_PATHS)] = "none"


@dataclasses.dataclass(frozen=True)
class FleetActuationRecord:
    """Every vehicle's actuator and (3.1) at step k (m vehicles)."""

    T_commanded: Annotated[np.ndarray, Array(float, "m")]
    T_applied: Annotated[np.ndarray, Array(float, "m")]
    saturated: Annotated[np.ndarray, Array(bool, "m")]
    state_violation: Annotated[np.ndarray, Array(bool, "m")]
    source: Annotated[np.ndarray, Array(int, "m")]
    x_next: Annotated[np.ndarray, Array(float, "m", 2)]
    late_packets: int
    stale_packets: int = 0  # duplicates/replays of a step already received (not deadline misses)


#: Every message declared here (each public dataclass of this module). Their fields are read
#: once, at import (`_fields`): a role the run's zygote forks inherits them instead of reading
#: them on its first step (0.3-0.5 ms a class; 0.85 ms of a vehicle controller's first step,
#: when every controller of a fleet pays at once against the same deadline).
MESSAGES: tuple[type, ...] = tuple(v for v in list(globals().values()) if isinstance(v, type) and dataclasses.is_dataclass(v)
                                   and v.__module__ == __name__ and not v.__name__.startswith("_"))
for _message in MESSAGES:
    _fields(_message)
