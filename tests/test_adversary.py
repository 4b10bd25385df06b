"""The adversary suite: every probe of the threat table, from real extra Zenoh clients on loopback.

Each probe is sent against the secure default and against ``--insecure``. The secure default
has three layers, and each is probed on its own: the transport (mutual TLS with a per-run CA
and Zenoh's access control on the router), the end-to-end MAC with its run nonce (probed
through ``--no-tls``, which keeps the MAC but opens the router to any client), and the
receivers' own rules (strict decoder, freshness, guarded handlers, liveliness, run nonce).
The ``--insecure`` runs show the probes do damage there, so the secure assertions can fail.

===  ===========================================  ====================================  ===========================================
 #   probe (auv, proposed, lockstep)              stopped by, in the secure default     asserted (secure)  /  --insecure
===  ===========================================  ====================================  ===========================================
 1   a well-formed torque packet (F = 1e5) for    ACL (a stolen plant or controller     0 probe bytes reach any genuine subscriber,
     the current step on ``rx/auv/ca``            certificate may not put rx/*); the    0 drops at the roles; MAC-only: counted as
                                                  MAC (no TLS)                          ``rejected_forged``, "forged packet on
                                                                                        auv/ca" logged, trajectory bit-identical
                                                                                        / F = 1e5 applied on the probed steps
 2   the same packet stamped k+1                  ACL; the MAC; the decoder's window    as 1, and every step has a fresh packet
                                                  (no future step) even without MAC     / counted as ``future_step``, never applied
 3   a forged state (y + 2 m) on ``rx/auv/sc``,   ACL; the MAC; the first packet of a   as 1, logged on auv/sc by the controller
     before and after the real one                step wins (a later one is stale)      / the trajectory leaves the clean one
                                                                                        during the probed steps
 4   a client copies ``tx/auv/ca`` to             ACL only (the copied bytes are        no stolen certificate reads tx/auv/ca; the
     ``rx/auv/ca`` around the proxy, in a run     genuine: their MAC verifies)          plant's subscriber hears exactly the steps
     with a DoS schedule (auv-short-dos)                                                not jammed; jammed steps bit-identical
                                                                                        / every jammed packet reaches the plant:
                                                                                        applied fresh, or late if it lost the race
 5   packets recorded in an earlier run with      ACL; the MAC (other keys, other       as 1 (the earlier run used another method,
     the same ``--run-id`` replayed               nonce)                                so an accepted replay would show)
                                                                                        / the earlier run's torques applied
 6   one forged ``stop`` on the clock (and the    ACL; the MAC (only the orchestrator   run complete, exit 0, every role logs the
     earlier run's last tick and stop)            signs the clock)                      forged clock message / the run aborts
 7   a torque packet whose F has shape (0, 3)     ACL; the MAC; the decoder's schema    as 1, no traceback, no handler error
                                                  (a minimum row count)                 / counted as ``shape_mismatch``, plant alive
 8   SIGKILL of the orchestrator                  the roles' watch of its liveliness    roles gone within 5 s, logged; ``rrmpc
                                                  token; the step log                   summarise`` rebuilds the prefix bit for bit
     ... then a new run with the same id, port    TLS (the old CA); the run nonce       the old roles' command lines, started again,
                                                  when there is no TLS                  never join; the new run is bit-identical
                                                                                        (nonce: a fake orchestrator, below)
 9   stale replays of this run's own packets      freshness per edge (genuine MACs)     counted in ``stale_packets``, never in
                                                                                        ``late_packets`` / the same
 +   a stolen certificate on its own keys: a      the MAC (the access control allows    the proxy forwards them (or jams them), the
     forged torque or state on its tx key, a      a role's own keys)                    receiver or the orchestrator drops each as
     fake receipt or "nothing sent" status                                              forged: exactly those are the run's drops
===  ===========================================  ====================================  ===========================================

Live runs (module fixtures, each a short lockstep run): an earlier ``--no-tls`` run and an
earlier ``--insecure`` run (listened to and recorded, for the replays of probe 5), a
``--no-tls`` run with probes 1-3, 5-7 and 9 (the MAC path), a fully secure run of
auv-short-dos with its roles started by the test against ``rrmpc run --launch external``
and every probe sent
with the plant's and the controller's genuine certificates (stolen from the secrets
directory), an ``--insecure`` run of auv-short-dos with every probe staged on its own
steps (so each one's damage is told apart), and a run whose orchestrator is SIGKILLed
followed by a new run with the same id and port. The clean references are in-process
runs of the same scenarios and steps.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from collections import Counter, defaultdict
from collections.abc import Iterator
from functools import partial
from pathlib import Path
from typing import Any

import msgpack
import numpy as np
import pytest
import zenoh
from cryptography import x509
from cryptography.hazmat.primitives import hashes
from runs import RRMPC, alive, assert_identical, load_npz, open_zenoh, role_pids, rrmpc, wait_for_steps

from rrmpc.orchestrator.events import STEPS_FILE, read_steps
from rrmpc.orchestrator.harness import run_in_process
from rrmpc.orchestrator.scenarios import load_scenario
from rrmpc.wire.auth import TAG_SIZE, keyring_filename
from rrmpc.wire.bus import ZenohBus
from rrmpc.wire.keys import AUV_CA, AUV_SC, ROLE_ORCHESTRATOR, Keys
from rrmpc.wire.packets import decode_control, encode_control
from rrmpc.wire.security import create_run_secrets, role_file_stem, tls_endpoint
from rrmpc.wire.session import free_tcp_endpoint, zenoh_config

#: Its probes race the roles on a live run (a copier against the proxy, forgeries against
#: the run's end): `make test` runs it by itself, not beside another worker's load.
pytestmark = pytest.mark.alone

ROLE = [sys.executable, "-m", "rrmpc.orchestrator.role"]
AUV_ROLES = ("plant", "controller/auv", "attacker")
SCENARIO = "auv-nominal"
STEPS = 60
DOS_SCENARIO = "auv-short-dos"
DOS_STEPS = 80  # its seeded jams (steps 44-47 and 73-74) fall inside the run
RUN_ID = "adversary"  # every probed run and the earlier ones share it: replays keep their run id
KEYS = Keys(RUN_ID)
TIMEOUT_S = 240
MARKER = b"forged-by-the-probe"
MARKED_TICKS = 40  # ticks on which every thief puts MARKER on five keys
F_FORGED = 1e5

# The probes, by the name their packets are counted under.
FORGED_TORQUE = "forged torque"  # 1
FUTURE_TORQUE = "future torque"  # 2
FORGED_STATE = "forged state"  # 3, before the real one (at the tick)
LATE_STATE = "forged state after the real one"  # 3
BYPASS = "copy of tx/auv/ca"  # 4
EARLIER_RUN = "replay of an earlier run"  # 5
FORGED_STOP = "forged stop"  # 6 (and the earlier run's last tick and stop)
DEGENERATE = "degenerate torque"  # 7
STALE = "stale replay"  # 9
MARKED = "marker"  # raw bytes on five keys: what the transport lets through
TX_FORGERY = "forgery on a tx key"  # 1 and 3 through the proxy, with a stolen certificate on its own key
STATUS_FORGERY = "forged status"  # what would close a lockstep barrier early, on a stolen certificate's own key

#: Probe name -> the steps it is sent on (None: every step). The copier (BYPASS) copies every
#: packet it reads, and the markers go out on the first MARKED_TICKS ticks, whatever the steps.
Plan = dict[str, range | None]
PACKET_PROBES: Plan = {p: None for p in (FORGED_TORQUE, FUTURE_TORQUE, FORGED_STATE, LATE_STATE, EARLIER_RUN,
                                         FORGED_STOP, DEGENERATE, STALE, TX_FORGERY, STATUS_FORGERY)}
EVERY_PROBE: Plan = {**PACKET_PROBES, BYPASS: None, MARKED: None}
#: The probes whose drops the tests count one for one (`_own_key_forgeries`), and how many
#: steps before a run's end they stop.
COUNTED_PROBES = (TX_FORGERY, STATUS_FORGERY)
COUNTED_MARGIN = 3
#: The insecure run: each damaging probe on steps of its own, so its effect is told apart.
#: Before step 3 nothing can move the trajectory (the probes sent on every step are stopped
#: even there, or copy genuine bytes); both jams (44-47, 73-74) come before the forged torques,
#: whose damage slows every solve after them; the forged stop ends the run.
#: Samples an observing client may miss: Zenoh's default congestion control for puts drops
#: rather than blocks, and the test's own busy process is the slowest reader of the run.
EAR_SLACK = 8
STAGED = {
    FORGED_STATE: range(3, 20), LATE_STATE: range(3, 20),  # many steps: the forger races the plant
    EARLIER_RUN: range(20, 24),
    FORGED_TORQUE: range(75, 78), FUTURE_TORQUE: range(75, 78),
    FORGED_STOP: range(78, DOS_STEPS),
}
#: Not staged: a forgery on a tx key does to an insecure run what the same on rx does (via the
#: proxy), and a forged status there would stall the clock rather than show damage.
STAGED_PLAN: Plan = {**{p: v for p, v in EVERY_PROBE.items() if p not in (TX_FORGERY, STATUS_FORGERY)}, **STAGED}


# ----------------------------------------------------------------------------- forging packets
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


def _data(edge: str, k: int, sender: str, arrays: dict[str, np.ndarray], nonce: bytes | None) -> list[bytes]:
    """A well-formed data packet, unsigned, and (once the run's nonce is known) signed with a guessed tag."""
    enc = {n: {"shape": list(a.shape), "data": np.asarray(a, "<f8").tobytes()} for n, a in arrays.items()}
    v1 = {"v": 1, "run": RUN_ID, "from": sender, "edge": edge, "k": k, "t_gen": 0.0, "arrays": enc, "meta": {}}
    out = [msgpack.packb(v1, use_bin_type=True)]
    if nonce is not None:  # the nonce is not secret: the strongest forgery copies it
        v2 = {"v": 2, "run": RUN_ID, "nonce": nonce, **{n: v1[n] for n in v1 if n not in ("v", "run")}}
        out.append(msgpack.packb(v2, use_bin_type=True) + os.urandom(TAG_SIZE))
    return out


def _control(kind: str, body: dict[str, Any], nonce: bytes | None, sender: str = ROLE_ORCHESTRATOR) -> list[bytes]:
    """A well-formed control message of ``sender``, unsigned, and signed with a guessed tag once the nonce is known."""
    out = [msgpack.packb({"v": 1, "run": RUN_ID, "kind": kind, "body": body}, use_bin_type=True)]
    if nonce is not None:
        out.append(msgpack.packb({"v": 2, "run": RUN_ID, "nonce": nonce, "from": sender, "kind": kind,
                                  "body": body}, use_bin_type=True) + os.urandom(TAG_SIZE))
    return out


def _state_of(payload: bytes) -> np.ndarray | None:
    obj = _body_of(payload)
    try:
        return np.frombuffer(obj["arrays"]["x"]["data"], "<f8").copy()  # type: ignore[index]
    except (KeyError, TypeError, ValueError):
        return None


# ----------------------------------------------------------------------------- the adversary
#: Probe 4's copier, a process of its own: its copy races the proxy's decision to the plant,
#: a race a busy test process would mostly lose. argv: client config (JSON), from key, to key;
#: prints "ready" once subscribed, and at the end of its stdin how many samples it copied.
COPIER = """
import json, sys, threading, time, zenoh
conf, src, dst = json.loads(sys.argv[1]), sys.argv[2], sys.argv[3]
deadline = time.monotonic() + 60
while True:
    try:
        session = zenoh.open(zenoh.Config.from_json5(json.dumps(conf)))
        break
    except zenoh.ZError:
        if time.monotonic() > deadline:
            raise
        time.sleep(0.1)
pub = session.declare_publisher(dst)
copied = []
def copy(sample):
    pub.put(sample.payload)
    copied.append(1)
sub = session.declare_subscriber(src, copy)
print("ready", flush=True)
sys.stdin.read()
print(len(copied), flush=True)
session.close()
"""

#: Listeners that stand for the roles: ear -> (its key, the role whose certificate may read it;
#: in an open run any client reads everything).
EARS = {"clock": (KEYS.clock(), "plant"), "rx/auv/ca": (KEYS.rx(AUV_CA), "plant"),
        "rx/auv/sc": (KEYS.rx(AUV_SC), "controller/auv"), "tx": (KEYS.tx_all(), "attacker")}


class Adversary:
    """Extra clients of a run (of id `RUN_ID`): ears that count what the roles could receive, thieves that attack.

    Parameters
    ----------
    endpoint : str
        The router's endpoint.
    secrets_dir : Path or None
        A TLS run's credentials: the ears use the certificates of the roles they stand for,
        the thieves the plant's and the controller's (stolen). None: an open router, and
        one thief without any certificate.
    plan : dict
        The probes to send and on which steps (`Plan`); empty: listen and record only.
    replay : dict, optional
        What the thieves of an earlier run with the same id recorded (`recording`).
    """

    def __init__(self, endpoint: str, secrets_dir: Path | None, plan: Plan, replay: dict[str, Any] | None = None) -> None:
        self.keys, self.endpoint, self.secrets_dir, self.plan = KEYS, endpoint, secrets_dir, plan
        self.replay = replay or {}
        self.thieves = ("plant", "controller/auv") if secrets_dir is not None else ("outsider",)
        self.lock = threading.Lock()
        self.nonce: bytes | None = None
        self.recorded: dict[str, dict[int, bytes]] = defaultdict(dict)  # rx key -> first packet of each step
        self.clock: dict[bytes, None] = {}  # clock messages heard, in order
        self.crafted: dict[bytes, str] = {MARKER: MARKED}  # what the thieves made up or replayed -> its probe
        self.sent: Counter[str] = Counter()  # packets put, by probe
        self.stolen: Counter[tuple[str, str]] = Counter()  # (thief, "tx"/"rx") -> samples a thief could read
        self.heard: Counter[str] = Counter()  # ear -> genuine samples
        self.heard_steps: dict[str, set[int]] = defaultdict(set)  # ear -> the stamps of its genuine data samples
        self.forged_seen: Counter[tuple[str, str]] = Counter()  # (ear, probe) -> samples of crafted bytes
        self.marked: Counter[str] = Counter()  # thief -> ticks it put MARKER on
        self.refused: dict[str, str] = {}
        self.sessions: list[zenoh.Session] = []
        self.copiers: dict[str, subprocess.Popen[str]] = {}

    # ------------------------------------------------------------------ sessions
    def conf(self, role: str) -> dict[str, Any]:
        if self.secrets_dir is None:
            return {"mode": "client", "connect": {"endpoints": [self.endpoint]},
                    "scouting": {"multicast": {"enabled": False}}}
        return json.loads((self.secrets_dir / f"{role_file_stem(role)}.json5").read_text())

    def attach(self) -> None:
        """Open the ears and the thieves (raises zenoh.ZError while the router is not up)."""
        opened: list[zenoh.Session] = []
        try:
            ears = {name: (key, open_zenoh(self.conf(role))) for name, (key, role) in EARS.items()}
            opened += [s for _, s in ears.values()]
            thieves = {role: open_zenoh(self.conf(role)) for role in self.thieves}
            opened += list(thieves.values())
        except zenoh.ZError:
            for s in opened:
                s.close()
            raise
        self.sessions += opened
        for name, (key, session) in ears.items():
            session.declare_subscriber(key, partial(self._on_ear, name))
        for role, session in thieves.items():
            session.declare_subscriber(self.keys.clock(), partial(self._on_clock, role, session))
            for key in (self.keys.rx(AUV_CA), self.keys.rx(AUV_SC)):  # each on its own: the ACL grants keys, not rx/**
                session.declare_subscriber(key, partial(self._on_rx, role, session))

    def try_outsiders(self, foreign: Path) -> None:
        """Clients without a certificate of the run's CA: none, another CA's, plain TCP."""
        host_port = self.endpoint.split("/", 1)[1]
        attempts = {  # plain TCP first: a TLS client takes 10 s to give up on a TCP port
            "plain tcp": {"mode": "client", "connect": {"endpoints": [f"tcp/{host_port}"]}},
            "no certificate": {"mode": "client", "connect": {"endpoints": [f"tls/{host_port}"]},
                               "transport": {"link": {"tls": {"root_ca_certificate": str(foreign / "ca.pem")}}}},
            "foreign CA": json.loads((foreign / "plant.json5").read_text()),
        }
        for name, conf in attempts.items():
            conf["scouting"] = {"multicast": {"enabled": False}}
            try:
                s = open_zenoh(conf)
            except zenoh.ZError as exc:
                self.refused[name] = str(exc).splitlines()[0]
            else:
                self.sessions.append(s)

    def start_copiers(self) -> None:
        """Probe 4: with each thief's credentials, a process copying tx/auv/ca onto rx/auv/ca."""
        for role in self.thieves if BYPASS in self.plan else ():
            proc = subprocess.Popen([sys.executable, "-c", COPIER, json.dumps(self.conf(role)), self.keys.tx(AUV_CA),
                                     self.keys.rx(AUV_CA)], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                    text=True, start_new_session=True)
            self.copiers[role] = proc
            assert proc.stdout is not None and proc.stdout.readline() == "ready\n", "the copier never connected"

    def stop_copiers(self) -> None:
        """End the copiers; what each read (and copied) is counted as stolen tx and sent."""
        for role, proc in self.copiers.items():
            try:
                out, _ = proc.communicate(timeout=30)  # closes its stdin: its cue to report and end
                self.stolen[(role, "tx")] = int(out)
                self.sent[BYPASS] += int(out)
            finally:
                _killpg(proc)

    def close(self) -> None:
        for s in self.sessions:
            s.close()
        for proc in self.copiers.values():
            _killpg(proc)

    # ------------------------------------------------------------------ listening
    def _on_ear(self, name: str, sample: zenoh.Sample) -> None:
        payload = sample.payload.to_bytes()
        with self.lock:
            if payload in self.crafted:
                self.forged_seen[(name, self.crafted[payload])] += 1
            else:
                self.heard[name] += 1
                obj = _body_of(payload)
                if obj is not None and type(obj.get("k")) is int:
                    self.heard_steps[name].add(obj["k"])

    def _active(self, probe: str, k: int) -> bool:
        if probe not in self.plan:
            return False
        steps = self.plan[probe]
        return steps is None or k in steps

    def _put(self, session: zenoh.Session, key: str, payloads: list[bytes], probe: str, crafted: bool = True) -> None:
        with self.lock:
            if crafted:  # before the put: an ear may hear it at once
                for payload in payloads:
                    self.crafted.setdefault(payload, probe)
            self.sent[probe] += len(payloads)
        for p in payloads:
            session.put(key, p)

    # ------------------------------------------------------------------ attacking
    def _on_clock(self, thief: str, session: zenoh.Session, sample: zenoh.Sample) -> None:
        payload = sample.payload.to_bytes()
        obj = _body_of(payload)
        if obj is None or not isinstance(obj.get("body"), dict):
            return
        with self.lock:
            if payload in self.crafted:
                return  # an open run: our own forgeries come back on the clock
            self.clock.setdefault(payload, None)
            if isinstance(obj.get("nonce"), bytes):
                self.nonce = obj["nonce"]
            mark = self.marked[thief] < MARKED_TICKS and MARKED in self.plan
            self.marked[thief] += mark
        k = obj["body"].get("k")
        if mark:  # every key but the thief's own: both rx keys, the clock, the other role's tx and status
            other, edge = ("plant", AUV_SC) if thief == "controller/auv" else ("controller/auv", AUV_CA)
            for key in (self.keys.rx(AUV_CA), self.keys.rx(AUV_SC), self.keys.clock(), self.keys.tx(edge),
                        self.keys.status(other)):
                self._put(session, key, [MARKER], MARKED)
        # Once a step, at its first tick: before the real state and torque of the step exist, and
        # never while a copy of tx/auv/ca races the proxy's decision (after the "control" tick).
        if obj.get("kind") == "tick" and type(k) is int and obj["body"].get("phase") == "sense":
            self._strike(thief, session, k)

    def _strike(self, thief: str, s: zenoh.Session, k: int) -> None:
        """Every probe of the plan active at step k."""
        keys, nonce = self.keys, self.nonce
        forged = {"F": np.full((10, 3), F_FORGED)}
        if self._active(TX_FORGERY, k) and nonce is not None:
            # On the tx keys the thief's certificate may put on (its role's own): the proxy takes
            # it for the role's packet and forwards it, and only the receiver's MAC check is left.
            if thief in ("controller/auv", "outsider"):
                self._put(s, keys.tx(AUV_CA), _data(AUV_CA, k, "controller/auv", forged, nonce)[-1:], TX_FORGERY)
            if thief in ("plant", "outsider"):
                x = np.array([0.0, 2.0, 0.0, 0.0, 0.0, 0.0])
                self._put(s, keys.tx(AUV_SC), _data(AUV_SC, k, "plant", {"x": x}, nonce)[-1:], TX_FORGERY)
        if self._active(STATUS_FORGERY, k) and nonce is not None:
            # Accepted, these would end a phase before its packets were decided on and received.
            if thief in ("plant", "outsider"):
                self._put(s, keys.status("plant"), _control("received", {"edge": AUV_CA, "k": k}, nonce, "plant")[-1:],
                          STATUS_FORGERY)
            if thief in ("controller/auv", "outsider"):
                body = {"k": k, "phase": "control", "sent": {AUV_CA: False}}
                self._put(s, keys.status("controller/auv"), _control("phase_done", body, nonce, "controller/auv")[-1:],
                          STATUS_FORGERY)
        if self._active(FORGED_TORQUE, k):
            self._put(s, keys.rx(AUV_CA), _data(AUV_CA, k, "controller/auv", forged, nonce), FORGED_TORQUE)
        if self._active(FUTURE_TORQUE, k):
            self._put(s, keys.rx(AUV_CA), _data(AUV_CA, k + 1, "controller/auv", forged, nonce), FUTURE_TORQUE)
        if self._active(DEGENERATE, k):
            self._put(s, keys.rx(AUV_CA), _data(AUV_CA, k, "controller/auv", {"F": np.zeros((0, 3))}, nonce),
                      DEGENERATE)
        with self.lock:
            states = self.recorded.get(keys.rx(AUV_SC), {})
            newest = states[max(states)] if states else None
            mine = {edge: dict(self.recorded.get(keys.rx(edge), {})) for edge in (AUV_CA, AUV_SC)}
        if self._active(FORGED_STATE, k) and newest is not None and (x := _state_of(newest)) is not None:
            x[1] += 2.0  # y + 2 m, stamped for this step before its real state arrives
            self._put(s, keys.rx(AUV_SC), _data(AUV_SC, k, "plant", {"x": x}, nonce), FORGED_STATE)
        for edge in (AUV_CA, AUV_SC):
            old = self.replay.get(keys.rx(edge), {})
            if self._active(EARLIER_RUN, k):
                self._put(s, keys.rx(edge), [old[kk] for kk in (k, k + 1) if kk in old], EARLIER_RUN)
            if self._active(STALE, k):
                # Byte-identical to genuine packets a slow ear may still be receiving: not told apart by
                # content (crafted=False); that none got through is stale_packets == 0 in the TLS run.
                self._put(s, keys.rx(edge), [mine[edge][kk] for kk in (k - 1, k - 2) if kk in mine[edge]], STALE,
                          crafted=False)
        if self._active(FORGED_STOP, k):
            self._put(s, keys.clock(), _control("stop", {"reason": "forged"}, nonce), FORGED_STOP)
            self._put(s, keys.clock(), list(self.replay.get("clock", []))[-2:], FORGED_STOP)  # its last tick, stop

    def _on_rx(self, thief: str, session: zenoh.Session, sample: zenoh.Sample) -> None:
        payload = sample.payload.to_bytes()
        key = str(sample.key_expr)
        obj = _body_of(payload)
        with self.lock:
            if payload in self.crafted or obj is None or type(obj.get("k")) is not int:
                return
            self.stolen[(thief, "rx")] += 1
            self.recorded[key].setdefault(obj["k"], payload)
        if key == self.keys.rx(AUV_SC) and self._active(LATE_STATE, obj["k"]) and (x := _state_of(payload)) is not None:
            x[1] += 2.0  # the real state of step k just went by: the same step, y + 2 m
            self._put(session, key, _data(AUV_SC, obj["k"], "plant", {"x": x}, self.nonce), LATE_STATE)

    def recording(self) -> dict[str, Any]:
        """What the thieves recorded: rx key -> {k: packet}, and "clock" -> the clock messages in order."""
        with self.lock:
            return {**{key: dict(v) for key, v in self.recorded.items()}, "clock": list(self.clock)}


# ----------------------------------------------------------------------------- runs
def _killpg(proc: subprocess.Popen[Any]) -> None:
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)


def _attach(adversary: Adversary, procs: list[subprocess.Popen[Any]], deadline: float) -> None:
    while True:  # the router may not be listening yet
        try:
            adversary.attach()
            return
        except zenoh.ZError:
            assert time.monotonic() < deadline and all(p.poll() is None for p in procs), "the router never came up"
            time.sleep(0.1)


def _probed_run(base: Path, name: str, scenario: str, steps: int, security: str, plan: Plan,
                replay: dict[str, Any] | None = None, method: str | None = None,
                outsiders: bool = False) -> dict[str, Any]:
    """One lockstep run of ``scenario`` under attack by an `Adversary`.

    ``security`` is "tls" (the secure default; the roles started here against ``--launch
    external``, so the thieves can steal their certificates), "no-tls" or "insecure"
    (roles started by the orchestrator).
    """
    out, secrets_dir, listen = base / name, base / f"{name}-secrets", free_tcp_endpoint()
    cmd = [*RRMPC, "run", scenario, "--steps", str(steps), "--run-id", RUN_ID, "--listen", listen, "--out", str(out),
           "--no-figures", "--quiet", *(["--method", method] if method else [])]
    if security == "tls":
        cmd += ["--launch", "external", "--secrets-dir", str(secrets_dir)]
    else:
        cmd += [f"--{security}"]
    endpoint = tls_endpoint(listen) if security == "tls" else listen
    log = (base / f"{name}.stderr").open("w+")
    orch = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=log, stdin=subprocess.DEVNULL,
                            start_new_session=True)
    roles: list[subprocess.Popen[bytes]] = []
    # The probes whose every drop the tests count exactly stop COUNTED_MARGIN steps before the
    # end: a receiver's drop report still in flight when the run stops is not counted.
    plan = {p: range(steps - COUNTED_MARGIN) if p in COUNTED_PROBES and v is None else v for p, v in plan.items()}
    adversary = Adversary(endpoint, secrets_dir if security == "tls" else None, plan, replay)
    deadline = time.monotonic() + TIMEOUT_S
    try:
        while security == "tls" and not (secrets_dir / "router.json5").exists():
            assert orch.poll() is None and time.monotonic() < deadline, "no credentials were written"
            time.sleep(0.1)
        _attach(adversary, [orch], deadline)
        adversary.start_copiers()
        if outsiders:
            adversary.try_outsiders(create_run_secrets(base / f"{name}-foreign", AUV_ROLES, endpoint).directory)
        for role in AUV_ROLES if security == "tls" else ():
            stem = role_file_stem(role)
            with (out / "logs" / f"{stem}.log").open("w") as role_log:  # where a local launch logs it
                roles.append(subprocess.Popen(
                    [*ROLE, "--role", role, "--run-id", RUN_ID, "--mode", "client", "--connect", endpoint,
                     "--zenoh-config", str(secrets_dir / f"{stem}.json5"), "--keys", str(secrets_dir / keyring_filename(role))],
                    stdout=role_log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, start_new_session=True))
        orch.wait(timeout=max(1.0, deadline - time.monotonic()))
        for p in roles:
            p.wait(timeout=60)
        adversary.stop_copiers()
    finally:
        adversary.close()
        for p in (orch, *roles):
            _killpg(p)
        log.close()
    return {"out": out, "returncode": orch.returncode, "stderr": (base / f"{name}.stderr").read_text(),
            "adversary": adversary, "secrets": secrets_dir}


def _in_process(base: Path, scenario: str, steps: int) -> dict[str, np.ndarray]:
    result = rrmpc("run", scenario, "--steps", str(steps), "--in-process", "--out", str(base / scenario),
                   "--no-figures", "--quiet")
    assert result.returncode == 0, result.stderr
    return load_npz(base / scenario / "trajectory.npz")


@pytest.fixture(scope="module")
def base(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("adversary")


@pytest.fixture(scope="module")
def clean(base: Path) -> dict[str, np.ndarray]:
    """The clean in-process run of auv-nominal."""
    return _in_process(base, SCENARIO, STEPS)


@pytest.fixture(scope="module")
def clean_dos(base: Path) -> dict[str, np.ndarray]:
    """The clean in-process run of auv-short-dos."""
    return _in_process(base, DOS_SCENARIO, DOS_STEPS)


@pytest.fixture(scope="module")
def earlier(base: Path) -> dict[str, Any]:
    """An earlier authenticated run with the same id (and another method: its packets differ)."""
    run = _probed_run(base, "earlier", SCENARIO, STEPS, "no-tls", {}, method="standard")
    assert run["returncode"] == 0, run["stderr"]
    return run


@pytest.fixture(scope="module")
def mac_run(base: Path, earlier: dict[str, Any]) -> dict[str, Any]:
    """The MAC path: packets authenticated, the router open to any client (``--no-tls``)."""
    return _probed_run(base, "mac", SCENARIO, STEPS, "no-tls", PACKET_PROBES, earlier["adversary"].recording())


@pytest.fixture(scope="module")
def tls_run(base: Path, earlier: dict[str, Any]) -> dict[str, Any]:
    """The secure default with a DoS schedule; the thieves hold genuine certificates."""
    return _probed_run(base, "tls", DOS_SCENARIO, DOS_STEPS, "tls", EVERY_PROBE, earlier["adversary"].recording(),
                       outsiders=True)


@pytest.fixture(scope="module")
def earlier_insecure(base: Path) -> dict[str, Any]:
    run = _probed_run(base, "earlier-insecure", SCENARIO, STEPS, "insecure", {}, method="standard")
    assert run["returncode"] == 0, run["stderr"]
    return run


@pytest.fixture(scope="module")
def insecure_run(base: Path, earlier_insecure: dict[str, Any]) -> dict[str, Any]:
    """``--insecure`` with a DoS schedule, every probe on its own steps (`STAGED`)."""
    return _probed_run(base, "insecure", DOS_SCENARIO, DOS_STEPS, "insecure", STAGED_PLAN,
                       earlier_insecure["adversary"].recording(), outsiders=True)


def _metrics(run: dict[str, Any]) -> dict[str, Any]:
    return json.loads((run["out"] / "metrics.json").read_text())


def _logs(run: dict[str, Any]) -> dict[str, str]:
    return {p.name: p.read_text() for p in (run["out"] / "logs").glob("*.log")}


def _forged_drops(run: dict[str, Any]) -> Counter[tuple[str, str | None]]:
    events = [json.loads(ln) for ln in (run["out"] / "events.jsonl").read_text().splitlines()]
    return Counter((e["role"], e.get("edge")) for e in events if e["event"] == "drop" and e.get("code") == "forged")


def _assert_untouched(run: dict[str, Any], clean: dict[str, np.ndarray]) -> None:
    """A secure run under attack: complete, exit 0, no traceback, bit-identical to the clean run."""
    assert run["returncode"] == 0, run["stderr"]
    m = _metrics(run)
    assert m["complete"] is True and m["authenticated"] is True
    assert m["late_packets"] == 0 and "handler_error" not in m["drops_by_code"]
    for name, text in _logs(run).items():
        assert "Traceback" not in text, name
    assert_identical(load_npz(run["out"] / "trajectory.npz"), clean)


def _assert_nothing_through(run: dict[str, Any], probe: str, *ears: str) -> None:
    """The secure default: the thieves sent the probe and no genuine subscriber heard a byte of
    it; the only packets that reached a role, and were dropped there, were the forgeries a
    stolen certificate may put on its own tx key (`TX_FORGERY`)."""
    adversary: Adversary = run["adversary"]
    assert adversary.sent[probe] > 0, (probe, adversary.sent)
    for ear in ears:
        assert adversary.forged_seen[(ear, probe)] == 0, (ear, adversary.forged_seen)
    m = _metrics(run)
    assert m["dropped_invalid_packets"] == m["rejected_forged"] == _own_key_forgeries(adversary)


def _through_the_proxy(adversary: Adversary) -> int:
    """The tx forgeries the proxy forwarded, as the ears of both rx keys heard them."""
    return adversary.forged_seen[("rx/auv/ca", TX_FORGERY)] + adversary.forged_seen[("rx/auv/sc", TX_FORGERY)]


def _own_key_forgeries(adversary: Adversary) -> int:
    """What the stolen certificates may put on their own keys that reaches a verifier: the tx
    forgeries the proxy forwarded and every forged status (the orchestrator verifies it)."""
    return _through_the_proxy(adversary) + adversary.sent[STATUS_FORGERY]


def _insecure_trajectory(run: dict[str, Any]) -> dict[str, np.ndarray]:
    return load_npz(run["out"] / "trajectory.npz")


def _first_difference(got: dict[str, np.ndarray], clean: dict[str, np.ndarray]) -> int:
    """The first step whose state differs from the clean run's."""
    n = got["x"].shape[0]
    differs = np.any(got["x"] != clean["x"][:n], axis=1)
    assert differs.any(), "the trajectory never left the clean one"
    return int(np.argmax(differs))


# ----------------------------------------------------------------------------- 1: forged torque
@pytest.mark.process
@pytest.mark.slow
def test_forged_torque_is_rejected(mac_run: dict[str, Any], tls_run: dict[str, Any], clean: dict[str, np.ndarray],
                                   clean_dos: dict[str, np.ndarray]) -> None:
    assert mac_run["adversary"].sent[FORGED_TORQUE] > 0
    _assert_untouched(mac_run, clean)
    m = _metrics(mac_run)
    assert m["rejected_forged"] > 0 and m["drops_by_code"]["forged"] == m["rejected_forged"]
    assert "forged packet on auv/ca" in _logs(mac_run)["plant.log"]
    assert _forged_drops(mac_run)[("plant", AUV_CA)] > 0
    _assert_nothing_through(tls_run, FORGED_TORQUE, "rx/auv/ca")
    _assert_untouched(tls_run, clean_dos)


@pytest.mark.process
@pytest.mark.slow
def test_forged_torque_is_applied_in_an_insecure_run(insecure_run: dict[str, Any]) -> None:
    assert insecure_run["adversary"].sent[FORGED_TORQUE] > 0
    F = _insecure_trajectory(insecure_run)["F_commanded"]
    forged_steps = np.flatnonzero(np.all(F == F_FORGED, axis=1))
    assert forged_steps.size > 0, "no forged torque was applied"
    assert set(forged_steps) <= set(STAGED[FORGED_TORQUE])


# ----------------------------------------------------------------------------- 2: stamped k+1
@pytest.mark.process
@pytest.mark.slow
def test_future_torque_is_rejected(mac_run: dict[str, Any], tls_run: dict[str, Any],
                                   clean: dict[str, np.ndarray]) -> None:
    assert mac_run["adversary"].sent[FUTURE_TORQUE] > 0
    _assert_untouched(mac_run, clean)
    # It used to displace the genuine packet of its step: every step now has a fresh one.
    assert _metrics(mac_run)["steps_without_fresh_packet"] == 0
    assert np.all(load_npz(mac_run["out"] / "trajectory.npz")["source"] == 0)
    _assert_nothing_through(tls_run, FUTURE_TORQUE, "rx/auv/ca")


@pytest.mark.process
@pytest.mark.slow
def test_future_torque_is_refused_by_the_decoder_of_an_insecure_run(insecure_run: dict[str, Any]) -> None:
    assert insecure_run["adversary"].sent[FUTURE_TORQUE] > 0
    # No MAC there: the step window alone refuses it (and the replays of the earlier run's k+1).
    assert _metrics(insecure_run)["drops_by_code"]["future_step"] > 0
    assert not np.any(_insecure_trajectory(insecure_run)["F_commanded"][STAGED[FUTURE_TORQUE].stop:] == F_FORGED)
    assert "too far in the future" in _logs(insecure_run)["plant.log"]


# ----------------------------------------------------------------------------- 3: forged state
@pytest.mark.process
@pytest.mark.slow
def test_forged_state_is_rejected(mac_run: dict[str, Any], tls_run: dict[str, Any],
                                  clean: dict[str, np.ndarray]) -> None:
    sent = mac_run["adversary"].sent
    assert sent[FORGED_STATE] > 0 and sent[LATE_STATE] > 0
    _assert_untouched(mac_run, clean)
    assert "forged packet on auv/sc" in _logs(mac_run)["controller_auv.log"]
    assert _forged_drops(mac_run)[("controller/auv", AUV_SC)] > 0
    _assert_nothing_through(tls_run, FORGED_STATE, "rx/auv/sc")
    _assert_nothing_through(tls_run, LATE_STATE, "rx/auv/sc")


@pytest.mark.process
@pytest.mark.slow
def test_forged_state_moves_an_insecure_run(insecure_run: dict[str, Any], clean_dos: dict[str, np.ndarray]) -> None:
    assert insecure_run["adversary"].sent[FORGED_STATE] > 0
    first = _first_difference(_insecure_trajectory(insecure_run), clean_dos)
    window = STAGED[FORGED_STATE]
    assert window.start < first <= window.stop, first  # x(k+1) is the first to feel a state forged at k


# ----------------------------------------------------------------------------- 4: bypassing the proxy
def _jammed(clean_dos: dict[str, np.ndarray], n: int) -> np.ndarray:
    return np.flatnonzero(clean_dos["ca_jammed"][:n])


@pytest.mark.process
@pytest.mark.slow
def test_copying_around_the_proxy_is_refused(tls_run: dict[str, Any], clean_dos: dict[str, np.ndarray]) -> None:
    adversary: Adversary = tls_run["adversary"]
    jammed = _jammed(clean_dos, DOS_STEPS)
    assert jammed.size == 6 and not clean_dos["ca_received"][jammed].any()
    # Neither stolen certificate reads tx/auv/ca (only the attacker's does): nothing to copy.
    assert adversary.stolen[("controller/auv", "tx")] == 0 and adversary.stolen[("plant", "tx")] == 0
    assert adversary.sent[BYPASS] == 0
    # The plant's side heard no jammed step's packet, and nearly every other step's, once.
    heard = adversary.heard_steps["rx/auv/ca"]
    assert not heard & set(jammed.tolist()), sorted(heard & set(jammed.tolist()))
    assert adversary.heard["rx/auv/ca"] == len(heard) >= DOS_STEPS - jammed.size - EAR_SLACK
    assert 2 * DOS_STEPS - EAR_SLACK <= adversary.heard["tx"] <= 2 * DOS_STEPS  # both edges' packets went to the proxy
    assert _metrics(tls_run)["attacked_steps_ca"] == jammed.size
    got = load_npz(tls_run["out"] / "trajectory.npz")
    assert np.array_equal(got["ca_received"][jammed], clean_dos["ca_received"][jammed])
    assert np.array_equal(got["source"][jammed], clean_dos["source"][jammed])
    _assert_untouched(tls_run, clean_dos)


@pytest.mark.process
@pytest.mark.slow
def test_copying_around_the_proxy_unjams_an_insecure_run(insecure_run: dict[str, Any],
                                                         clean_dos: dict[str, np.ndarray]) -> None:
    assert insecure_run["adversary"].sent[BYPASS] > 0
    got = _insecure_trajectory(insecure_run)
    jammed = _jammed(clean_dos, got["source"].shape[0])
    assert jammed.size == 6
    # Every jammed packet reached the plant: applied, or dropped late when the copy lost its
    # race with the proxy's decision (then the plant had moved on to the next step).
    applied = set(jammed[got["ca_received"][jammed]].tolist())
    events = [json.loads(ln) for ln in (insecure_run["out"] / "events.jsonl").read_text().splitlines()]
    late = {int(e["reason"].split("step ")[1].split()[0]) for e in events
            if e["event"] == "drop" and e.get("code") == "late" and e.get("edge") == AUV_CA}
    assert set(jammed.tolist()) <= applied | late
    assert applied, "no jammed packet was applied"
    through = np.array(sorted(applied))
    assert np.all(got["source"][through] == 0)  # applied fresh, where the clean run had to buffer
    assert np.all(clean_dos["source"][through] != 0)
    assert _metrics(insecure_run)["attacked_steps_ca"] == jammed.size  # yet the metrics say attacked


# ----------------------------------------------------------------------------- 5: replay of an earlier run
@pytest.mark.process
@pytest.mark.slow
def test_replay_of_an_earlier_run_is_rejected(mac_run: dict[str, Any], tls_run: dict[str, Any], earlier: dict[str, Any],
                                              clean: dict[str, np.ndarray]) -> None:
    # The earlier run's torques differ from the clean run's: an accepted replay would show.
    assert not np.array_equal(load_npz(earlier["out"] / "trajectory.npz")["F_commanded"], clean["F_commanded"])
    assert mac_run["adversary"].sent[EARLIER_RUN] > 0
    _assert_untouched(mac_run, clean)
    drops = _forged_drops(mac_run)
    assert drops[("plant", AUV_CA)] > 0 and drops[("controller/auv", AUV_SC)] > 0
    _assert_nothing_through(tls_run, EARLIER_RUN, "rx/auv/ca", "rx/auv/sc")


@pytest.mark.process
@pytest.mark.slow
def test_replay_of_an_earlier_run_is_applied_in_an_insecure_run(insecure_run: dict[str, Any],
                                                                 earlier_insecure: dict[str, Any]) -> None:
    assert insecure_run["adversary"].sent[EARLIER_RUN] > 0
    got = _insecure_trajectory(insecure_run)["F_commanded"]
    old = load_npz(earlier_insecure["out"] / "trajectory.npz")["F_commanded"]
    window = np.array(STAGED[EARLIER_RUN])
    replayed = window[np.all(got[window] == old[window], axis=1)]
    assert replayed.size > 0, "no replayed torque was applied"
    before = np.arange(STAGED[FORGED_STATE].stop, window[0])  # the forged state moved it: its own torques
    assert not np.all(got[before] == old[before], axis=1).any()


# ----------------------------------------------------------------------------- 6: forged stop
@pytest.mark.process
@pytest.mark.slow
def test_forged_stop_is_rejected(mac_run: dict[str, Any], tls_run: dict[str, Any],
                                 clean: dict[str, np.ndarray]) -> None:
    assert mac_run["adversary"].sent[FORGED_STOP] > 0
    _assert_untouched(mac_run, clean)
    assert "left the run" not in mac_run["stderr"]
    for name, text in _logs(mac_run).items():
        assert f"dropped packet on {KEYS.clock()}: forged" in text, name
    assert _forged_drops(mac_run)[("plant", "ctl:clock")] > 0
    _assert_nothing_through(tls_run, FORGED_STOP, "clock")
    assert 3 * DOS_STEPS - EAR_SLACK <= tls_run["adversary"].heard["clock"] <= 3 * DOS_STEPS + 1  # ticks, stop


@pytest.mark.process
@pytest.mark.slow
def test_forged_stop_aborts_an_insecure_run(insecure_run: dict[str, Any]) -> None:
    assert insecure_run["adversary"].sent[FORGED_STOP] > 0
    assert insecure_run["returncode"] == 1
    m = _metrics(insecure_run)
    assert m["complete"] is False and m["error"]
    assert STAGED[FORGED_STOP].start <= m["steps"] < DOS_STEPS


# ----------------------------------------------------------------------------- 7: degenerate torque
@pytest.mark.process
@pytest.mark.slow
def test_degenerate_torque_is_rejected(mac_run: dict[str, Any], tls_run: dict[str, Any],
                                       clean: dict[str, np.ndarray]) -> None:
    assert mac_run["adversary"].sent[DEGENERATE] > 0
    _assert_untouched(mac_run, clean)  # the plant never raised: no handler error, no traceback
    assert "forged packet on auv/ca" in _logs(mac_run)["plant.log"]  # the MAC first: never parsed
    _assert_nothing_through(tls_run, DEGENERATE, "rx/auv/ca")


@pytest.mark.process
@pytest.mark.slow
def test_degenerate_torque_is_refused_by_the_schema_of_an_insecure_run(insecure_run: dict[str, Any]) -> None:
    sent = insecure_run["adversary"].sent[DEGENERATE]
    m = _metrics(insecure_run)
    assert 0 < m["drops_by_code"].get("shape_mismatch", 0) <= sent
    assert "handler_error" not in m["drops_by_code"]
    plant = _logs(insecure_run)["plant.log"]
    assert "has shape (0, 3)" in plant and "Traceback" not in plant
    assert m["steps"] >= STAGED[FORGED_STOP].start  # the plant lived until the forged stop


# ----------------------------------------------------------------------------- 9: stale replays
@pytest.mark.process
@pytest.mark.slow
def test_stale_replays_are_counted_apart(mac_run: dict[str, Any], tls_run: dict[str, Any],
                                         clean: dict[str, np.ndarray]) -> None:
    assert mac_run["adversary"].sent[STALE] > 0
    _assert_untouched(mac_run, clean)
    m = _metrics(mac_run)
    assert m["stale_packets"] > 0 and m["late_packets"] == 0  # replays are stale, never deadline misses
    assert m["drops_by_code"]["stale"] >= m["stale_packets"]
    _assert_nothing_through(tls_run, STALE, "rx/auv/ca", "rx/auv/sc")
    assert _metrics(tls_run)["stale_packets"] == 0


@pytest.mark.process
@pytest.mark.slow
def test_stale_replays_are_counted_apart_in_an_insecure_run(insecure_run: dict[str, Any]) -> None:
    assert insecure_run["adversary"].sent[STALE] > 0
    m = _metrics(insecure_run)
    assert m["stale_packets"] > 0 and m["drops_by_code"]["stale"] > 0


# ----------------------------------------------------------------------------- the transport itself
@pytest.mark.process
@pytest.mark.slow
def test_a_client_without_a_run_certificate_cannot_connect(tls_run: dict[str, Any]) -> None:
    assert sorted(tls_run["adversary"].refused) == ["foreign CA", "no certificate", "plain tcp"]


@pytest.mark.process
@pytest.mark.slow
def test_a_genuine_certificate_cannot_publish_or_read_another_roles_keys(tls_run: dict[str, Any]) -> None:
    adversary: Adversary = tls_run["adversary"]
    assert adversary.marked == {"plant": MARKED_TICKS, "controller/auv": MARKED_TICKS}
    assert adversary.sent[MARKED] == 5 * MARKED_TICKS * 2  # both thieves, on five keys
    assert not {key: n for key, n in adversary.forged_seen.items() if key[1] != TX_FORGERY}
    assert DOS_STEPS - EAR_SLACK <= adversary.heard["rx/auv/sc"] <= DOS_STEPS  # the ear was on the run
    assert adversary.stolen[("plant", "tx")] == 0  # the plant's certificate reads no tx key
    m = _metrics(tls_run)
    assert m["complete"] is True and m["dropped_invalid_packets"] == _own_key_forgeries(adversary)


@pytest.mark.process
@pytest.mark.slow
def test_a_stolen_certificate_on_its_own_key_is_stopped_by_the_mac(tls_run: dict[str, Any], mac_run: dict[str, Any],
                                                                   clean: dict[str, np.ndarray],
                                                                   clean_dos: dict[str, np.ndarray]) -> None:
    """The access control lets the controller's certificate put on tx/auv/ca and its status key
    (the plant's on tx/auv/sc and its own): the proxy forwards a tx forgery like the role's own
    packet (or jams it), and the receiver's MAC check drops it; the orchestrator's drops every
    forged status (a fake receipt, a fake "nothing sent"): counted, logged, trajectory bit-identical."""
    for run, ref in ((tls_run, clean_dos), (mac_run, clean)):
        adversary: Adversary = run["adversary"]
        assert 0 < _through_the_proxy(adversary) <= adversary.sent[TX_FORGERY]
        assert adversary.forged_seen[("rx/auv/ca", TX_FORGERY)] > 0 and adversary.forged_seen[("rx/auv/sc", TX_FORGERY)] > 0
        assert adversary.sent[STATUS_FORGERY] > 0
        _assert_untouched(run, ref)
        logs = _logs(run)
        assert "forged packet on auv/ca" in logs["plant.log"]
        assert "forged packet on auv/sc" in logs["controller_auv.log"]
        statuses = _forged_drops(run)
        assert statuses[(ROLE_ORCHESTRATOR, None)] > 0  # drops of the orchestrator name a key, not an edge
    adversary = tls_run["adversary"]
    m = _metrics(tls_run)
    assert m["drops_by_code"] == {"forged": _own_key_forgeries(adversary)}  # all the access control let through
    assert m["drops_by_role"][ROLE_ORCHESTRATOR] == {"forged": adversary.sent[STATUS_FORGERY]}
    jammed = int(clean_dos["ca_jammed"].sum())
    assert adversary.forged_seen[("rx/auv/ca", TX_FORGERY)] <= DOS_STEPS - jammed  # jammed like the rest


@pytest.mark.process
@pytest.mark.slow
def test_tls_run_is_bit_identical_to_the_in_process_harness(tls_run: dict[str, Any], tmp_path: Path) -> None:
    scn = load_scenario(DOS_SCENARIO).with_overrides(steps=DOS_STEPS)
    np.savez(tmp_path / "harness.npz", **run_in_process(scn).arrays())
    assert_identical(load_npz(tls_run["out"] / "trajectory.npz"), load_npz(tmp_path / "harness.npz"))


@pytest.mark.process
@pytest.mark.slow
def test_manifest_records_the_ca_fingerprint_and_no_key(tls_run: dict[str, Any], mac_run: dict[str, Any]) -> None:
    text = (tls_run["out"] / "manifest.json").read_text()
    security = json.loads(text)["security"]
    ca = x509.load_pem_x509_certificate((tls_run["secrets"] / "ca.pem").read_bytes())
    assert security["secure"] is True and security["mutual_tls"] is True
    assert security["ca_sha256"] == ca.fingerprint(hashes.SHA256()).hex()
    assert "PRIVATE KEY" not in text
    assert f"role credentials in {tls_run['secrets']}" in tls_run["stderr"]
    assert "insecure" not in tls_run["stderr"]
    # Local roles got their key rings from a private temporary directory: no key outlives the run.
    assert not (mac_run["out"] / "secrets").exists()


@pytest.mark.process
@pytest.mark.slow
def test_the_same_probes_get_through_an_insecure_run(insecure_run: dict[str, Any]) -> None:
    adversary: Adversary = insecure_run["adversary"]
    assert sorted(adversary.refused) == ["foreign CA", "no certificate"]  # TLS to a TCP port fails, plain TCP joins
    m = _metrics(insecure_run)
    assert adversary.heard["clock"] >= 3 * m["steps"] - EAR_SLACK  # an outsider hears the ticks
    assert sum(n for (ear, _), n in adversary.forged_seen.items() if ear == "rx/auv/ca") > 0  # it forges
    assert adversary.heard["tx"] > 0  # and snoops
    assert m["dropped_invalid_packets"] > 0 and m["authenticated"] is False
    assert json.loads((insecure_run["out"] / "manifest.json").read_text())["security"] == {"secure": False}
    warnings = [ln for ln in insecure_run["stderr"].splitlines() if "warning: insecure run" in ln]
    assert len(warnings) == 1


# ----------------------------------------------------------------------------- 8: SIGKILL of the orchestrator
@pytest.fixture(scope="module")
def killed_run(base: Path) -> Iterator[dict[str, Any]]:
    """A lockstep 300-step AUV run whose orchestrator is SIGKILLed after step 40 (roles forked from its zygote)."""
    yield from _killed_run(base / "killed", "killed", {})


@pytest.fixture(scope="module")
def killed_exec_run(base: Path) -> Iterator[dict[str, Any]]:
    """The same with roles started as fresh interpreters (``RRMPC_ROLE_START=exec``).

    The command lines of its roles are kept (``/proc/PID/cmdline``; a forked role's is its
    zygote's): started again, they are what an orphan of this run would be.
    """
    yield from _killed_run(base / "killed-exec", "killed-exec", {"RRMPC_ROLE_START": "exec"})


def _killed_run(out: Path, run_id: str, env: dict[str, str]) -> Iterator[dict[str, Any]]:
    listen = free_tcp_endpoint()
    proc = subprocess.Popen([*RRMPC, "run", SCENARIO, "--steps", "300", "--out", str(out), "--no-figures", "--quiet",
                             "--run-id", run_id, "--listen", listen], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, start_new_session=True, env={**os.environ, **env})
    pids: dict[str, int] = {}
    cmdlines: dict[str, list[str]] = {}
    try:
        wait_for_steps(out, 40, proc)
        pids = role_pids(out)
        cmdlines = {role: Path(f"/proc/{pid}/cmdline").read_bytes().decode().split("\0")[:-1]
                    for role, pid in pids.items()}
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)
        t_killed = time.monotonic()
        deadline = t_killed + 5.0
        while time.monotonic() < deadline and any(alive(p) for p in pids.values()):
            time.sleep(0.05)
        gone_after = time.monotonic() - t_killed
        survivors = [role for role, pid in pids.items() if alive(pid)]
    finally:
        _killpg(proc)
        for pid in pids.values():  # never leave an orphan behind, whatever the assertions say
            if alive(pid):
                os.kill(pid, signal.SIGKILL)
    try:
        assert not survivors, f"roles alive 5 s after the orchestrator was killed: {survivors}"
        yield {"out": out, "gone_after": gone_after, "pids": pids, "cmdlines": cmdlines, "listen": listen,
               "run_id": run_id}
    finally:  # the killed orchestrator could not remove its private credentials directory
        for cmd in cmdlines.values():
            if "--zenoh-config" in cmd:
                shutil.rmtree(Path(cmd[cmd.index("--zenoh-config") + 1]).parent, ignore_errors=True)


@pytest.mark.process
@pytest.mark.slow
def test_killed_orchestrator_takes_its_roles_with_it(killed_run: dict[str, Any]) -> None:
    out = killed_run["out"]
    assert killed_run["gone_after"] < 5.0
    assert not (out / "metrics.json").exists()  # the orchestrator never finished
    for log in (out / "logs").glob("*.log"):
        text = log.read_text()
        assert "the orchestrator of run" in text and "is gone" in text, (log.name, text[-500:])
        assert "Traceback" not in text


@pytest.mark.process
@pytest.mark.slow
def test_summarise_rebuilds_the_flushed_prefix_bit_for_bit(killed_run: dict[str, Any]) -> None:
    out = killed_run["out"]
    flushed = len(list(read_steps(out / STEPS_FILE)))
    assert 40 <= flushed < 300
    result = rrmpc("summarise", str(out))
    assert result.returncode == 0, result.stderr
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["complete"] is False and metrics["summarised"] is True
    assert metrics["completed_steps"] == metrics["steps"] == flushed
    rebuilt = load_npz(out / "trajectory.npz")
    clean = run_in_process(load_scenario(str(out / "scenario.toml"))).arrays()
    prefix = {key: (value if key == "edges" else value[: flushed + 1] if key in ("t", "x") else value[:flushed])
              for key, value in clean.items()}
    assert_identical(rebuilt, prefix)
    # A second summarise refuses to overwrite (bad input, exit 2) unless forced.
    again = rrmpc("summarise", str(out))
    assert again.returncode == 2 and again.stderr.count("\n") == 1
    assert rrmpc("summarise", str(out), "--force").returncode == 0


@pytest.mark.process
@pytest.mark.slow
def test_old_roles_never_join_a_new_run_with_the_same_id_and_port(killed_exec_run: dict[str, Any], base: Path,
                                                                  clean: dict[str, np.ndarray]) -> None:
    """The killed run's roles, started again from their own command lines (its certificates,
    key rings and nonce), against a new run with the same id and port: none joins."""
    out = base / "rejoined"
    # The killed run left its private credentials behind (a SIGKILLed orchestrator removes
    # nothing); the strongest orphan kept a copy, since the next local run removes them.
    secrets = {Path(cmd[cmd.index("--zenoh-config") + 1]).parent for cmd in killed_exec_run["cmdlines"].values()}
    (left,) = secrets
    kept = base / "kept-secrets"
    shutil.copytree(left, kept)
    cmdlines = {role: [str(kept / Path(a).name) if a.startswith(str(left)) else a for a in cmd]
                for role, cmd in killed_exec_run["cmdlines"].items()}
    proc = subprocess.Popen([*RRMPC, "run", SCENARIO, "--steps", str(STEPS), "--out", str(out), "--no-figures",
                             "--quiet", "--run-id", killed_exec_run["run_id"], "--listen", killed_exec_run["listen"]],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, start_new_session=True)
    old: dict[str, subprocess.Popen[str]] = {}
    try:
        wait_for_steps(out, 1, proc)  # the new run's router is up and its own roles joined
        assert not left.exists()  # the new local run removed the dead run's credentials
        for role, cmd in cmdlines.items():
            assert Path(cmd[cmd.index("--zenoh-config") + 1]).exists() and "--run-nonce" in cmd
            old[role] = subprocess.Popen([*cmd, "--connect-timeout", "3"], stdout=subprocess.DEVNULL,
                                         stderr=subprocess.PIPE, text=True, stdin=subprocess.DEVNULL,
                                         start_new_session=True)
        errors = {role: p.communicate(timeout=60)[1] for role, p in old.items()}
        _, stderr = proc.communicate(timeout=TIMEOUT_S)
    finally:
        for p in (proc, *old.values()):
            _killpg(p)
    for role, p in old.items():  # refused at connect: the new router's CA is not theirs
        assert p.returncode == 2, (role, errors[role])
        assert errors[role].count("\n") == 1 and "cannot open the Zenoh session" in errors[role], errors[role]
    assert proc.returncode == 0, stderr
    new_pids = role_pids(out)
    assert sorted(new_pids) == sorted(AUV_ROLES)
    assert not set(new_pids.values()) & {p.pid for p in old.values()}
    m = json.loads((out / "metrics.json").read_text())
    assert m["complete"] is True and m["dropped_invalid_packets"] == 0
    assert_identical(load_npz(out / "trajectory.npz"), clean)


class FakeOrchestrator:
    """A router serving a scenario reply for run ``run_id`` with nonce ``nonce`` (and its token)."""

    def __init__(self, run_id: str, nonce: str, token: bool = True) -> None:
        self.endpoint = free_tcp_endpoint()
        self.keys = Keys(run_id)
        self.bus = ZenohBus(zenoh_config(mode="router", listen=[self.endpoint]), connect_timeout_s=0.0)
        if token:
            self.bus.declare_token(self.keys.alive(ROLE_ORCHESTRATOR))
        scn = load_scenario(SCENARIO).with_overrides(steps=5)
        reply = {"scenario_toml": scn.to_toml(), "run_id": run_id, "run_nonce": nonce}
        self.bus.serve(self.keys.scenario(), encode_control("scenario", reply, run_id))
        self.status: list[tuple[str, str]] = []
        self.bus.subscribe(self.keys.status_all(), self._on_status)

    def _on_status(self, key: str, payload: bytes) -> None:
        self.status.append((self.keys.role_from_status_key(key), decode_control(payload, self.keys.run_id)[0]))

    def role(self, *extra: str) -> subprocess.Popen[str]:
        return subprocess.Popen([*ROLE, "--role", "attacker", "--run-id", self.keys.run_id, "--mode", "client",
                                 "--connect", self.endpoint, "--connect-timeout", "20", *extra],
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)


def _finish(proc: subprocess.Popen[str], timeout_s: float = 60.0) -> tuple[int, str]:
    try:
        _, stderr = proc.communicate(timeout=timeout_s)
    finally:
        _killpg(proc)
    return proc.returncode, stderr


def test_role_refuses_a_run_it_was_not_started_for() -> None:
    """The run nonce, without TLS in the way: an old role reaching a new run with its id and port."""
    fake = FakeOrchestrator("same-id", nonce="a" * 32)
    try:
        code, stderr = _finish(fake.role("--run-nonce", "b" * 32))
    finally:
        fake.bus.close()
    assert code == 2, stderr
    errors = [ln for ln in stderr.splitlines() if "error:" in ln]
    assert len(errors) == 1 and "run nonce mismatch" in errors[0], stderr
    assert not any(kind == "ready" for _, kind in fake.status)  # it never joined


def test_role_without_orchestrator_fails_fast() -> None:
    fake = FakeOrchestrator("lonely", nonce="a" * 32, token=False)  # a router, but no orchestrator token
    try:
        code, stderr = _finish(fake.role("--run-nonce", "a" * 32, "--orchestrator-timeout", "1"))
    finally:
        fake.bus.close()
    assert code == 2, stderr
    errors = [ln for ln in stderr.splitlines() if "error:" in ln]
    assert len(errors) == 1 and "no orchestrator of run lonely" in errors[0], stderr


def test_role_ends_when_the_orchestrator_token_goes() -> None:
    fake = FakeOrchestrator("goner", nonce="c" * 32)
    proc = fake.role("--run-nonce", "c" * 32)
    try:
        deadline = time.monotonic() + 120
        while ("attacker", "ready") not in fake.status:  # the nonce matched: it joined
            if time.monotonic() > deadline or proc.poll() is not None:
                pytest.fail(f"the role never became ready (code {proc.poll()})")
            fake.bus.dispatch(0.1)
    finally:
        fake.bus.close()  # the token goes with the router's session
    code, stderr = _finish(proc)
    assert code == 3, stderr
    lines = [ln for ln in stderr.splitlines() if ln.strip() and "WARNING" not in ln and "INFO" not in ln]
    assert len(lines) == 1 and "the orchestrator of run goner is gone" in lines[0], stderr
