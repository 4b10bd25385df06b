"""Schemas of the control-plane status messages the orchestrator accepts.

Every status message is checked against its kind before the orchestrator uses it: a
malformed one (a bug, or garbage injected on a status key) is dropped and counted like a
bad data packet, never a crash. A well-formed forged message is not detectable here (the
thesis's model has no authentication). The per-system records (what the plant and the
controllers report per phase) are checked by `check_auv_phase` / `check_fleet_phase`.
"""

from __future__ import annotations

from typing import Any, Callable

from rrmpc.orchestrator.layout import MODE_PREFIX
from rrmpc.wire.keys import validate_edge, validate_role
from rrmpc.wire.errors import PacketError

_PHASES = {"sense", "mode", "control", "actuate"}


def _bad(what: str) -> PacketError:
    return PacketError(f"malformed status message: {what}", "bad_status")


def _is_int(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _is_num(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _step(body: dict[str, Any]) -> None:
    if not _is_int(body.get("k")) or body["k"] < 0:
        raise _bad(f"step k {body.get('k')!r:.40}")


def _edge(body: dict[str, Any]) -> None:
    """An attackable edge id, or a dual-mode flag channel `mode:<role>`."""
    channel = body.get("edge")
    try:
        if isinstance(channel, str) and channel.startswith(MODE_PREFIX):
            validate_role(channel[len(MODE_PREFIX):])
        else:
            validate_edge(channel)
    except ValueError as exc:
        raise _bad(str(exc)) from None


def _numbers(rec: dict[str, Any], key: str, n: int) -> None:
    v = rec.get(key)
    if not isinstance(v, list) or len(v) != n or not all(_is_num(x) for x in v):
        raise _bad(f"'{key}' is not {n} numbers")


def _typed(rec: dict[str, Any], key: str, check: Callable[[Any], bool], what: str) -> None:
    if not check(rec.get(key)):
        raise _bad(f"'{key}' is not {what}")


def check_status(kind: str, body: dict[str, Any], check_phase: Callable[[str, dict[str, Any]], None]) -> None:
    """Raise ``PacketError`` unless ``body`` is a well-formed status message of ``kind``."""
    if kind == "ready":
        if not _is_int(body.get("pid")) or not isinstance(body.get("zid"), str):
            raise _bad("ready needs an int pid and a str zid")
    elif kind == "phase_done":
        _step(body)
        if body.get("phase") not in _PHASES:
            raise _bad(f"unknown phase {body.get('phase')!r:.40}")
        sent = body.get("sent")
        if not isinstance(sent, dict) or not all(isinstance(v, bool) for v in sent.values()):
            raise _bad("'sent' is not a map of edge -> bool")
        for edge in sent:
            _edge({"edge": edge})
        check_phase(body["phase"], body)
    elif kind == "decision":
        _step(body)
        _edge(body)
        _typed(body, "forwarded", lambda v: isinstance(v, bool), "a bool")
    elif kind == "received":
        _step(body)
        _edge(body)
    elif kind == "drop":
        _edge(body)
        _typed(body, "reason", lambda v: isinstance(v, str), "a string")
    elif kind == "error":
        _typed(body, "message", lambda v: isinstance(v, str), "a string")
    else:
        raise _bad(f"unknown kind {kind!r}")



def _check_auv_actuation(rec: Any) -> None:
    if not isinstance(rec, dict):
        raise _bad("actuation record is not a map")
    _numbers(rec, "F_commanded", 3)
    _numbers(rec, "F_applied", 3)
    _numbers(rec, "x_next", 6)
    for key in ("saturated", "fresh"):
        _typed(rec, key, lambda v: isinstance(v, bool), "a bool")
    for key in ("source", "exhausted_total", "late_packets"):
        _typed(rec, key, _is_int, "an int")


def _check_auv_control(rec: Any) -> None:
    from rrmpc.orchestrator.recording import CONTROL_STATUS

    if rec is None:
        return
    if not isinstance(rec, dict):
        raise _bad("control record is not a map")
    _typed(rec, "status", lambda v: isinstance(v, str) and v in CONTROL_STATUS, "a known status")
    _typed(rec, "hard_infeasible", lambda v: isinstance(v, bool), "a bool")
    _typed(rec, "iterations", _is_int, "an int")
    _typed(rec, "cost", lambda v: v is None or _is_num(v), "a number or nil")
    _typed(rec, "solve_ms", _is_num, "a number")
    seq = rec.get("torque_sequence")
    if not isinstance(seq, list) or not seq or not all(
            isinstance(row, list) and len(row) == 3 and all(_is_num(x) for x in row) for row in seq):
        raise _bad("'torque_sequence' is not a list of 3-vectors")



def check_auv_phase(phase: str, body: dict[str, Any]) -> None:
    if phase == "actuate":
        _check_auv_actuation(body.get("record"))
    elif phase == "control":
        _check_auv_control(body.get("control"))


def _check_fleet_actuation(rec: Any, m: int) -> None:
    if not isinstance(rec, dict):
        raise _bad("actuation record is not a map")
    for key in ("T_commanded", "T_applied"):
        _numbers(rec, key, m)
    for key in ("saturated", "state_violation"):
        _typed(rec, key, lambda v: isinstance(v, list) and len(v) == m and all(isinstance(b, bool) for b in v),
               f"{m} bools")
    _typed(rec, "source", lambda v: isinstance(v, list) and len(v) == m and all(_is_int(b) for b in v), f"{m} ints")
    xs = rec.get("x_next")
    if not isinstance(xs, list) or len(xs) != m or not all(
            isinstance(r, list) and len(r) == 2 and all(_is_num(z) for z in r) for r in xs):
        raise _bad(f"'x_next' is not {m} 2-vectors")
    _typed(rec, "late_packets", _is_int, "an int")


def _check_vehicle_control(rec: Any) -> None:
    if rec is None:
        return
    if not isinstance(rec, dict):
        raise _bad("control record is not a map")
    _typed(rec, "mode", lambda v: v in ("mpc", "feedback"), "'mpc' or 'feedback'")
    _typed(rec, "status", lambda v: isinstance(v, str), "a string")
    for key in ("hard_infeasible", "in_terminal"):
        _typed(rec, key, lambda v: isinstance(v, bool), "a bool")
    for key in ("iterations", "buffer_exhausted"):
        _typed(rec, key, _is_int, "an int")
    for key in ("u0", "torque", "solve_ms"):
        _typed(rec, key, _is_num, "a number")
    _typed(rec, "cost", lambda v: v is None or _is_num(v), "a number or nil")


def check_fleet_phase(phase: str, body: dict[str, Any], m: int) -> None:
    if phase == "actuate":
        _check_fleet_actuation(body.get("record"), m)
    elif phase == "control":
        _check_vehicle_control(body.get("control"))
