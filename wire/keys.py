"""Key expressions: the one module that spells every Zenoh key of a run.

Layout (everything lives under ``rrmpc/<run_id>/``)::

    rrmpc/<run>/data/tx/<edge>        senders publish here (attacker subscribes)
    rrmpc/<run>/data/rx/<edge>        attacker republishes here (receivers subscribe)
    rrmpc/<run>/ctl/clock             clock: every tick of lockstep, the sense ticks of
                                      realtime, "stop" (orchestrator publishes)
    rrmpc/<run>/ctl/actuate           realtime actuation ticks (orchestrator publishes,
                                      the plant listens)
    rrmpc/<run>/ctl/status/<role>     readiness / step-done reports
    rrmpc/<run>/ctl/alive/<role>      liveliness tokens
    rrmpc/<run>/ctl/scenario          queryable serving the resolved scenario
    rrmpc/<run>/ctl/events/<role>     notable events for events.jsonl

Edges are the attackable links, with canonical string ids:

=================  =================================================
``auv/ca``         AUV controller -> actuator
``auv/sc``         AUV sensor -> controller
``veh/<j>-><i>``   vehicle j's predicted sequence to vehicle i
``veh/<i>/ca``     vehicle i controller -> actuator
``veh/<i>/sc``     vehicle i sensor -> controller
``<sys>/<link>``   an edge of another (plug-in) system, e.g. ``di/ca``:
                   two lower-case chunks, the first not ``auv`` or ``veh``
=================  =================================================

Vehicle ids are 1-based positive integers written without leading zeros, so
each edge has exactly one spelling. Roles are ``plant``, ``attacker``,
``orchestrator``, ``controller/auv`` and ``controller/veh/<i>``; other roles are
accepted as long as every ``/``-separated segment is a safe key chunk.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

__all__ = [
    "ROOT",
    "AUV_CA",
    "AUV_SC",
    "ROLE_PLANT",
    "ROLE_ATTACKER",
    "ROLE_ORCHESTRATOR",
    "ROLE_CONTROLLER_AUV",
    "Keys",
    "validate_run_id",
    "validate_edge",
    "validate_role",
    "neighbour_edge",
    "parse_neighbour_edge",
    "vehicle_edge",
    "parse_vehicle_edge",
    "vehicle_controller_role",
]

ROOT = "rrmpc"

AUV_CA = "auv/ca"
AUV_SC = "auv/sc"

ROLE_PLANT = "plant"
ROLE_ATTACKER = "attacker"
ROLE_ORCHESTRATOR = "orchestrator"
ROLE_CONTROLLER_AUV = "controller/auv"
#: The prefix of every controller role (``controller/auv``, ``controller/veh/<i>``, a plug-in's).
CONTROLLER_PREFIX = "controller/"

_MAX_VEHICLE_ID = 999_999
_RUN_ID_RE = re.compile(r"[A-Za-z0-9_-]{1,64}")
_ID = r"[1-9][0-9]{0,5}"  # 1-based, no leading zeros: one spelling per edge
_NEIGHBOUR_RE = re.compile(rf"veh/({_ID})->({_ID})")
_VEHICLE_RE = re.compile(rf"veh/({_ID})/(ca|sc)")
# Safe key chunk: excludes the Zenoh wildcards/specials * $ ? # and '@' (verbatim chunks).
_SEGMENT_RE = re.compile(r"[A-Za-z0-9_.\-]+")
_MAX_ROLE_LEN = 128
_PLUGIN_EDGE_RE = re.compile(r"([a-z][a-z0-9_]{0,31})/[a-z][a-z0-9_]{0,31}")
_BUILTIN_NAMESPACES = ("auv", "veh")

def validate_run_id(run_id: object) -> str:
    """Return ``run_id`` if it is 1-64 chars of ``[A-Za-z0-9_-]``, else raise ValueError."""
    if not isinstance(run_id, str):
        raise ValueError(f"run id must be a str, got {type(run_id).__name__}")
    if not _RUN_ID_RE.fullmatch(run_id):
        raise ValueError(f"invalid run id {run_id!r}: need 1-64 chars of [A-Za-z0-9_-]")
    return run_id


def _check_vehicle_id(i: object, what: str) -> int:
    # bool is an int subclass; True must not silently mean vehicle 1.
    if isinstance(i, bool) or not isinstance(i, int):
        raise ValueError(f"{what} must be an int, got {type(i).__name__}")
    if not 1 <= i <= _MAX_VEHICLE_ID:
        raise ValueError(f"{what} must be in 1..{_MAX_VEHICLE_ID} (1-based), got {i}")
    return i


def neighbour_edge(j: int, i: int) -> str:
    """Edge id of agent j's sequence sent to agent i: ``veh/j->i``."""
    j = _check_vehicle_id(j, "sender vehicle id")
    i = _check_vehicle_id(i, "receiver vehicle id")
    if i == j:
        raise ValueError(f"a vehicle has no edge to itself (veh/{j}->{i})")
    return f"veh/{j}->{i}"


def parse_neighbour_edge(edge: str) -> tuple[int, int] | None:
    """``(j, i)`` for a canonical neighbour edge ``veh/j->i``, else None."""
    m = _NEIGHBOUR_RE.fullmatch(edge) if isinstance(edge, str) else None
    if m is None:
        return None
    j, i = int(m.group(1)), int(m.group(2))
    return None if i == j else (j, i)


def vehicle_edge(i: int, link: str) -> str:
    """Edge id of vehicle i's own loop: ``veh/<i>/ca`` or ``veh/<i>/sc``."""
    i = _check_vehicle_id(i, "vehicle id")
    if link not in ("ca", "sc"):
        raise ValueError(f"vehicle link must be 'ca' or 'sc', got {link!r}")
    return f"veh/{i}/{link}"


def parse_vehicle_edge(edge: str) -> tuple[int, str] | None:
    """``(i, "ca"|"sc")`` for a canonical ``veh/<i>/ca|sc`` edge, else None."""
    m = _VEHICLE_RE.fullmatch(edge) if isinstance(edge, str) else None
    return None if m is None else (int(m.group(1)), m.group(2))


def validate_edge(edge: object) -> str:
    """Return ``edge`` if it is a canonical edge id, else raise ValueError."""
    if not isinstance(edge, str):
        raise ValueError(f"edge must be a str, got {type(edge).__name__}")
    if edge in (AUV_CA, AUV_SC):
        return edge
    if parse_neighbour_edge(edge) is not None or parse_vehicle_edge(edge) is not None:
        return edge
    plugin = _PLUGIN_EDGE_RE.fullmatch(edge)
    if plugin is not None and plugin.group(1) not in _BUILTIN_NAMESPACES:
        return edge
    shown = edge if len(edge) <= 80 else edge[:77] + "..."
    raise ValueError(
        f"invalid edge {shown!r}: expected auv/ca, auv/sc, veh/<j>-><i>, veh/<i>/ca, veh/<i>/sc "
        "or <system>/<link>"
    )


def vehicle_controller_role(i: int) -> str:
    """Role name of vehicle i's controller: ``controller/veh/<i>``."""
    return f"controller/veh/{_check_vehicle_id(i, 'vehicle id')}"


def validate_role(role: object) -> str:
    """Return ``role`` if every ``/`` segment is a nonempty safe chunk, else raise ValueError."""
    if not isinstance(role, str):
        raise ValueError(f"role must be a str, got {type(role).__name__}")
    if not 1 <= len(role) <= _MAX_ROLE_LEN:
        raise ValueError(f"role must be 1-{_MAX_ROLE_LEN} chars, got {len(role)}")
    for seg in role.split("/"):
        if not _SEGMENT_RE.fullmatch(seg):
            raise ValueError(
                f"invalid role {role!r}: each '/' segment must be nonempty [A-Za-z0-9_.-]"
            )
    return role


@dataclass(frozen=True)
class Keys:
    """All key expressions of one run; build one per process and pass it around."""

    run_id: str

    def __post_init__(self) -> None:
        validate_run_id(self.run_id)

    @property
    def prefix(self) -> str:
        """``rrmpc/<run_id>``; the root of everything this run publishes."""
        return f"{ROOT}/{self.run_id}"

    @property
    def all(self) -> str:
        """``rrmpc/<run_id>/**``: every key of the run (recorders, debugging)."""
        return f"{self.prefix}/**"

    # -- data plane (attackable) -------------------------------------------

    def tx(self, edge: str) -> str:
        """Key a sender publishes ``edge``'s packets on (only the attacker listens)."""
        return f"{self.prefix}/data/tx/{validate_edge(edge)}"

    def rx(self, edge: str) -> str:
        """Key the attacker republishes ``edge``'s forwarded packets on."""
        return f"{self.prefix}/data/rx/{validate_edge(edge)}"

    def tx_all(self) -> str:
        """Wildcard over every tx edge (the attacker's one subscription)."""
        return f"{self.prefix}/data/tx/**"

    def rx_all(self) -> str:
        """Wildcard over every rx edge (recorders only; receivers use ``rx(edge)``)."""
        return f"{self.prefix}/data/rx/**"

    def edge_from_tx_key(self, key: object) -> str:
        """Inverse of ``tx``: the validated edge id of a tx key (str or zenoh.KeyExpr)."""
        return validate_edge(self._strip(key, "data/tx/"))

    def edge_from_rx_key(self, key: object) -> str:
        """Inverse of ``rx``: the validated edge id of an rx key (str or zenoh.KeyExpr)."""
        return validate_edge(self._strip(key, "data/rx/"))

    # -- control plane (never attacked) ------------------------------------

    def clock(self) -> str:
        """The clock every role hears: lockstep's ticks, realtime's sense ticks, "stop"."""
        return f"{self.prefix}/ctl/clock"

    def actuation_clock(self) -> str:
        """Realtime's actuation ticks, apart so that only the role that acts on them, the plant,
        hears them (its node subscribes, the access-control list lets no other role)."""
        return f"{self.prefix}/ctl/actuate"

    def clocks(self) -> tuple[str, str]:
        """Both clock keys (`clock`, `actuation_clock`)."""
        return self.clock(), self.actuation_clock()

    def status(self, role: str) -> str:
        return f"{self.prefix}/ctl/status/{validate_role(role)}"

    def status_all(self) -> str:
        return f"{self.prefix}/ctl/status/**"

    def role_from_status_key(self, key: object) -> str:
        return validate_role(self._strip(key, "ctl/status/"))

    def alive(self, role: str) -> str:
        """Liveliness token key of ``role``."""
        return f"{self.prefix}/ctl/alive/{validate_role(role)}"

    def alive_all(self) -> str:
        return f"{self.prefix}/ctl/alive/**"

    def role_from_alive_key(self, key: object) -> str:
        return validate_role(self._strip(key, "ctl/alive/"))

    def scenario(self) -> str:
        """Queryable serving the fully resolved scenario."""
        return f"{self.prefix}/ctl/scenario"

    def events(self, role: str) -> str:
        return f"{self.prefix}/ctl/events/{validate_role(role)}"

    def events_all(self) -> str:
        return f"{self.prefix}/ctl/events/**"

    def role_from_events_key(self, key: object) -> str:
        return validate_role(self._strip(key, "ctl/events/"))

    def _strip(self, key: object, section: str) -> str:
        text = str(key)  # zenoh.KeyExpr stringifies to its canonical form
        head = f"{self.prefix}/{section}"
        if not text.startswith(head):
            shown = text if len(text) <= 80 else text[:77] + "..."
            raise ValueError(f"key {shown!r} is not under {head}")
        return text[len(head):]
