"""Typed per-step messages: each declared once, its encoding and validation derived from it.

A message is a frozen dataclass whose fields are scalars (``bool``, ``int``, ``float``,
``float | None``, ``str``) or arrays declared with `array` (element kind and shape; a
shape entry is a fixed length, ``None`` for any length >= 1, or a size name such as
``"m"`` given when decoding). The producer builds the dataclass and sends `to_wire`; the
checker and the recorder both use `from_wire`, which validates every field against the
declaration, so the three can never disagree on what a record holds.

Validation failures raise `PacketError` with code ``bad_status`` and a one-line reason.
"""

from __future__ import annotations

import dataclasses
import functools
import types
import typing
from collections.abc import Mapping
from typing import Any, TypeVar

import numpy as np

from rrmpc.wire.packets import PacketError

M = TypeVar("M")

#: A shape entry: a fixed length, None (any length >= 1) or the name of a size given at decode time.
Dim = int | str | None


@dataclasses.dataclass(frozen=True)
class ArraySpec:
    """An array field: element kind (bool, int or float) and shape."""

    kind: type
    shape: tuple[Dim, ...]


def array(kind: type, *shape: Dim) -> Any:
    """Declare a dataclass field holding an array of ``kind`` with ``shape`` (a tuple of lists on the wire)."""
    return dataclasses.field(metadata={"array": ArraySpec(kind, tuple(shape))})


def choice(*options: str) -> Any:
    """Declare a string field restricted to ``options``."""
    return dataclasses.field(metadata={"choices": tuple(options)})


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
    for f, hint in _fields(type(message)):
        value = getattr(message, f.name)
        spec = f.metadata.get("array")
        if spec is not None:
            out[f.name] = np.asarray(value, dtype=spec.kind).tolist()
        elif value is None or hint is str:
            out[f.name] = value
        else:
            base = next(a for a in typing.get_args(hint) if a is not type(None)) if typing.get_args(hint) else hint
            out[f.name] = base(value)  # numpy scalars to plain bool/int/float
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
    unknown = set(body) - {f.name for f, _ in fields}
    if unknown:
        raise _bad(f"{name} has unknown fields {sorted(map(str, unknown))!r:.60}")
    values: dict[str, Any] = {}
    for f, hint in fields:
        if f.name not in body:
            raise _bad(f"{name} lacks '{f.name}'")
        values[f.name] = _check(name, f, hint, body[f.name], sizes or {})
    return cls(**values)


def _bad(what: str) -> PacketError:
    return PacketError(f"malformed status message: {what}", "bad_status")


@functools.cache
def _fields(cls: type) -> tuple[tuple[dataclasses.Field[Any], Any], ...]:
    hints = typing.get_type_hints(cls)
    return tuple((f, hints[f.name]) for f in dataclasses.fields(cls))


def _is_int(v: object) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _is_num(v: object) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool)


_SCALAR = {bool: (lambda v: isinstance(v, bool), "a bool"), int: (_is_int, "an int"),
           float: (_is_num, "a number"), str: (lambda v: isinstance(v, str), "a string")}


def _check(name: str, f: dataclasses.Field[Any], hint: Any, value: object, sizes: Mapping[str, int]) -> Any:
    spec = f.metadata.get("array")
    if spec is not None:
        return _check_array(name, f.name, spec, value, sizes)
    optional = isinstance(hint, types.UnionType) and type(None) in typing.get_args(hint)
    base = next(a for a in typing.get_args(hint) if a is not type(None)) if optional else hint
    if optional and value is None:
        return None
    ok, what = _SCALAR[base]
    if not ok(value):
        raise _bad(f"'{f.name}' is not {what}{' or nil' if optional else ''}")
    choices = f.metadata.get("choices")
    if choices is not None and value not in choices:
        raise _bad(f"'{f.name}' {value!r:.40} is not one of {', '.join(choices)}")
    return float(value) if base is float else value  # type: ignore[arg-type]


def _check_array(name: str, field: str, spec: ArraySpec, value: object, sizes: Mapping[str, int]) -> np.ndarray:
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
# shapes they accept from the same declaration (`payload_shapes`).


@dataclasses.dataclass(frozen=True)
class AuvMeasurement:
    """auv/sc: the AUV's state x(k) = (x, y, psi, u, v, r) [m, m, rad, m/s, m/s, rad/s]."""

    x: np.ndarray = array(float, 6)


@dataclasses.dataclass(frozen=True)
class AuvCommand:
    """auv/ca: the whole predicted torque sequence F^a(.|k), one row (X, Y, N) [N, N, N m] per step."""

    F: np.ndarray = array(float, None, 3)


@dataclasses.dataclass(frozen=True)
class VehicleMeasurement:
    """veh/i/sc: vehicle i's state x_i(k) = (s, v) [m, m/s] (deviation from its set point)."""

    x: np.ndarray = array(float, 2)


@dataclasses.dataclass(frozen=True)
class VehicleCommand:
    """veh/i/ca: vehicle i's torque sequence T = M R u [N m], row 0 the torque of step k."""

    T: np.ndarray = array(float, None)


@dataclasses.dataclass(frozen=True)
class NeighbourSequence:
    """veh/j->i: agent j's lengthened state sequence x_j^l(.|k) of (3.9), N + N_a + 1 rows."""

    x: np.ndarray = array(float, "length", 2)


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
    for f, _hint in _fields(cls):
        spec: ArraySpec = f.metadata["array"]
        out[f.name] = tuple(sizes[d] if isinstance(d, str) else d for d in spec.shape)
    return out


def payload_arrays(message: Any) -> dict[str, np.ndarray]:
    """The arrays of a data-packet message, as `RoleRuntime.send` takes them."""
    return {f.name: np.asarray(getattr(message, f.name), dtype=float) for f, _ in _fields(type(message))}


# ----------------------------------------------------------------------------- phase records
# What the roles report with "phase_done" and the orchestrator records.

#: Controller status codes of the AUV recording (ControlOutput.status, or none sent).
AUV_CONTROL_STATUS = {"none": -1, "optimal": 0, "soft": 1, "shifted": 2, "zero": 3}


@dataclasses.dataclass(frozen=True)
class AuvControlRecord:
    """The AUV controller's step k: how (2.18) was solved and the sequence it sent."""

    status: str = choice(*(s for s in AUV_CONTROL_STATUS if s != "none"))
    hard_infeasible: bool
    iterations: int
    cost: float | None
    solve_ms: float
    torque_sequence: np.ndarray = array(float, None, 3)


@dataclasses.dataclass(frozen=True)
class AuvActuationRecord:
    """The AUV actuator and physics at step k: (2.24)/(2.25), saturation (2.19), x(k+1)."""

    F_commanded: np.ndarray = array(float, 3)
    F_applied: np.ndarray = array(float, 3)
    saturated: bool
    source: int
    fresh: bool
    x_next: np.ndarray = array(float, 6)
    exhausted_total: int
    late_packets: int


@dataclasses.dataclass(frozen=True)
class VehicleControlRecord:
    """Vehicle i's controller at step k: P_i or dual mode (3.13), and what it applied."""

    u0: float
    torque: float
    mode: str = choice("mpc", "feedback")
    status: str
    hard_infeasible: bool
    iterations: int
    cost: float | None
    solve_ms: float
    buffer_exhausted: int
    in_terminal: bool


@dataclasses.dataclass(frozen=True)
class FleetActuationRecord:
    """Every vehicle's actuator and (3.1) at step k (m vehicles)."""

    T_commanded: np.ndarray = array(float, "m")
    T_applied: np.ndarray = array(float, "m")
    saturated: np.ndarray = array(bool, "m")
    state_violation: np.ndarray = array(bool, "m")
    source: np.ndarray = array(int, "m")
    x_next: np.ndarray = array(float, "m", 2)
    late_packets: int
