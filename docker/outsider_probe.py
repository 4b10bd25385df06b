"""An outsider on a compose demo's network, run by docker/compose-outsider.sh.

Runs inside a throw-away rrmpc:latest container that is none of the run's roles
(``python - < docker/outsider_probe.py``). Settings come from the environment:

  PROBE      ``outsider`` (default) or ``control``
  ROUTER     the orchestrator's host:port on the network (``orchestrator:7447``)
  RUN_ID     the run id (``compose``); SCENARIO its scenario name, for the edge keys
  RUN_CA     (outsider) the run's CA certificate, PEM: a certificate is public, so an
             outsider may well have it; the CA's key never leaves the orchestrator
  OBSERVE_S  seconds an opened session listens (default 2)
  ROLE       (control) whose credentials in /secrets the control uses (default attacker)
  HEAR       (control) what it must hear: ``tx`` (default: every data packet, which the
             attacker proxy may receive) or ``clock`` (the clock, which every role may:
             the control on a router whose roles are controllers)
  CONTROL_WAIT_S  (control) how long it waits for the first of them (default 60)

``outsider`` tries four sessions: plain TCP; TLS trusting the run's CA without a client
certificate; TLS with a client certificate named ``plant`` from a CA of its own; the same
certificate trusting only its own CA. Any session that opens subscribes ``**`` (data and
liveliness), asks for the scenario and puts a marker on every rx key, the clock and every
status key. One JSON line per attempt; exit 1 if any session opened, else 0.

``control`` is the positive control (the run's own credentials of ROLE, as a thief would
use them, from the secrets volume mounted read-only): it must open and see the run's tx
packets (or clock ticks, HEAR), which shows the router was up and the probe able to tell;
exit 0 if it saw any, 3 otherwise.
"""

from __future__ import annotations

import datetime
import json
import os
import re
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import zenoh
from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import NameOID

from rrmpc.wire.keys import Keys

MARKER = b"outsider-probe"
ROLES = ("plant", "attacker", "controller/auv", *(f"controller/veh/{i}" for i in range(1, 9)))
EDGES = ("auv/sc", "auv/ca", *(f"veh/{i}/{k}" for i in range(1, 9) for k in ("sc", "ca")))


def edges_of(scenario: str | None) -> tuple[str, ...]:
    """The run's attackable edges (from the built-in scenario), else a generic list."""
    if scenario:
        try:
            from rrmpc.orchestrator.scenarios import load_scenario
            from rrmpc.orchestrator.system import system_of

            scn = load_scenario(scenario)
            return tuple(system_of(scn).layout(scn).senders)
        except Exception:  # a mounted scenario file: fall back to the generic list
            pass
    return EDGES


def own_credentials(directory: Path) -> tuple[Path, Path, Path]:
    """A CA of the outsider's own and a client certificate ``CN=plant`` it signs."""
    now = datetime.datetime.now(datetime.UTC)
    ca_key, key = ec.generate_private_key(ec.SECP256R1()), ec.generate_private_key(ec.SECP256R1())
    ca_name = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, "rrmpc run CA")])

    def cert(subject: x509.Name, public: Any, ca: bool) -> x509.Certificate:
        return (x509.CertificateBuilder().subject_name(subject).issuer_name(ca_name).public_key(public)
                .serial_number(x509.random_serial_number()).not_valid_before(now - datetime.timedelta(hours=1))
                .not_valid_after(now + datetime.timedelta(days=1))
                .add_extension(x509.BasicConstraints(ca=ca, path_length=None), critical=True)
                .sign(ca_key, hashes.SHA256()))

    pem = serialization.Encoding.PEM
    paths = directory / "own-ca.pem", directory / "plant.pem", directory / "plant.key"
    paths[0].write_bytes(cert(ca_name, ca_key.public_key(), True).public_bytes(pem))
    paths[1].write_bytes(cert(x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, "plant")]),
                              key.public_key(), False).public_bytes(pem))
    paths[2].write_bytes(key.private_bytes(pem, serialization.PrivateFormat.PKCS8, serialization.NoEncryption()))
    return paths


def tls(ca: Path, cert: Path | None = None, key: Path | None = None) -> dict[str, Any]:
    conf: dict[str, Any] = {"root_ca_certificate": str(ca)}
    if cert is not None and key is not None:
        conf.update(connect_certificate=str(cert), connect_private_key=str(key))
    return {"link": {"protocols": ["tls"], "tls": conf}}


def client(endpoint: str, transport: dict[str, Any] | None = None) -> dict[str, Any]:
    conf: dict[str, Any] = {"mode": "client", "connect": {"endpoints": [endpoint]},
                            "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}}}
    if transport is not None:
        conf["transport"] = transport
    return conf


def open_session(conf: dict[str, Any]) -> tuple[zenoh.Session | None, str]:
    try:
        return zenoh.open(zenoh.Config.from_json5(json.dumps(conf))), "opened"
    except zenoh.ZError as exc:
        return None, re.sub(r"\s+at\s+\S+\.rs:\d+\.?", "", " ".join(str(exc).split()))[:200]


def intrude(session: zenoh.Session, keys: Keys, edges: tuple[str, ...], observe_s: float) -> dict[str, int]:
    """What an opened session can see and do: counts of samples, tokens, replies, puts."""
    seen = {"samples": 0, "tokens": 0, "replies": 0, "puts": 0}
    lock = threading.Lock()

    def count(what: str) -> Any:
        def on_sample(_sample: zenoh.Sample) -> None:
            with lock:
                seen[what] += 1
        return on_sample

    subs = [session.declare_subscriber("**", count("samples")),
            session.liveliness().declare_subscriber("**", count("tokens"), history=True)]
    seen["replies"] = sum(r.ok is not None for r in session.get(keys.scenario(), timeout=1.0))
    deadline = time.monotonic() + observe_s
    targets = [*(keys.rx(e) for e in edges), *keys.clocks(), *(keys.status(r) for r in ROLES)]
    while time.monotonic() < deadline:
        for key in targets:
            session.put(key, MARKER)
            seen["puts"] += 1
        time.sleep(0.1)
    for s in subs:
        s.undeclare()
    return seen


def outsider(keys: Keys, router: str, edges: tuple[str, ...], observe_s: float) -> int:
    run_ca = os.environ.get("RUN_CA", "")
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        (d / "run-ca.pem").write_text(run_ca)
        own_ca, cert, key = own_credentials(d)
        attempts = {
            "plain tcp": client(f"tcp/{router}"),
            "tls, run CA trusted, no client certificate": client(f"tls/{router}", tls(d / "run-ca.pem")),
            "tls, run CA trusted, client certificate CN=plant of another CA":
                client(f"tls/{router}", tls(d / "run-ca.pem", cert, key)),
            "tls, own CA only, client certificate CN=plant": client(f"tls/{router}", tls(own_ca, cert, key)),
        }
        if not run_ca.strip():
            print(json.dumps({"probe": "outsider", "note": "no RUN_CA given: the run-CA attempts trust nothing"}))
        breached = 0
        for name, conf in attempts.items():
            session, outcome = open_session(conf)
            line: dict[str, Any] = {"probe": "outsider", "attempt": name, "connected": session is not None}
            if session is None:
                line["refused"] = outcome
            else:
                breached += 1
                line.update(intrude(session, keys, edges, observe_s))
                session.close()
            print(json.dumps(line), flush=True)
    return 1 if breached else 0


def control(keys: Keys, router: str, role: str, observe_s: float, hear: str = "tx") -> int:
    stem = role.replace("/", "_")
    conf = json.loads(Path(f"/secrets/{stem}.json5").read_text())
    conf["connect"] = {"endpoints": [f"tls/{router}"]}
    session, outcome = open_session(conf)
    line: dict[str, Any] = {"probe": "control", "role": role, "router": router, "hear": hear,
                            "connected": session is not None}
    if session is None:
        line["refused"] = outcome
        print(json.dumps(line), flush=True)
        return 3
    got = threading.Event()
    n = [0]

    def on_sample(_sample: zenoh.Sample) -> None:
        n[0] += 1
        got.set()

    sub = session.declare_subscriber(keys.clock() if hear == "clock" else keys.tx_all(), on_sample)
    # Up to CONTROL_WAIT_S for the first one: a large fleet's controllers build their NLPs
    # for a while before the first step, on a busy machine for tens of seconds.
    got.wait(max(observe_s, float(os.environ.get("CONTROL_WAIT_S", "60"))))
    time.sleep(0.2)
    sub.undeclare()
    session.close()
    line[f"{hear}_samples"] = n[0]
    print(json.dumps(line), flush=True)
    return 0 if n[0] else 3


def main() -> int:
    keys = Keys(os.environ.get("RUN_ID", "compose"))
    router = os.environ.get("ROUTER", "orchestrator:7447")
    observe_s = float(os.environ.get("OBSERVE_S", "2"))
    if os.environ.get("PROBE", "outsider") == "control":
        return control(keys, router, os.environ.get("ROLE", "attacker"), observe_s, os.environ.get("HEAR", "tx"))
    return outsider(keys, router, edges_of(os.environ.get("SCENARIO")), observe_s)


if __name__ == "__main__":
    sys.exit(main())
