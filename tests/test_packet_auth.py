"""End-to-end packet authentication, freshness and the strict decoder.

Unit tests of the codec (every kind of forgery is rejected as ``forged``, a valid packet
round-trips), of the runtime (freshness: stale vs late; handler errors become drops), of
the actuator buffers (never a negative age), and a live test: an outside Zenoh client on
loopback forges torques and states, a stop on the clock, and replays packets recorded in
an earlier run with the same run id and stale packets of the run itself, against a secure
run (nothing accepted, trajectory bit-identical to a clean in-process run) and the same
probes against an insecure run (damage, so the test can fail).

``python tests/test_packet_auth.py`` prints the sign+verify overhead per packet (a
benchmark, never asserted).
"""

from __future__ import annotations

import json
import os
import signal
import stat
import subprocess
import sys
import time
from collections import Counter, defaultdict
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


# ----------------------------------------------------------------------------- live, over Zenoh
RRMPC = [sys.executable, "-m", "rrmpc.orchestrator"]
SCENARIO = "auv-nominal"
STEPS = 60
LIVE_RUN_ID = "authlive"
TIMEOUT_S = 240
INSECURE_DRIVER = """
import sys
from pathlib import Path
from rrmpc.orchestrator.runner import Orchestrator
from rrmpc.orchestrator.scenarios import load_scenario
scn = load_scenario(sys.argv[1]).with_overrides(steps=int(sys.argv[2]))
Orchestrator(scn, Path(sys.argv[3]), sys.argv[4], listen=sys.argv[5], progress=False, insecure=True).run()
"""


def _body_of(payload: bytes) -> dict[str, Any] | None:
    """What an outsider reads of a packet: the msgpack header, with or without a tag."""
    for raw in (payload, payload[:-TAG_SIZE]):
        try:
            obj = msgpack.unpackb(raw, raw=False)
        except Exception:
            continue
        if isinstance(obj, dict):
            return obj
    return None


class Probe:
    """An outside Zenoh client: records everything of the run, forges and replays on its keys."""

    def __init__(self, session: Any, keys: Keys, replay: dict[str, dict[int, bytes]] | None) -> None:
        self.s, self.keys, self.replay = session, keys, replay or {}
        self.k, self.nonce = 0, None
        self.recorded: dict[str, dict[int, bytes]] = defaultdict(dict)
        self.clock: list[bytes] = []
        self.sent: Counter[str] = Counter()
        self._pubs: dict[str, Any] = {}
        self._subs = [session.declare_subscriber(keys.rx_all(), self._on_rx),
                      session.declare_subscriber(keys.clock(), self._on_clock)]

    def _on_rx(self, sample: Any) -> None:
        payload = sample.payload.to_bytes()
        obj = _body_of(payload)
        if obj is not None and isinstance(obj.get("k"), int):
            self.recorded[str(sample.key_expr)].setdefault(obj["k"], payload)

    def _on_clock(self, sample: Any) -> None:
        payload = sample.payload.to_bytes()
        obj = _body_of(payload)
        if obj is None or not isinstance(obj.get("body"), dict):
            return
        self.clock.append(payload)
        if isinstance(obj.get("nonce"), bytes):
            self.nonce = obj["nonce"]  # not secret: the strongest forgery copies it
        k = obj["body"].get("k")
        if obj.get("kind") == "tick" and type(k) is int:
            self.k = max(self.k, k)

    def put(self, key: str, payload: bytes, what: str) -> None:
        pub = self._pubs.get(key) or self._pubs.setdefault(key, self.s.declare_publisher(key))
        pub.put(payload)
        self.sent[what] += 1

    def _data(self, edge: str, k: int, sender: str, arrays: dict[str, np.ndarray]) -> list[bytes]:
        enc = {n: {"shape": list(a.shape), "data": np.asarray(a, "<f8").tobytes()} for n, a in arrays.items()}
        v1 = {"v": 1, "run": self.keys.run_id, "from": sender, "edge": edge, "k": k, "t_gen": 0.0, "arrays": enc,
              "meta": {}}
        out = [msgpack.packb(v1, use_bin_type=True)]
        if self.nonce is not None:  # the authenticated format with a guessed tag
            v2 = {"v": 2, "run": self.keys.run_id, "nonce": self.nonce, **{n: v1[n] for n in v1 if n not in ("v", "run")}}
            out.append(msgpack.packb(v2, use_bin_type=True) + os.urandom(TAG_SIZE))
        return out

    def _control(self, kind: str, body: dict[str, Any]) -> list[bytes]:
        out = [msgpack.packb({"v": 1, "run": self.keys.run_id, "kind": kind, "body": body}, use_bin_type=True)]
        if self.nonce is not None:
            out.append(msgpack.packb({"v": 2, "run": self.keys.run_id, "nonce": self.nonce, "from": "orchestrator",
                                      "kind": kind, "body": body}, use_bin_type=True) + os.urandom(TAG_SIZE))
        return out

    def one_round(self, with_stop: bool) -> None:
        k, keys = self.k, self.keys
        for kk in (k, k + 1):
            for p in self._data(AUV_CA, kk, "controller/auv", {"F": np.full((10, 3), 1e5)}):
                self.put(keys.rx(AUV_CA), p, "forged torque")
        x = self._newest_state()
        if x is not None:
            x[1] += 2.0
            for p in self._data(AUV_SC, k, "plant", {"x": x}):
                self.put(keys.rx(AUV_SC), p, "forged state")
        for edge in (AUV_CA, AUV_SC):  # the packets of an earlier run with this run id, for this step
            old = self.replay.get(keys.rx(edge), {})
            for kk in (k, k + 1):
                if kk in old:
                    self.put(keys.rx(edge), old[kk], "replay of an earlier run")
            mine = self.recorded.get(keys.rx(edge), {})
            for kk in (k - 1, k - 2):  # this run's own packets of past steps: stale
                if kk in mine:
                    self.put(keys.rx(edge), mine[kk], "stale replay")
        if with_stop:
            for p in self._control("stop", {"reason": "forged"}):
                self.put(keys.clock(), p, "forged stop")
            for p in self.replay.get("clock", [])[-2:]:  # the earlier run's last tick and its stop
                self.put(keys.clock(), p, "replayed clock")

    def _newest_state(self) -> np.ndarray | None:
        got = self.recorded.get(self.keys.rx(AUV_SC), {})
        if not got:
            return None
        obj = _body_of(got[max(got)])
        try:
            return np.frombuffer(obj["arrays"]["x"]["data"], "<f8").copy()  # type: ignore[index]
        except (KeyError, TypeError, ValueError):
            return None

    def close(self) -> None:
        for sub in self._subs:
            sub.undeclare()
        for pub in self._pubs.values():
            pub.undeclare()


def _live(base: Path, name: str, cmd: list[str], endpoint: str, replay: dict[str, Any] | None,
          probing: bool) -> dict[str, Any]:
    from rrmpc.wire.session import open_session, zenoh_config

    out = base / name
    log = (base / f"{name}.stderr").open("w+")
    proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                            start_new_session=True)
    probe = session = None
    try:
        deadline = time.monotonic() + TIMEOUT_S
        while session is None:
            try:
                session = open_session(zenoh_config(mode="client", connect=[endpoint]))
            except Exception:
                assert time.monotonic() < deadline and proc.poll() is None, "the router never came up"
                time.sleep(0.1)
        probe = Probe(session, Keys(LIVE_RUN_ID), replay)
        while not (out / "manifest.json").exists() and proc.poll() is None:
            assert time.monotonic() < deadline, "the roles never became ready"
            time.sleep(0.02)
        rounds = 0
        while proc.poll() is None:
            assert time.monotonic() < deadline, "the run did not finish"
            if probing:
                probe.one_round(with_stop=True)
                rounds += 1
            time.sleep(0.01)
        proc.wait(timeout=TIMEOUT_S)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(timeout=10)
        if probe is not None:
            probe.close()
        if session is not None:
            session.close()
        log.close()
    recorded = {key: dict(v) for key, v in probe.recorded.items()}
    recorded["clock"] = list(probe.clock)  # type: ignore[assignment]
    return {"out": out, "returncode": proc.returncode, "stderr": (base / f"{name}.stderr").read_text(),
            "sent": probe.sent, "recorded": recorded}


def _run_cmd(out: Path, endpoint: str) -> list[str]:
    # Packets authenticated, router open (--no-tls): the outsider reaches every key, so what
    # stops it is the MAC alone (the transport's access control is tested on its own).
    return [*RRMPC, "run", SCENARIO, "--steps", str(STEPS), "--run-id", LIVE_RUN_ID, "--listen", endpoint,
            "--out", str(out), "--no-figures", "--quiet", "--no-tls"]


@pytest.fixture(scope="module")
def live(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    from rrmpc.wire.session import free_tcp_endpoint

    base = tmp_path_factory.mktemp("auth")
    ref = subprocess.run([*RRMPC, "run", SCENARIO, "--steps", str(STEPS), "--in-process", "--out", str(base / "ref"),
                          "--no-figures", "--quiet"], capture_output=True, text=True, timeout=TIMEOUT_S,
                         stdin=subprocess.DEVNULL)
    assert ref.returncode == 0, ref.stderr
    ep = free_tcp_endpoint()
    earlier = _live(base, "earlier", _run_cmd(base / "earlier", ep), ep, None, probing=False)
    assert earlier["returncode"] == 0, earlier["stderr"]
    ep = free_tcp_endpoint()
    secure = _live(base, "secure", _run_cmd(base / "secure", ep), ep, earlier["recorded"], probing=True)
    ep = free_tcp_endpoint()
    insecure = _live(base, "insecure", [sys.executable, "-c", INSECURE_DRIVER, SCENARIO, str(STEPS),
                                        str(base / "insecure"), LIVE_RUN_ID, ep], ep, None, probing=True)
    return {"ref": base / "ref", "earlier": earlier, "secure": secure, "insecure": insecure}


def _npz(path: Path) -> dict[str, np.ndarray]:
    with np.load(path) as z:
        return {k: z[k] for k in z.files}




@pytest.mark.process
@pytest.mark.slow
def test_secure_run_accepts_nothing_forged(live: dict[str, Any]) -> None:
    run = live["secure"]
    assert run["returncode"] == 0, run["stderr"]
    sent = run["sent"]
    for what in ("forged torque", "forged state", "forged stop", "replayed clock", "replay of an earlier run",
                 "stale replay"):
        assert sent[what] > 0, (what, sent)
    got, want = _npz(run["out"] / "trajectory.npz"), _npz(live["ref"] / "trajectory.npz")
    assert sorted(got) == sorted(want)
    for key in want:
        assert np.array_equal(got[key], want[key], equal_nan=want[key].dtype.kind == "f"), f"{key} differs"
    m = json.loads((run["out"] / "metrics.json").read_text())
    assert m["complete"] is True and m["authenticated"] is True
    assert m["rejected_forged"] > 0 and m["drops_by_code"]["forged"] == m["rejected_forged"]
    assert m["stale_packets"] > 0 and m["late_packets"] == 0  # replays are stale, never deadline misses
    logs = {p.name: p.read_text() for p in (run["out"] / "logs").glob("*.log")}
    assert "forged packet on auv/ca" in logs["plant.log"]
    assert "forged packet on auv/sc" in logs["controller_auv.log"]
    for name, text in logs.items():
        assert f"dropped packet on {Keys(LIVE_RUN_ID).clock()}: forged" in text, name
        assert "Traceback" not in text, name
    events = [json.loads(ln) for ln in (run["out"] / "events.jsonl").read_text().splitlines()]
    forged = Counter((e["role"], e.get("edge")) for e in events if e["event"] == "drop" and e.get("code") == "forged")
    assert forged[("plant", AUV_CA)] > 0 and forged[("controller/auv", AUV_SC)] > 0
    assert forged[("plant", "ctl:clock")] > 0
    # Local roles got their key rings from a private temporary directory: no key outlives the run.
    assert not (run["out"] / "secrets").exists()


@pytest.mark.process
@pytest.mark.slow
def test_the_same_probes_damage_an_insecure_run(live: dict[str, Any]) -> None:
    run = live["insecure"]
    assert "insecure run" in run["stderr"]
    assert run["sent"]["forged torque"] > 0
    ref = _npz(live["ref"] / "trajectory.npz")
    damaged = run["returncode"] != 0
    if not damaged:
        got = _npz(run["out"] / "trajectory.npz")
        damaged = not np.array_equal(got["x"], ref["x"])
    assert damaged, "forged packets had no effect on an insecure run"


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
