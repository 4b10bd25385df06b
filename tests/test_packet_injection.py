"""Garbage injected on every key of a live distributed run is dropped, counted and logged.

A real lockstep run (three role processes over Zenoh, `rrmpc run ... --listen EP --run-id
inj1`) is flooded, from the moment every role is ready until it ends, by an outside Zenoh
client that publishes malformed and non-finite packets on

* the tx and rx keys of both AUV edges (a tx packet reaches the attacker proxy, an rx
  packet reaches the receiver directly): random bytes, an empty payload, truncated
  msgpack, a map with missing fields, a valid-looking packet stamped for the current
  step with a NaN in its array, a wrong shape, an extra or missing array, the wrong run id,
  the wrong edge, a wrong schema version, a non-finite t_gen or meta, a step far in the
  future, a negative / float / string step, an oversized payload;
* tx/rx keys of edges that do not exist;
* the clock key (garbage ticks: random bytes, wrong run id, a tick without k, with a
  string / negative / float / bool k, with an unknown phase, a malformed stop);
* the status keys of the real roles and of an unknown role (malformed phase_done,
  decision, received, drop, ready messages, unknown kinds), and liveliness tokens with
  an invalid role name.

Every injected payload is invalid by construction (checked below before it is sent); the
run is authenticated (the default), so every payload that reaches a receiver or the
orchestrator fails its MAC first and is dropped as forged before any schema check (the
schema reasons are asserted where no MAC is checked: the attacker proxy's header read, and
the codec's unit tests); well-formed forgeries are the subject of test_adversary.py.
Then the run must complete, be bit-identical to a clean in-process run of the same scenario,
seed and steps, count the drops, log them, and contain no traceback.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path
from typing import Any

import msgpack
import numpy as np
import pytest
import zenoh

from rrmpc.wire.errors import PacketError
from rrmpc.wire.keys import AUV_CA, AUV_SC, Keys
from rrmpc.wire.packets import decode, decode_control
from rrmpc.wire.session import free_tcp_endpoint, open_session, zenoh_config

pytestmark = [pytest.mark.process]

RRMPC = [sys.executable, "-m", "rrmpc.orchestrator"]
TIMEOUT_S = 180
SCENARIO = "auv-short-dos"
STEPS = 150
RUN_ID = "inj1"
KEYS = Keys(RUN_ID)
GOOD_ARRAYS = {AUV_CA: {"F": np.ones((8, 3))}, AUV_SC: {"x": np.ones(6)}}
EXPECTED = {AUV_CA: {"F": (None, 3)}, AUV_SC: {"x": (6,)}}
ROLES = ("plant", "controller/auv", "attacker")


# ----------------------------------------------------------------------------- garbage
def _raw(obj: Any) -> bytes:
    return msgpack.packb(obj, use_bin_type=True)


def _packet(p_edge: str, p_k: Any, p_arrays: dict[str, np.ndarray], **override: Any) -> bytes:
    """A packet exactly as wire.packets.encode would write it, with fields overridden."""
    obj = {
        "v": 1, "run": RUN_ID, "from": "intruder", "edge": p_edge, "k": p_k, "t_gen": 0.0,
        "arrays": {n: {"shape": list(a.shape), "data": np.asarray(a, dtype="<f8").tobytes()}
                   for n, a in p_arrays.items()},
        "meta": {},
    }
    obj.update(override)
    return _raw(obj)


def data_garbage(edge: str, k: int, rng: np.random.Generator) -> list[bytes]:
    """Invalid packets for `edge`, the dangerous ones stamped for the current step k."""
    good = GOOD_ARRAYS[edge]
    name = next(iter(good))
    nan = {name: good[name].copy()}
    nan[name].flat[1] = np.nan
    inf = {name: good[name].copy()}
    inf[name].flat[0] = -np.inf
    wrong_shape = {AUV_CA: {"F": np.ones((8, 2))}, AUV_SC: {"x": np.ones(5)}}[edge]
    other_edge = AUV_SC if edge == AUV_CA else AUV_CA
    return [
        rng.bytes(int(rng.integers(1, 200))),
        b"",
        b"\xc1",  # never used in msgpack
        _raw({"v": 1, "run": RUN_ID, "k": k})[:-1],  # truncated
        _raw([1, 2, 3]),
        _raw({"v": 1, "run": RUN_ID, "edge": edge, "k": k}),  # missing fields
        _packet(edge, k, nan),
        _packet(edge, k + 1, nan),
        _packet(edge, k, inf),
        _packet(edge, k, wrong_shape),
        _packet(edge, k, {**good, "extra": np.ones(2)}),
        _packet(edge, k, {}),
        _packet(edge, k, good, run="other-run"),
        _packet(edge, k, good, edge=other_edge),
        _packet(edge, k, good, v=2),
        _packet(edge, k, good, t_gen=float("nan")),
        _packet(edge, k, good, meta={"m": float("inf")}),
        _packet(edge, k, good, extra_field=1),
        _packet(edge, 10**9, good),  # far future
        _packet(edge, 2**60, good),
        _packet(edge, -1, good),
        _packet(edge, float(k), good),
        _packet(edge, str(k), good),
        _packet(edge, True, good),
        _packet(edge, k, good, arrays={name: {"shape": list(good[name].shape), "data": b"short"}}),
        _packet(edge, k, good, arrays={name: {"shape": [10**9], "data": b""}}),
    ]


def _control(kind: str, body: Any, run: str = RUN_ID) -> bytes:
    return _raw({"v": 1, "run": run, "kind": kind, "body": body})


def clock_garbage(k: int, rng: np.random.Generator) -> list[bytes]:
    return [
        rng.bytes(int(rng.integers(1, 100))),
        _raw({"v": 1}),
        _control("tick", {"k": k + 1, "phase": "sense"}, run="other-run"),
        _raw({"v": 1, "run": RUN_ID, "kind": "tick", "body": {"k": float("nan"), "phase": "sense"}}),
        _control("tick", [k, "sense"]),
        _control("tick", {}),
        _control("tick", {"phase": "sense"}),
        _control("tick", {"k": str(k + 1), "phase": "sense"}),
        _control("tick", {"k": -1, "phase": "actuate"}),
        _control("tick", {"k": float(k + 1), "phase": "control"}),
        _control("tick", {"k": True, "phase": "sense"}),
        _control("tick", {"k": 10**9, "phase": "warp"}),
        _control("tick", {"k": k + 1, "phase": "sense", "extra": 1}),
        _control("stop", {"reason": 3}),
        _control("stop", {"reason": "x", "now": True}),
        _control("no such kind!", {}),
    ]


def status_garbage(k: int, rng: np.random.Generator) -> list[bytes]:
    return [
        rng.bytes(int(rng.integers(1, 100))),
        _raw({"v": 1, "run": RUN_ID}),
        _control("phase_done", {"k": k, "phase": "sense", "sent": {}}, run="other-run"),
        _control("phase_done", {}),
        _control("phase_done", {"k": "x", "phase": "sense", "sent": {}}),
        _control("phase_done", {"k": k, "phase": "warp", "sent": {}}),
        _control("phase_done", {"k": k, "phase": "sense", "sent": [1]}),
        _control("phase_done", {"k": k, "phase": "sense", "sent": {"auv/xx": True}}),
        _control("phase_done", {"k": k, "phase": "actuate", "sent": {}, "record": {"F_applied": [1.0]}}),
        _control("phase_done", {"k": k, "phase": "control", "sent": {AUV_CA: True}, "control": {"status": "?"}}),
        _control("decision", {"edge": AUV_CA}),
        _control("decision", {"edge": "auv/xx", "k": k, "forwarded": True}),
        _control("decision", {"edge": AUV_CA, "k": k, "forwarded": "yes"}),
        _control("received", {}),
        _control("received", {"edge": AUV_SC, "k": -3}),
        _control("drop", {"role": "x", "reason": "r"}),
        _control("drop", {"edge": AUV_CA, "reason": b"bytes"}),
        _control("ready", {"pid": "1"}),
        _control("error", {"message": 7}),
        _control("no-such-kind", {}),
    ]


def assert_invalid_data(edge: str, payload: bytes) -> None:
    """Self-check: the receivers' own decode rejects the payload, whatever the current step
    of the run (only the far-future packets need the step window to be rejected)."""
    try:
        decode(payload, run_id=RUN_ID, edge=edge, expected=EXPECTED[edge], k_now=None)
    except PacketError:
        return
    with pytest.raises(PacketError) as info:
        decode(payload, run_id=RUN_ID, edge=edge, expected=EXPECTED[edge], k_now=STEPS,
               max_past_steps=0, max_future_steps=1)
    assert info.value.code == "future_step"


# ----------------------------------------------------------------------------- the run
def _kill_group(proc: subprocess.Popen[Any]) -> None:
    if proc.poll() is None:
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        proc.wait(timeout=10)


def _open_client(endpoint: str, deadline: float) -> zenoh.Session:
    while True:
        try:
            return open_session(zenoh_config(mode="client", connect=[endpoint]))
        except Exception:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.1)


class Injector:
    """Publishes garbage on every key until told to stop; follows the clock to stamp k."""

    def __init__(self, session: zenoh.Session) -> None:
        self.s = session
        self.k = 0
        self.ticks_seen = 0
        self.sent: Counter[str] = Counter()
        self.rounds = 0
        self._pubs: dict[str, Any] = {}
        self._sub = session.declare_subscriber(KEYS.clock(), self._on_clock)

    def _on_clock(self, sample: zenoh.Sample) -> None:
        # Our own garbage arrives here too: follow only well-formed ticks of this run.
        try:
            kind, body = decode_control(sample.payload.to_bytes(), RUN_ID)
        except PacketError:
            return
        k = body.get("k") if kind == "tick" else None
        if type(k) is int and body.get("phase") in ("sense", "control", "actuate") and k < STEPS:
            self.k = max(self.k, k)
            self.ticks_seen += 1

    def put(self, key: str, payload: bytes, what: str) -> None:
        pub = self._pubs.get(key)
        if pub is None:
            pub = self._pubs[key] = self.s.declare_publisher(key)
        pub.put(payload)
        self.sent[what] += 1

    def one_round(self, rng: np.random.Generator) -> None:
        k = self.k
        for edge in (AUV_CA, AUV_SC):
            for payload in data_garbage(edge, k, rng):
                self.put(KEYS.tx(edge), payload, f"tx {edge}")
                self.put(KEYS.rx(edge), payload, f"rx {edge}")
        for bogus in ("bogus", "auv/xx", "veh/1->2"):
            self.put(f"{KEYS.prefix}/data/tx/{bogus}", rng.bytes(16), "tx bogus edge")
            self.put(f"{KEYS.prefix}/data/rx/{bogus}", rng.bytes(16), "rx bogus edge")
        for payload in clock_garbage(k, rng):
            self.put(KEYS.clock(), payload, "clock")
        for role in (*ROLES, "intruder"):
            for payload in status_garbage(k, rng):
                self.put(KEYS.status(role), payload, f"status {role}")
        self.put(f"{KEYS.prefix}/ctl/status/bad:role", _control("ready", {"pid": 1, "zid": "z"}), "status bad key")
        self.rounds += 1

    def close(self) -> None:
        self._sub.undeclare()
        for pub in self._pubs.values():
            pub.undeclare()


@pytest.fixture(scope="module")
def reference(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The clean run: the same scenario, seed and steps through the in-process harness."""
    out = tmp_path_factory.mktemp("ref") / "run"
    res = subprocess.run([*RRMPC, "run", SCENARIO, "--steps", str(STEPS), "--in-process", "--out", str(out),
                          "--no-figures", "--quiet"], capture_output=True, text=True, timeout=TIMEOUT_S,
                         stdin=subprocess.DEVNULL)
    assert res.returncode == 0, res.stderr
    return out


@pytest.fixture(scope="module")
def injected(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    base = tmp_path_factory.mktemp("inj")
    out = base / "run"
    endpoint = free_tcp_endpoint()
    stdout, stderr = (base / "stdout.txt").open("w+"), (base / "stderr.txt").open("w+")
    proc = subprocess.Popen([*RRMPC, "run", SCENARIO, "--steps", str(STEPS), "--run-id", RUN_ID, "--listen", endpoint,
                             "--out", str(out), "--no-figures", "--quiet", "--no-tls"],
                            stdout=stdout, stderr=stderr, stdin=subprocess.DEVNULL, start_new_session=True)
    session = injector = None
    tokens: list[Any] = []
    rng = np.random.default_rng(12345)
    try:
        deadline = time.monotonic() + TIMEOUT_S
        session = _open_client(endpoint, deadline)
        injector = Injector(session)
        # Self-check: every data payload is invalid whatever the step window.
        for edge in (AUV_CA, AUV_SC):
            for payload in data_garbage(edge, 5, rng):
                assert_invalid_data(edge, payload)
        # The roles are up and subscribed once the manifest exists (written after every "ready").
        while not (out / "manifest.json").exists():
            assert proc.poll() is None, f"the run ended before it started: {Path(stderr.name).read_text()}"
            assert time.monotonic() < deadline, "the roles never became ready"
            time.sleep(0.02)
        # Liveliness tokens with an invalid role name, and one of an unknown role.
        for role_key in ("bad:role", "intruder"):
            tokens.append(session.liveliness().declare_token(f"{KEYS.prefix}/ctl/alive/{role_key}"))
        for edge in (AUV_CA, AUV_SC):  # oversized payloads (> 1 MiB), once per key
            big = rng.bytes((1 << 20) + 1024)
            injector.put(KEYS.tx(edge), big, f"tx {edge}")
            injector.put(KEYS.rx(edge), big, f"rx {edge}")
        while proc.poll() is None:
            assert time.monotonic() < deadline, "the run did not finish under injection"
            injector.one_round(rng)
            if injector.rounds == 10:
                for tok in tokens:  # a DELETE of a token that is not a role of the run
                    tok.undeclare()
                tokens.clear()
            time.sleep(0.01)
        proc.wait(timeout=TIMEOUT_S)
    finally:
        _kill_group(proc)
        for tok in tokens:
            tok.undeclare()
        if injector is not None:
            injector.close()
        if session is not None:
            session.close()
        stdout.close()
        stderr.close()
    return {
        "out": out,
        "returncode": proc.returncode,
        "stdout": (base / "stdout.txt").read_text(),
        "stderr": (base / "stderr.txt").read_text(),
        "rounds": injector.rounds,
        "ticks_seen": injector.ticks_seen,
        "sent": injector.sent,
    }


def _npz(path: Path) -> dict[str, np.ndarray]:
    with np.load(path) as z:
        return {k: z[k] for k in z.files}


def _events(out: Path) -> list[dict[str, Any]]:
    return [json.loads(line) for line in (out / "events.jsonl").read_text().splitlines()]


# ----------------------------------------------------------------------------- assertions
def test_injection_really_overlapped_the_run(injected: dict[str, Any]) -> None:
    assert injected["rounds"] >= 5, injected["rounds"]
    assert injected["ticks_seen"] > STEPS  # we followed the live clock
    steps_during = {e["k"] for e in _events(injected["out"]) if e["event"] == "step"}
    assert len(steps_during) == STEPS
    sent = injected["sent"]
    for what in ("tx auv/ca", "rx auv/ca", "tx auv/sc", "rx auv/sc", "clock", "status plant",
                 "status controller/auv", "status attacker", "status intruder"):
        assert sent[what] > 0, what


def test_run_completes_without_traceback(injected: dict[str, Any]) -> None:
    assert injected["returncode"] == 0, injected["stderr"]
    assert "Traceback" not in injected["stderr"] + injected["stdout"]
    metrics = json.loads((injected["out"] / "metrics.json").read_text())
    assert metrics["complete"] is True and metrics["error"] is None
    assert metrics["steps"] == STEPS
    # Invalid packets are not deadline misses: lockstep never loses a packet but by the schedule.
    assert metrics["late_packets"] == 0
    events = _events(injected["out"])
    assert events[-1]["event"] == "run_end" and events[-1]["complete"] is True


def test_trajectory_bit_identical_to_clean_run(injected: dict[str, Any], reference: Path) -> None:
    got, want = _npz(injected["out"] / "trajectory.npz"), _npz(reference / "trajectory.npz")
    assert sorted(got) == sorted(want)
    for key in want:
        assert got[key].dtype == want[key].dtype and got[key].shape == want[key].shape, key
        assert np.array_equal(got[key], want[key], equal_nan=want[key].dtype.kind == "f"), f"{key} differs"
    # The attack schedule itself is untouched, and the run really was attacked.
    got_plan = json.loads((injected["out"] / "attacks.json").read_text())["plan"]
    assert got_plan == json.loads((reference / "attacks.json").read_text())["plan"]
    assert want["ca_jammed"].sum() > 0
    m_got = json.loads((injected["out"] / "metrics.json").read_text())
    m_want = json.loads((reference / "metrics.json").read_text())
    for key in ("attacked_steps", "pos_rmse_m", "pos_max_err_m", "torque_violations", "buffer_exhausted_steps",
                "infeasible_solves"):
        assert m_got[key] == m_want[key], key


def test_drops_are_counted_with_their_reason(injected: dict[str, Any]) -> None:
    metrics = json.loads((injected["out"] / "metrics.json").read_text())
    drops = [e for e in _events(injected["out"]) if e["event"] == "drop"]
    assert metrics["dropped_invalid_packets"] >= len(drops) > 100
    assert all(isinstance(e.get("reason"), str) and e["reason"] for e in drops)
    by_where = Counter((e["role"], e.get("edge")) for e in drops)
    # A tx packet reaches the attacker, an rx packet the receiver; each drops what it gets.
    for where in (("attacker", AUV_CA), ("attacker", AUV_SC), ("plant", AUV_CA), ("controller/auv", AUV_SC)):
        assert by_where[where] > 0, f"no drops by {where}: {by_where}"
    reasons = " | ".join(sorted({e["reason"] for e in drops}))
    # Authentication: a receiver checks the MAC before anything else, so all it reports is forgery.
    for receiver, edge in (("plant", AUV_CA), ("controller/auv", AUV_SC)):
        got = {e.get("code") for e in drops if (e["role"], e.get("edge")) == (receiver, edge)}
        assert "forged" in got and got <= {"forged", "too_large"}, (receiver, got)  # size is checked before the MAC
    # The attacker proxy reads headers without a key: it still names what is malformed.
    attacker_reasons = " | ".join(sorted({e["reason"] for e in drops if e["role"] == "attacker"}))
    for needle in ("not valid msgpack", "payload too large", "no room for a 32-byte MAC"):
        assert needle in attacker_reasons, f"no drop for {needle!r}; reasons: {attacker_reasons}"
    assert "forged packet on auv/ca" in reasons and "forged packet on auv/sc" in reasons
    # Garbage on the control plane that reached the orchestrator is dropped by it, with the key.
    orch = [e for e in drops if e["role"] == "orchestrator"]
    keys = {e["key"].split("/ctl/", 1)[1] for e in orch}
    assert {"status/plant", "status/controller/auv", "status/attacker", "status/intruder",
            "status/bad:role"} <= keys, keys
    assert "alive/bad:role" in keys, keys
    orch_reasons = " | ".join(sorted({e["reason"] for e in orch}))
    for needle in ("forged packet", "unknown role", "invalid role"):  # statuses are MAC'd: forged, not malformed
        assert needle in orch_reasons, f"{needle!r} not in {orch_reasons}"


def test_drops_are_logged_by_every_role(injected: dict[str, Any]) -> None:
    logs = injected["out"] / "logs"
    texts = {p.name: p.read_text(errors="replace") for p in sorted(logs.glob("*.log"))}
    assert set(texts) == {"plant.log", "controller_auv.log", "attacker.log"}
    for name, text in texts.items():
        assert "dropped packet on" in text, name
        # Garbage on the clock is dropped (not obeyed, not fatal) by every role.
        assert f"dropped packet on {KEYS.clock()}:" in text, name
        assert f"dropped packet on {KEYS.clock()}: forged" in text, name  # the MAC is checked first
    # Receivers log what they drop on their rx key (rate-limited per reason: the first 10,
    # then every 100th, so the exact lines present depend on arrival order).
    assert f"dropped packet on {AUV_CA}: " in texts["plant.log"]
    assert f"dropped packet on {AUV_SC}: " in texts["controller_auv.log"]
    assert f"dropped packet on {AUV_CA}: " in texts["attacker.log"]
    assert f"dropped packet on {AUV_SC}: " in texts["attacker.log"]
    assert f"dropped packet on {KEYS.prefix}/data/tx/bogus:" in texts["attacker.log"]


def test_no_traceback_anywhere(injected: dict[str, Any]) -> None:
    out = injected["out"]
    for path in [*sorted((out / "logs").glob("*.log")), out / "events.jsonl"]:
        text = path.read_text(errors="replace")
        assert "Traceback" not in text, path.name
        assert " error: " not in text, f"{path.name}: {[ln for ln in text.splitlines() if ' error: ' in ln][:3]}"
