"""Schemas of the control-plane status messages the orchestrator accepts.

Every status message is checked against its kind before the orchestrator uses it: a
malformed one (a bug, or garbage injected on a status key) is dropped and counted like a
bad data packet, never a crash. A well-formed forged message is not detectable here (the
thesis's model has no authentication). The per-system records (what the plant and the
controllers report per phase) are checked by the system's sink against their declarations
in `rrmpc.wire.messages`.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from rrmpc.wire.checks import is_int
from rrmpc.wire.errors import PacketError
from rrmpc.wire.keys import validate_edge
from rrmpc.wire.messages import RealtimeRecord, from_wire
from rrmpc.wire.runtime import MAX_REPORTS, PACKET_REPORT_KINDS, TICK_PHASES

#: Most drops one "drop" status may stand for (its ``count``).
MAX_DROP_BATCH = 1_000_000

#: The attacker's actions (rrmpc.attacker.core.ACTIONS).
_ACTIONS = ("forward", "drop", "fdi", "replay", "hold")


def _bad(what: str) -> PacketError:
    return PacketError(f"malformed status message: {what}", "bad_status")


def _step(body: dict[str, Any]) -> None:
    if not is_int(body.get("k")) or body["k"] < 0:
        raise _bad(f"step k {body.get('k')!r:.40}")


def _edge(body: dict[str, Any]) -> None:
    """An attackable edge id, or ``ctl:<name>``, a control-plane channel."""
    channel = body.get("edge")
    if isinstance(channel, str) and channel.startswith("ctl:") and channel[4:].isidentifier():
        return  # a control-plane channel a role dropped a message on (clock, scenario, ...)
    try:
        validate_edge(channel)
    except ValueError as exc:
        raise _bad(str(exc)) from None


def _typed(rec: dict[str, Any], key: str, check: Callable[[Any], bool], what: str) -> None:
    if not check(rec.get(key)):
        raise _bad(f"'{key}' is not {what}")


def report_items(body: dict[str, Any]) -> list[tuple[str, dict[str, Any]]]:
    """The packet reports of a "reports" message (`rrmpc.wire.runtime.REPORTS`), in order.

    Only the framing is checked here: ``items`` is a list of 2 to `MAX_REPORTS` pairs
    ``[kind, body]`` with a packet report's kind and a map; each body is then checked as the
    lone report of its kind would be (`check_status`), so one bad item is one drop.
    """
    items = body.get("items")
    if set(body) != {"items"} or not isinstance(items, list) or not 2 <= len(items) <= MAX_REPORTS:
        raise _bad(f"reports need 'items', a list of 2..{MAX_REPORTS} [kind, body] pairs")
    out = []
    for item in items:
        if not (isinstance(item, list) and len(item) == 2 and item[0] in PACKET_REPORT_KINDS
                and isinstance(item[1], dict)):
            raise _bad(f"a report is not a [kind, body] pair of {', '.join(PACKET_REPORT_KINDS)}: {item!r:.60}")
        out.append((item[0], item[1]))
    return out


def check_status(kind: str, body: dict[str, Any], check_phase: Callable[[str, dict[str, Any]], None]) -> None:
    """Raise ``PacketError`` unless ``body`` is a well-formed status message of ``kind``."""
    if kind == "ready":
        if not is_int(body.get("pid")) or not isinstance(body.get("zid"), str):
            raise _bad("ready needs an int pid and a str zid")
        # Where the role runs (host name, container id or null): optional, but typed and bounded.
        for key in ("host", "container"):
            value = body.get(key)
            if value is not None and not (isinstance(value, str) and 0 < len(value) <= 255 and value.isprintable()):
                raise _bad(f"ready's '{key}' is not a printable string of 1-255 characters or null")
    elif kind == "phase_done":
        _step(body)
        if not isinstance(body.get("phase"), str) or body["phase"] not in TICK_PHASES:
            raise _bad(f"unknown phase {body.get('phase')!r:.40}")
        sent = body.get("sent")
        if not isinstance(sent, dict) or not all(isinstance(v, bool) for v in sent.values()):
            raise _bad("'sent' is not a map of edge -> bool")
        for edge in sent:
            _edge({"edge": edge})
        if "realtime" in body:
            from_wire(RealtimeRecord, body["realtime"])
        if "in_terminal" in body:  # a vehicle's dual-mode flag (3.12), rrmpc.orchestrator.dual_mode
            _typed(body, "in_terminal", lambda v: isinstance(v, bool), "a bool")
        check_phase(body["phase"], body)
    elif kind == "decision":
        _step(body)
        _edge(body)
        _typed(body, "forwarded", lambda v: isinstance(v, bool), "a bool")
        if "action" in body:
            _typed(body, "action", lambda v: v in _ACTIONS, f"one of {', '.join(_ACTIONS)}")
        if "released" in body:
            _typed(body, "released", lambda v: isinstance(v, list) and all(is_int(x) and x >= 0 for x in v),
                   "a list of steps")
    elif kind == "received":
        _step(body)
        _edge(body)
    elif kind == "drop":
        _edge(body)
        _typed(body, "reason", lambda v: isinstance(v, str), "a string")
        _typed(body, "code", lambda v: v is None or isinstance(v, str), "a string")
        if "k" in body:
            _step(body)
        if "count" in body:  # a batch of drops of one channel and code (rrmpc.wire.runtime.DropReports)
            _typed(body, "count", lambda v: is_int(v) and 1 <= v <= MAX_DROP_BATCH, f"an int in 1..{MAX_DROP_BATCH}")
    elif kind == "error":
        _typed(body, "message", lambda v: isinstance(v, str), "a string")
    else:
        raise _bad(f"unknown kind {kind!r}")
