"""End-to-end packet authentication, freshness and the strict decoder, at unit level.

Unit tests of the codec (every kind of forgery is rejected as ``forged``, a valid packet
round-trips), of the runtime (freshness: stale vs late; handler errors become drops), and
of the actuator buffers (never a negative age). The same rules against a live run, probed
by outside Zenoh clients, are in test_adversary.py.

``python tests/test_packet_auth.py`` prints the sign+verify overhead per packet (a
benchmark, never asserted).
"""

from __future__ import annotations

import json
import os
import stat
import time
from collections import Counter
from pathlib import Path
from typing import Any

import msgpack
import numpy as np
import pytest

from rrmpc.agents.vehicle_controller import VehicleController
from rrmpc.plant.actuator_buffer import SOURCE_BUFFERED, SOURCE_FRESH, SOURCE_ZERO, ActuatorBuffer
from rrmpc.wire.auth import TAG_SIZE, KeyRing, edge_senders, generate_keyrings, insecure_requested, write_keyrings
from rrmpc.wire.bus import MemoryBus
from rrmpc.wire.errors import ConfigError, PacketError, Stop
from rrmpc.wire.keys import AUV_CA, AUV_SC, Keys
from rrmpc.wire.messages import AuvCommand, payload_shapes
from rrmpc.wire.packets import DataPacket, decode, decode_control, encode, encode_control, peek
from rrmpc.wire.runtime import RoleRuntime

RUN = "auth-unit"
ROLES = ("plant", "controller/auv", "attacker")
RECEIVERS = {AUV_SC: ("controller/auv",), AUV_CA: ("plant",)}


@pytest.fixture()
def rings() -> dict[str, KeyRing]:
    return generate_keyrings(RUN, ROLES, RECEIVERS)


def _torque(k: int = 3, rows: int = 8) -> DataPacket:
    return DataPacket(RUN, "controller/auv", AUV_CA, k, 0.1 * k, {"F": np.arange(rows * 3.0).reshape(rows, 3)},
                      {"status": "optimal"})


def _decode_ca(raw: bytes, ring: KeyRing) -> DataPacket:
    return decode(raw, run_id=RUN, edge=AUV_CA, expected=payload_shapes(AuvCommand), ring=ring)


# ----------------------------------------------------------------------------- codec
def test_valid_packet_round_trips(rings: dict[str, KeyRing]) -> None:
    raw = encode(_torque(), rings["controller/auv"])
    assert _decode_ca(raw, rings["plant"]) == _torque()
    kind, body = decode_control(encode_control("tick", {"k": 4, "phase": "sense"}, RUN, rings["orchestrator"]),
                                RUN, ring=rings["plant"], sender="orchestrator")
    assert (kind, body) == ("tick", {"k": 4, "phase": "sense"})
    # The orchestrator holds every key: it verifies every role's statuses.
    status = encode_control("ready", {"pid": 1, "zid": "z"}, RUN, rings["attacker"])
    assert decode_control(status, RUN, ring=rings["orchestrator"], sender="attacker")[0] == "ready"


@pytest.mark.parametrize("where", ["first", "middle", "tag"])
def test_flipped_bit_is_forged(rings: dict[str, KeyRing], where: str) -> None:
    raw = bytearray(encode(_torque(), rings["controller/auv"]))
    pos = {"first": 0, "middle": len(raw) // 2, "tag": len(raw) - 1}[where]
    raw[pos] ^= 0x01
    with pytest.raises(PacketError) as info:
        _decode_ca(bytes(raw), rings["plant"])
    assert info.value.code == "forged"


def test_wrong_key_is_forged(rings: dict[str, KeyRing]) -> None:
    other = generate_keyrings(RUN, ROLES, RECEIVERS)  # same run id, same roles: other keys and nonce
    with pytest.raises(PacketError, match="MAC does not verify") as info:
        _decode_ca(encode(_torque(), other["controller/auv"]), rings["plant"])
    assert info.value.code == "forged"


def test_wrong_nonce_is_forged(rings: dict[str, KeyRing]) -> None:
    """The same keys with another run's nonce (a key file reused across runs): rejected."""
    ctrl = rings["controller/auv"]
    old = KeyRing(ctrl.role, RUN, bytes(16), ctrl.signing_key, ctrl.peers, ctrl.edges)
    with pytest.raises(PacketError, match="nonce of another run") as info:
        _decode_ca(encode(_torque(), old), rings["plant"])
    assert info.value.code == "forged"


def test_wrong_sender_is_forged(rings: dict[str, KeyRing]) -> None:
    """The plant signs a torque packet: a valid MAC of a role not allowed on auv/ca."""
    pkt = DataPacket(RUN, "plant", AUV_CA, 3, 0.3, {"F": np.ones((8, 3))})
    with pytest.raises(PacketError) as info:
        decode(encode(pkt, rings["plant"]), run_id=RUN, edge=AUV_CA, ring=rings["plant"])
    assert info.value.code == "forged"
    # A status on another role's key, and a tick signed by a role, are forged too.
    with pytest.raises(PacketError) as info:
        decode_control(encode_control("ready", {"pid": 1, "zid": "z"}, RUN, rings["plant"]), RUN,
                       ring=rings["orchestrator"], sender="attacker")
    assert info.value.code == "forged"
    with pytest.raises(PacketError) as info:
        decode_control(encode_control("stop", {}, RUN, rings["controller/auv"]), RUN, ring=rings["plant"],
                       sender="orchestrator")
    assert info.value.code == "forged"
    # A role whose key the receiver does not hold (the attacker's on a data edge).
    with pytest.raises(PacketError, match="no key of an allowed sender"):
        decode(encode(_torque(), rings["controller/auv"]), run_id=RUN, edge=AUV_SC, ring=rings["plant"])
    with pytest.raises(ValueError):
        encode(_torque(), rings["plant"])  # a ring signs only for its own role


@pytest.mark.parametrize("cut", [1, TAG_SIZE - 1, TAG_SIZE])
def test_truncated_tag_is_forged(rings: dict[str, KeyRing], cut: int) -> None:
    raw = encode(_torque(), rings["controller/auv"])
    with pytest.raises(PacketError) as info:
        _decode_ca(raw[:-cut], rings["plant"])
    assert info.value.code == "forged"
    for short in (b"", b"\x00" * TAG_SIZE):
        with pytest.raises(PacketError) as info:
            _decode_ca(short, rings["plant"])
        assert info.value.code == "forged"


def test_unsigned_packet_is_forged_in_a_secure_run(rings: dict[str, KeyRing]) -> None:
    with pytest.raises(PacketError) as info:
        _decode_ca(encode(_torque()), rings["plant"])
    assert info.value.code == "forged"
    with pytest.raises(PacketError) as info:
        decode_control(encode_control("stop", {"reason": "x"}, RUN), RUN, ring=rings["plant"], sender="orchestrator")
    assert info.value.code == "forged"


def test_mac_is_checked_before_the_schema(rings: dict[str, KeyRing]) -> None:
    """A forged packet that is also malformed is reported as forged, never parsed."""
    garbage = msgpack.packb({"v": 2, "run": RUN, "edge": AUV_CA, "k": 3}) + os.urandom(TAG_SIZE)
    with pytest.raises(PacketError) as info:
        _decode_ca(garbage, rings["plant"])
    assert info.value.code == "forged"


def test_attacker_reads_the_header_without_keys(rings: dict[str, KeyRing]) -> None:
    assert not rings["attacker"].senders_of(AUV_CA) and "controller/auv" not in rings["attacker"].peers
    raw = encode(_torque(k=7), rings["controller/auv"])
    got = peek(raw, run_id=RUN, edge=AUV_CA, authenticated=True, nonce=rings["attacker"].nonce)
    assert (got.edge, got.k) == (AUV_CA, 7)
    with pytest.raises(PacketError, match="nonce of another run"):
        peek(raw, run_id=RUN, edge=AUV_CA, authenticated=True, nonce=bytes(16))
    assert peek(encode(_torque(k=7)), run_id=RUN, edge=AUV_CA, authenticated=False).k == 7


def test_key_rings_hold_only_what_the_role_verifies(rings: dict[str, KeyRing]) -> None:
    assert set(rings["plant"].peers) == {"orchestrator", "controller/auv"}
    assert set(rings["controller/auv"].peers) == {"orchestrator", "plant"}
    assert set(rings["attacker"].peers) == {"orchestrator"}
    assert set(rings["orchestrator"].peers) == set(ROLES)
    assert len({r.nonce for r in rings.values()}) == 1
    assert len({r.signing_key for r in rings.values()}) == len(rings)
    assert edge_senders("veh/2->3", []) == ("controller/veh/2",)
    assert edge_senders("veh/4/ca", []) == ("controller/veh/4",)
    assert edge_senders("veh/4/sc", []) == ("plant",)
    assert edge_senders("di/ca", ["plant", "controller/di", "attacker"]) == ("controller/di",)


def test_key_ring_files_are_private(rings: dict[str, KeyRing], tmp_path: Path) -> None:
    files = write_keyrings(rings, tmp_path / "secrets")
    assert set(files) == set(ROLES)  # the orchestrator's ring never leaves its process
    assert stat.S_IMODE((tmp_path / "secrets").stat().st_mode) == 0o700
    for role, path in files.items():
        assert stat.S_IMODE(path.stat().st_mode) == 0o600
        back = KeyRing.read(path)
        assert back == rings[role]
    path = files["plant"]
    os.chmod(path, 0o644)
    with pytest.raises(ConfigError, match="readable by others"):
        KeyRing.read(path)
    os.chmod(path, 0o600)
    path.write_text("{}")
    with pytest.raises(ConfigError, match="bad key ring"):
        KeyRing.read(path)


def test_insecure_comes_from_the_scenario() -> None:
    from rrmpc.orchestrator.scenarios import load_scenario
    from rrmpc.scenario import scenario_from_dict

    scn = load_scenario("auv-nominal")
    assert insecure_requested(scn) is False
    data = {**scn.data, "security": {"insecure": True}}
    assert insecure_requested(scenario_from_dict(data)) is True


# ----------------------------------------------------------------------------- strict decoder
@pytest.mark.parametrize("shape", [(0, 3), (0,), (8, 0)])
def test_empty_arrays_are_rejected(shape: tuple[int, ...]) -> None:
    pkt = DataPacket(RUN, "controller/auv", AUV_CA, 1, 0.1, {"F": np.zeros(shape)})
    with pytest.raises(PacketError) as info:
        decode(encode(pkt), run_id=RUN, edge=AUV_CA, expected=payload_shapes(AuvCommand))
    assert info.value.code == "shape_mismatch"


def test_future_step_is_rejected_by_every_receiver(rings: dict[str, KeyRing]) -> None:
    """Receivers decode through `RoleRuntime.receive`, whose window has no future step by default."""
    rt, _, _ = _plant_rt(rings)
    raw = encode(_torque(k=6), rings["controller/auv"])
    assert rt.receive(AUV_CA, raw, k_now=5) is None and rt.drops.count(reason="future_step") == 1
    assert rt.receive(AUV_CA, raw, k_now=6) is not None


# ----------------------------------------------------------------------------- runtime
def _plant_rt(rings: dict[str, KeyRing] | None) -> tuple[RoleRuntime, MemoryBus, list[tuple[str, dict[str, Any]]]]:
    bus = MemoryBus()
    rt = RoleRuntime("plant", RUN, bus, ring=rings["plant"] if rings else None)
    statuses: list[tuple[str, dict[str, Any]]] = []
    bus.subscribe(Keys(RUN).status("plant"), lambda _k, p: statuses.append(
        decode_control(p, RUN, ring=rings["orchestrator"] if rings else None, sender="plant")))
    return rt, bus, statuses


def test_stale_and_late_are_told_apart(rings: dict[str, KeyRing]) -> None:
    rt, bus, statuses = _plant_rt(rings)
    ctrl = rings["controller/auv"]
    shapes = payload_shapes(AuvCommand)
    assert rt.receive(AUV_CA, encode(_torque(k=3), ctrl), k_now=3, expected=shapes) is not None
    assert rt.receive(AUV_CA, encode(_torque(k=3), ctrl), k_now=3, expected=shapes) is None  # duplicate
    assert rt.receive(AUV_CA, encode(_torque(k=2), ctrl), k_now=4, expected=shapes) is None  # replay
    assert rt.receive(AUV_CA, encode(_torque(k=5), ctrl), k_now=6, expected=shapes) is None  # deadline miss
    assert rt.receive(AUV_CA, encode(_torque(k=5), ctrl), k_now=6, expected=shapes) is None  # its replay
    assert rt.receive(AUV_CA, encode(_torque(k=7), ctrl), k_now=6, expected=shapes) is None  # future
    assert rt.receive(AUV_CA, encode(_torque(k=6)), k_now=6, expected=shapes) is None  # unsigned
    assert (rt.drops.count(reason="stale"), rt.drops.count(reason="late"), rt.drops.count(reason="future_step"),
            rt.drops.count(reason="forged")) == (3, 1, 1, 1)
    bus.drain()
    codes = Counter(body["code"] for kind, body in statuses if kind == "drop")
    assert codes == {"stale": 3, "late": 1, "future_step": 1, "forged": 1}


def test_handler_errors_become_drops(rings: dict[str, KeyRing]) -> None:
    rt, bus, statuses = _plant_rt(rings)

    def broken(_key: str, _payload: bytes) -> None:
        raise IndexError("boom")

    def stop(_key: str, _payload: bytes) -> None:
        raise Stop("SIGTERM")

    rt.subscribe(rt.keys.rx(AUV_CA), broken)
    bus.publish(rt.keys.rx(AUV_CA), b"x")
    bus.drain()
    assert rt.drops.count(reason="handler_error") == 1
    assert any(kind == "drop" and body["code"] == "handler_error" and "IndexError: boom" in body["reason"]
               for kind, body in statuses)
    rt.subscribe(rt.keys.clock(), stop)
    bus.publish(rt.keys.clock(), b"x")
    with pytest.raises(Stop):
        bus.drain()


def test_forged_clock_stop_does_not_stop_a_node(rings: dict[str, KeyRing]) -> None:
    from rrmpc.wire.runtime import Node

    rt, bus, _ = _plant_rt(rings)
    Node(rt)
    bus.publish(rt.keys.clock(), encode_control("stop", {"reason": "x"}, RUN))
    bus.publish(rt.keys.clock(), encode_control("stop", {"reason": "x"}, RUN, rings["controller/auv"]))
    bus.drain()
    assert not rt.finished and rt.drops.count(reason="forged") == 2
    bus.publish(rt.keys.clock(), encode_control("stop", {"reason": "done"}, RUN, rings["orchestrator"]))
    bus.drain()
    assert rt.finished


# ----------------------------------------------------------------------------- buffers
def test_actuator_buffer_never_applies_a_negative_age() -> None:
    buf = ActuatorBuffer(n_inputs=3)
    buf.receive(4, np.full((5, 3), 4.0))
    buf.receive(6, np.full((5, 3), 6.0))  # stamped in the future when step 5 is actuated
    F, src = buf.command(5)
    assert src == SOURCE_BUFFERED and np.all(F == 4.0)  # row 1 of the sequence of step 4
    F, src = buf.command(6)
    assert src == SOURCE_FRESH and np.all(F == 6.0)
    assert buf.held_steps == 1
    fresh = ActuatorBuffer(n_inputs=3)
    fresh.receive(9, np.ones((5, 3)))
    F, src = fresh.command(2)  # nothing older to fall back on
    assert src == SOURCE_ZERO and np.all(F == 0.0)


def test_vehicle_buffer_never_reads_a_negative_age() -> None:
    from rrmpc.agents.build import vehicle_controller_from_scenario
    from rrmpc.orchestrator.scenarios import load_scenario

    scn = load_scenario("fleet-thesis")
    ctrl: VehicleController = vehicle_controller_from_scenario(scn.data, 2)
    j = ctrl.neighbours[0]
    L = ctrl.N + ctrl.n_a + 1
    old = np.tile([[1.0, 0.0]], (L, 1))
    new = np.tile([[9.0, 0.0]], (L, 1))
    assert ctrl.receive(j, 3, old) and ctrl.receive(j, 10, new)
    assert np.all(ctrl.assumed(j, 5)[:, 0] == 1.0)  # held: the sequence of step 3 at age 2
    assert np.all(ctrl.assumed(j, 11)[:, 0] == 9.0)
    lone = vehicle_controller_from_scenario(scn.data, 2)
    assert lone.receive(j, 10, new)
    assert np.all(lone.assumed(j, 5) == 0.0)  # Remark 5: as if nothing had arrived


# ----------------------------------------------------------------------------- benchmark
def bench_packet_auth(n: int = 20000) -> dict[str, dict[str, float]]:
    """Sign + verify cost per packet (µs, p50/p99) on real packet sizes; reported, never asserted.

    Parameters
    ----------
    n : int
        Repetitions per packet kind.

    Returns
    -------
    dict
        Packet kind -> ``{"bytes", "sign_verify_us_p50", "sign_verify_us_p99", "codec_us_p50"}``.
    """
    rings = generate_keyrings(RUN, ROLES, RECEIVERS)
    kinds = {
        "auv/ca (F 10x3)": (_torque(rows=10), "controller/auv", AUV_CA),
        "auv/sc (x 6)": (DataPacket(RUN, "plant", AUV_SC, 3, 0.3, {"x": np.ones(6)}), "plant", AUV_SC),
        "veh/1->2 (x 14x2)": (DataPacket(RUN, "controller/veh/1", "veh/1->2", 3, 0.3, {"x": np.ones((14, 2))}),
                              None, "veh/1->2"),
    }
    out: dict[str, dict[str, float]] = {}
    for name, (pkt, signer, edge) in kinds.items():
        ring = rings[signer] if signer else KeyRing(pkt.sender, RUN, rings["plant"].nonce, os.urandom(32))
        verifier = rings["plant"] if edge == AUV_CA else rings["controller/auv"]
        if signer is None:
            verifier = KeyRing("controller/veh/2", RUN, ring.nonce, os.urandom(32), {pkt.sender: ring.signing_key},
                               {edge: (pkt.sender,)})
        body = encode(pkt)
        auth, codec = np.empty(n), np.empty(n)
        for i in range(n):
            t0 = time.perf_counter()
            tagged = ring.sign(body)
            verifier.open(tagged, (pkt.sender,), edge)
            t1 = time.perf_counter()
            decode(encode(pkt, ring), run_id=RUN, edge=edge, ring=verifier)
            t2 = time.perf_counter()
            auth[i], codec[i] = t1 - t0, t2 - t1
        out[name] = {"bytes": len(body) + TAG_SIZE, "sign_verify_us_p50": float(np.percentile(auth, 50) * 1e6),
                     "sign_verify_us_p99": float(np.percentile(auth, 99) * 1e6),
                     "codec_us_p50": float(np.percentile(codec, 50) * 1e6)}
    return out


if __name__ == "__main__":
    print(json.dumps(bench_packet_auth(), indent=1))
