"""A role's status messages in batches, and its packet reports held in realtime.

The framing (`encode_status_batch` / `split_status_batch`) is checked on its own and at the
orchestrator (`Conductor.on_status`: every message of a batch verified and booked on its
own; a "reports" message report by report). The role side runs a real `RoleRuntime.serve`
over Zenoh on loopback: a burst of inbound packets answered by one payload, nothing lost or
reordered; in realtime the packet reports held together are one message, and they wait for
the next other status, for a tick of a later step, or for their hold time, never longer.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator
from typing import Any

import msgpack
import pytest

from rrmpc.orchestrator.conductor import Conductor
from rrmpc.orchestrator.scenarios import load_scenario
from rrmpc.orchestrator.status import report_items
from rrmpc.orchestrator.system import system_of
from rrmpc.wire.auth import generate_keyrings
from rrmpc.wire.bus import MemoryBus, ZenohBus
from rrmpc.wire.errors import PacketError
from rrmpc.wire.keys import AUV_CA, AUV_SC, ROLE_ATTACKER, ROLE_CONTROLLER_AUV, ROLE_PLANT, Keys
from rrmpc.wire.packets import (
    MAX_STATUS_BATCH,
    decode_control,
    encode_control,
    encode_status_batch,
    split_status_batch,
)
from rrmpc.wire.runtime import MAX_REPORTS, REPORTS, Node, RoleRuntime
from rrmpc.wire.session import free_tcp_endpoint, zenoh_config

RUN = "batch-test"


# ----------------------------------------------------------------------------- framing
def test_a_batch_splits_into_its_messages_in_order_and_one_message_is_itself() -> None:
    msgs = [encode_control("received", {"edge": AUV_SC, "k": k}, RUN) for k in range(5)]
    assert encode_status_batch(msgs[:1]) == msgs[0]
    assert split_status_batch(msgs[0]) == [msgs[0]]
    assert split_status_batch(encode_status_batch(msgs)) == msgs
    with pytest.raises(ValueError, match="1..256"):
        encode_status_batch([])


@pytest.mark.parametrize("payload", [
    msgpack.packb([1, 2], use_bin_type=True),  # not byte strings
    msgpack.packb([], use_bin_type=True),  # empty
    msgpack.packb([b"x"] * (MAX_STATUS_BATCH + 1), use_bin_type=True),  # too many
    msgpack.packb(["text"], use_bin_type=True),  # strings, not bytes
    b"\x92\xc4",  # truncated
])
def test_a_malformed_batch_is_one_bad_batch_error(payload: bytes) -> None:
    with pytest.raises(PacketError) as exc:
        split_status_batch(payload)
    assert exc.value.code == "bad_batch"


def _auv_conductor() -> tuple[Conductor, MemoryBus, Keys, dict[str, Any]]:
    scn = load_scenario("auv-nominal")
    system = system_of(scn)
    layout = system.layout(scn)
    rings = generate_keyrings(RUN, layout.roles, layout.receivers)
    bus, keys = MemoryBus(), Keys(RUN)
    return Conductor(keys, bus, layout, system.sink(scn), 10, ring=rings["orchestrator"]), bus, keys, rings


def test_the_orchestrator_books_every_message_of_a_batch_and_drops_a_forged_one_alone() -> None:
    conductor, bus, keys, rings = _auv_conductor()
    own, other = rings[ROLE_ATTACKER], rings[ROLE_PLANT]
    batch = [encode_control("decision", {"edge": AUV_SC, "k": 1, "forwarded": True}, RUN, own),
             encode_control("decision", {"edge": AUV_CA, "k": 1, "forwarded": False}, RUN, other),  # not its key
             encode_control("decision", {"edge": AUV_CA, "k": 2, "forwarded": True}, RUN, own)]
    bus.publish(keys.status(ROLE_ATTACKER), encode_status_batch(batch))
    bus.publish(keys.status(ROLE_ATTACKER), msgpack.packb([1], use_bin_type=True))
    bus.drain()
    assert conductor.book.decisions == {(AUV_SC, 1): True, (AUV_CA, 2): True}
    assert conductor.drops_by_code() == {"bad_batch": 1, "forged": 1}


def test_the_orchestrator_books_each_report_of_a_reports_message_and_drops_a_bad_one_alone() -> None:
    conductor, bus, keys, rings = _auv_conductor()
    items = [["decision", {"edge": AUV_SC, "k": 1, "forwarded": True, "action": "forward"}],
             ["decision", {"edge": AUV_CA, "k": 1, "forwarded": "yes"}],  # not a bool: this one dropped
             ["decision", {"edge": AUV_CA, "k": 2, "forwarded": False, "action": "drop"}],
             ["received", {"edge": AUV_SC, "k": 2}]]
    bus.publish(keys.status(ROLE_ATTACKER), encode_control(REPORTS, {"items": items}, RUN, rings[ROLE_ATTACKER]))
    bus.drain()
    assert conductor.book.decisions == {(AUV_SC, 1): True, (AUV_CA, 2): False}
    assert conductor.book.actions == {(AUV_SC, 1): "forward", (AUV_CA, 2): "drop"}
    assert conductor.book.received == {(AUV_SC, 2, ROLE_ATTACKER)}
    assert conductor.drops_by_code() == {"bad_status": 1}
    assert (conductor.status_messages, conductor.packet_reports) == (1, 4)


@pytest.mark.parametrize("body", [
    {"items": [["decision", {"edge": AUV_SC, "k": 1, "forwarded": True}]]},  # one report goes alone
    {"items": [["received", {"edge": AUV_SC, "k": 1}]] * (MAX_REPORTS + 1)},  # too many
    {"items": [["phase_done", {"k": 1}], ["received", {"edge": AUV_SC, "k": 1}]]},  # not a packet report
    {"items": [["received"], ["received", {"edge": AUV_SC, "k": 1}]]},  # not a pair
    {"items": [["received", [1]], ["received", {"edge": AUV_SC, "k": 1}]]},  # not a map
    {"items": "received"},
    {"items": [["received", {"edge": AUV_SC, "k": 1}]] * 2, "extra": 1},
])
def test_a_malformed_reports_message_is_one_drop_and_books_nothing(body: dict[str, Any]) -> None:
    conductor, bus, keys, rings = _auv_conductor()
    bus.publish(keys.status(ROLE_ATTACKER), encode_control(REPORTS, body, RUN, rings[ROLE_ATTACKER]))
    bus.drain()
    assert not conductor.book.received and not conductor.book.decisions
    assert conductor.drops_by_code() == {"bad_status": 1}


# ----------------------------------------------------------------------------- the role side, over Zenoh
class _Probe(Node):
    """A role that reports every packet on ``probe/in`` and, for ``b"status"``, sends a status too."""

    def __init__(self, rt: RoleRuntime, handle_s: float) -> None:
        super().__init__(rt)
        self.handle_s = handle_s
        self.n = 0
        rt.subscribe(f"{rt.keys.prefix}/probe/in", self.on_packet)

    def on_packet(self, _key: str, payload: bytes) -> None:
        time.sleep(self.handle_s)  # a busy handler: the burst queues behind it
        if payload == b"stop":
            self.rt.finished = True
            return
        if payload == b"status":
            self.rt.status("phase_done", k=self.n, phase="sense", sent={})
            return
        self.rt.packet_report("received", edge=AUV_SC, k=int(payload))
        self.n += 1

    def on_tick(self, k: int, phase: str) -> None:
        pass


class _Wire:
    """A router with a listener on every status, and a role serving beside it on a thread."""

    def __init__(self, hold_s: float | None, handle_s: float = 0.0) -> None:
        endpoint = free_tcp_endpoint()
        self.keys = Keys(RUN)
        self.router = ZenohBus(zenoh_config(mode="router", listen=[endpoint]), connect_timeout_s=0.0)
        self.payloads: list[tuple[float, list[tuple[str, dict[str, Any]]]]] = []
        self.lock = threading.Lock()
        self.listener = self.router.session.declare_subscriber(self.keys.status_all(), self._heard)
        self.rt = RoleRuntime(ROLE_CONTROLLER_AUV, RUN, ZenohBus(zenoh_config(mode="client", connect=[endpoint])))
        self.rt.packet_report_hold_s = hold_s
        self.node = _Probe(self.rt, handle_s)
        self.pub = self.router.session.declare_publisher(f"{self.keys.prefix}/probe/in")
        time.sleep(0.5)  # the role's subscriptions reach the router
        self.thread = threading.Thread(target=self.rt.serve, daemon=True)
        self.thread.start()

    def _heard(self, sample: Any) -> None:
        parts = split_status_batch(sample.payload.to_bytes())
        with self.lock:
            self.payloads.append((time.monotonic(), [decode_control(p, RUN) for p in parts]))

    def send(self, *payloads: bytes) -> None:
        for payload in payloads:
            self.pub.put(payload)

    def tick(self, k: int) -> None:
        self.router.session.put(self.keys.clock(), encode_control("tick", {"k": k, "phase": "sense"}, RUN))

    def heard(self) -> list[tuple[str, dict[str, Any]]]:
        """Every status heard, in order, a "reports" message's reports one by one."""
        with self.lock:
            return [r for _, batch in self.payloads for kind, body in batch
                    for r in (report_items(body) if kind == REPORTS else [(kind, body)])]

    def wait_for(self, n: int, timeout_s: float = 10.0) -> list[tuple[str, dict[str, Any]]]:
        end = time.monotonic() + timeout_s
        while len(self.heard()) < n and time.monotonic() < end:
            time.sleep(0.01)
        return self.heard()

    def close(self) -> None:
        self.send(b"stop")
        self.thread.join(timeout=10)
        self.rt.bus.close()  # type: ignore[attr-defined]
        self.router.close()


@pytest.fixture
def wire(request: pytest.FixtureRequest) -> Iterator[_Wire]:
    w = _Wire(*request.param)
    try:
        yield w
    finally:
        w.close()


@pytest.mark.parametrize("wire", [(None, 0.005)], indirect=True)
def test_a_burst_of_packets_is_answered_in_fewer_payloads_nothing_lost_or_reordered(wire: _Wire) -> None:
    wire.send(*(str(k).encode() for k in range(40)))
    heard = wire.wait_for(40)
    assert [(kind, body["k"]) for kind, body in heard] == [("received", k) for k in range(40)]
    assert len(wire.payloads) <= 20  # the burst queued behind a 5 ms handler: batched


@pytest.mark.parametrize("wire", [(30.0,)], indirect=True)
def test_realtime_reports_wait_for_the_next_status_or_a_later_steps_tick(wire: _Wire) -> None:
    wire.send(b"1", b"2")
    time.sleep(0.5)
    assert wire.heard() == []  # held: no other status, no later tick, 30 s to go
    wire.send(b"status")  # the next status takes them along, in order, in one payload
    heard = wire.wait_for(3)
    assert [(kind, body["k"]) for kind, body in heard] == [("received", 1), ("received", 2), ("phase_done", 2)]
    assert len(wire.payloads) == 1
    assert [kind for kind, _ in wire.payloads[0][1]] == [REPORTS, "phase_done"]  # both receipts: one message
    wire.send(b"3", b"4")
    wire.tick(3)  # not later than step 3: they stay
    time.sleep(0.5)
    assert len(wire.heard()) == 3
    wire.tick(4)  # step 4 has begun: the report of step 3 (and 4 with it) goes
    heard = wire.wait_for(5)
    assert [(kind, body["k"]) for kind, body in heard[3:]] == [("received", 3), ("received", 4)]


@pytest.mark.parametrize("wire", [(30.0,)], indirect=True)
def test_realtime_reports_beyond_one_messages_share_go_in_several_in_order(wire: _Wire) -> None:
    n = MAX_REPORTS + 44
    wire.send(*(str(k).encode() for k in range(n)), b"status")
    heard = wire.wait_for(n + 1)
    assert [(kind, body["k"]) for kind, body in heard] == [("received", k) for k in range(n)] + [("phase_done", n)]
    messages = [(kind, len(body.get("items", ()))) for _, batch in wire.payloads for kind, body in batch]
    assert messages == [(REPORTS, MAX_REPORTS), (REPORTS, 44), ("phase_done", 0)]


@pytest.mark.parametrize("wire", [(0.3,)], indirect=True)
def test_realtime_reports_wait_no_longer_than_their_hold(wire: _Wire) -> None:
    sent = time.monotonic()
    wire.send(b"7")
    heard = wire.wait_for(1)
    assert [(kind, body["k"]) for kind, body in heard] == [("received", 7)]
    assert wire.payloads[0][0] - sent >= 0.3 - 0.02  # not before its hold ran out (clock granularity)


@pytest.mark.parametrize("wire", [(None,)], indirect=True)
def test_lockstep_reports_go_at_once(wire: _Wire) -> None:
    wire.send(b"5")
    heard = wire.wait_for(1, timeout_s=5.0)
    assert [(kind, body["k"]) for kind, body in heard] == [("received", 5)]
