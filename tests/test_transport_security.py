"""Authenticated transport and access control (Zenoh's mTLS and ACL), probed as an outsider would.

Unit level: the per-run CA and role certificates, file permissions, the ACL derived from
a layout, and one live router on loopback where a forged put is provably not delivered.

Process level (a short auv-nominal lockstep run, roles started by the test against
``rrmpc run --launch external``), with extra Zenoh clients on loopback:

(a) a client without a certificate of the run's CA (none, a foreign CA's, plain TCP) cannot
    open a session at all;
(b) a client holding the plant's genuine certificate cannot put on another role's keys
    (rx/auv/ca, the clock, tx/auv/ca, the controller's status) nor read tx/**: no
    subscriber ever sees a forged byte, and no role counts a dropped packet;
(c) the trajectory is bit-identical to the in-process harness;
(d) the same probe against ``--insecure`` gets through (a tcp client hears the clock,
    snoops tx/**, and its forged packets reach the plant, which counts the drops).
"""

from __future__ import annotations

import json
import os
import stat
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import zenoh
from cryptography import x509
from cryptography.hazmat.primitives import hashes
from cryptography.x509.oid import NameOID
from runs import RRMPC, assert_identical, load_npz

from rrmpc.orchestrator.harness import run_in_process
from rrmpc.orchestrator.scenarios import load_scenario
from rrmpc.orchestrator.system import get
from rrmpc.scenario import scenario_from_text
from rrmpc.wire.auth import keyring_filename
from rrmpc.wire.errors import ConfigError
from rrmpc.wire.keys import Keys
from rrmpc.wire.security import (
    access_control,
    create_run_secrets,
    load_run_secrets,
    role_file_stem,
    router_config,
    tls_endpoint,
)
from rrmpc.wire.session import free_tcp_endpoint

AUV_ROLES = ("plant", "controller/auv", "attacker")
MARKER = b"forged-by-the-probe"


def _open(conf: dict[str, Any]) -> zenoh.Session:
    return zenoh.open(zenoh.Config.from_json5(json.dumps(conf)))


def _client_conf(path: Path) -> dict[str, Any]:
    return json.loads(path.read_text())


def _auv_acl(keys: Keys) -> dict[str, Any]:
    layout = get("auv").layout(load_scenario("auv-nominal"))
    return access_control(keys, layout.roles, layout.senders, layout.receivers)


def _rule_keys(acl: dict[str, Any], rule_id: str) -> set[str]:
    (rule,) = [r for r in acl["rules"] if r["id"] == rule_id]
    return set(rule["key_exprs"])


# --------------------------------------------------------------------------- unit: credentials
def test_run_secrets_are_private_and_chain_to_the_run_ca(tmp_path: Path) -> None:
    roles = ("plant", "controller/auv", "controller/veh/3", "attacker")
    secrets = create_run_secrets(tmp_path / "secrets", roles, "tls/127.0.0.1:7447", hosts=("orchestrator-svc",))
    assert stat.S_IMODE(os.stat(secrets.directory).st_mode) == 0o700
    files = sorted(p.name for p in secrets.directory.iterdir())
    assert files == sorted(["ca.pem", "ca.sha256", "orchestrator.pem", "orchestrator.key",
                            *(f"{role_file_stem(r)}.{ext}" for r in roles for ext in ("pem", "key", "json5"))])
    for p in secrets.directory.iterdir():
        assert stat.S_IMODE(os.stat(p).st_mode) == 0o600, p.name
    ca = x509.load_pem_x509_certificate(secrets.ca_certificate.read_bytes())
    assert secrets.ca_fingerprint == ca.fingerprint(hashes.SHA256()).hex()
    assert not any("CA" in p.name and p.suffix == ".key" for p in secrets.directory.iterdir())  # CA key never written
    for role in (*roles, "orchestrator"):
        cred = secrets.roles.get(role, secrets.router)
        cert = x509.load_pem_x509_certificate(cred.certificate.read_bytes())
        cert.verify_directly_issued_by(ca)
        assert cert.subject.get_attributes_for_oid(NameOID.COMMON_NAME)[0].value == role
    router_cert = x509.load_pem_x509_certificate(secrets.router.certificate.read_bytes())
    san = router_cert.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
    assert {"localhost", "orchestrator-svc"} <= set(san.get_values_for_type(x509.DNSName))
    assert "127.0.0.1" in {str(ip) for ip in san.get_values_for_type(x509.IPAddress)}
    conf = _client_conf(secrets.roles["controller/veh/3"].config)
    assert conf["mode"] == "client" and conf["connect"]["endpoints"] == ["tls/127.0.0.1:7447"]
    tls = conf["transport"]["link"]["tls"]
    assert tls["enable_mtls"] is True and tls["connect_certificate"].endswith("controller_veh_3.pem")
    assert conf["transport"]["link"]["protocols"] == ["tls"]
    zenoh.Config.from_json5(json.dumps(conf))  # Zenoh accepts every key
    again = load_run_secrets(secrets.directory, roles)
    assert again.ca_fingerprint == secrets.ca_fingerprint and again.roles == secrets.roles


def test_endpoints_become_tls() -> None:
    assert tls_endpoint("tcp/127.0.0.1:7447") == "tls/127.0.0.1:7447"
    assert tls_endpoint("tls/[::1]:9") == "tls/[::1]:9"
    with pytest.raises(ConfigError, match="invalid endpoint"):
        tls_endpoint("127.0.0.1:7447")


# --------------------------------------------------------------------------- unit: ACL
def test_auv_acl_gives_each_role_only_its_own_keys() -> None:
    keys = Keys("r1")
    acl = _auv_acl(keys)
    assert acl["enabled"] is True and acl["default_permission"] == "deny"
    assert all(r["permission"] == "allow" for r in acl["rules"])
    assert _rule_keys(acl, "plant:publish") == {keys.status("plant"), keys.tx("auv/sc")}
    assert _rule_keys(acl, "controller/auv:publish") == {keys.status("controller/auv"), keys.tx("auv/ca")}
    assert _rule_keys(acl, "attacker:publish") == {keys.status("attacker"), keys.rx("auv/ca"), keys.rx("auv/sc")}
    assert _rule_keys(acl, "plant:subscribe") == {keys.clock(), keys.rx("auv/ca")}
    assert _rule_keys(acl, "controller/auv:deliver") == {keys.clock(), keys.rx("auv/sc")}
    assert _rule_keys(acl, "attacker:deliver") == {keys.clock(), keys.tx_all()}
    assert _rule_keys(acl, "plant:alive") == {keys.alive("plant")}
    assert _rule_keys(acl, "orchestrator:publish") == {keys.clock()}
    subjects = {s["id"]: s["cert_common_names"] for s in acl["subjects"]}
    assert subjects == {f"role:{r}": [r] for r in (*AUV_ROLES, "orchestrator")}
    # Nobody but the orchestrator may put on the clock, nobody but the attacker on rx.
    for rule in acl["rules"]:
        if "put" in rule["messages"] and rule["flows"] == ["ingress"] and not rule["id"].startswith("orchestrator:"):
            assert keys.clock() not in rule["key_exprs"]
            if not rule["id"].startswith("attacker:"):
                assert not any("/data/rx/" in k for k in rule["key_exprs"])


def test_fleet_acl_follows_the_graph() -> None:
    scn = load_scenario("fleet-thesis")
    layout = get("fleet").layout(scn)
    keys = Keys("f1")
    acl = access_control(keys, layout.roles, layout.senders, layout.receivers)
    me = "controller/veh/2"
    vehicles = scn.data["fleet"]["vehicles"]
    listeners = [i for i, v in enumerate(vehicles, start=1) if 2 in v["neighbors"]]
    assert _rule_keys(acl, f"{me}:publish") == {keys.status(me), keys.tx("veh/2/ca"), keys.mode(me),
                                                *(keys.tx(f"veh/2->{i}") for i in listeners)}
    others = [r for r in layout.roles if r.startswith("controller/") and r != me]
    assert _rule_keys(acl, f"{me}:deliver") == {keys.clock(), keys.rx("veh/2/sc"), *(keys.mode(r) for r in others),
                                                *(keys.rx(f"veh/{j}->2") for j in vehicles[1]["neighbors"])}
    assert keys.mode_all() in _rule_keys(acl, f"{me}:subscribe")
    assert _rule_keys(acl, "plant:publish") == {keys.status("plant"), *(keys.tx(f"veh/{i}/sc")
                                                                         for i in range(1, len(vehicles) + 1))}


def test_acl_refuses_an_edge_without_a_sender() -> None:
    with pytest.raises(ConfigError, match="no sender of edge auv/ca"):
        access_control(Keys("r1"), AUV_ROLES, {"auv/sc": "plant"}, {"auv/sc": ("controller/auv",),
                                                                     "auv/ca": ("plant",)})
    with pytest.raises(ConfigError, match="not one of the run's roles"):
        access_control(Keys("r1"), AUV_ROLES, {"auv/sc": "ghost"}, {"auv/sc": ("controller/auv",)})


def test_security_section_of_a_scenario() -> None:
    base = '[scenario]\nsystem = "auv"\nsteps = 3\n'
    assert scenario_from_text(base, "t").security.insecure is False
    assert scenario_from_text(base + "[security]\ninsecure = true\n", "t").security.insecure is True
    with pytest.raises(ConfigError, match="security.insecure: expected true or false"):
        scenario_from_text(base + "[security]\ninsecure = 1\n", "t")
    with pytest.raises(ConfigError, match="security"):
        scenario_from_text(base + "[security]\nverify = true\n", "t")


# --------------------------------------------------------------------------- unit: a live router
def test_live_router_drops_a_forged_put_and_delivers_the_genuine_one(tmp_path: Path) -> None:
    """A plant-certified client puts on rx/auv/ca; a plant-certified subscriber never sees it.

    No timing: the forger's query round trip to the router proves the router handled the
    forged put before it publishes the control message itself, so had the put been
    forwarded it would have arrived first."""
    keys = Keys("live")
    endpoint = tls_endpoint(free_tcp_endpoint())
    secrets = create_run_secrets(tmp_path / "s", AUV_ROLES, endpoint)
    router = _open(router_config(secrets, endpoint, _auv_acl(keys)))
    router.declare_queryable(keys.scenario(), lambda q: q.reply(keys.scenario(), b"scenario"))
    seen: list[bytes] = []
    arrived = threading.Event()

    def on_sample(sample: zenoh.Sample) -> None:
        seen.append(sample.payload.to_bytes())
        if seen[-1] == b"control":
            arrived.set()

    try:
        observer = _open(_client_conf(secrets.roles["plant"].config))
        observer.declare_subscriber(keys.rx("auv/ca"), on_sample)
        forger = _open(_client_conf(secrets.roles["plant"].config))
        genuine = _open(_client_conf(secrets.roles["attacker"].config))
        assert [r.ok.payload.to_bytes() for r in observer.get(keys.scenario(), timeout=10.0) if r.ok] == [b"scenario"]
        forger.put(keys.rx("auv/ca"), MARKER)
        assert [r.ok.payload.to_bytes() for r in forger.get(keys.scenario(), timeout=10.0) if r.ok] == [b"scenario"]
        router.put(keys.rx("auv/ca"), b"control")
        assert arrived.wait(30.0)
        genuine.put(keys.rx("auv/ca"), b"genuine")
        while b"genuine" not in seen:
            assert [r.ok for r in genuine.get(keys.scenario(), timeout=10.0) if r.ok]
        assert MARKER not in seen and seen[:1] == [b"control"]
        for s in (observer, forger, genuine):
            s.close()
    finally:
        router.close()


# --------------------------------------------------------------------------- process level
class Probe:
    """Extra clients of a running run: outsiders trying to connect, observers, a forger."""

    def __init__(self, keys: Keys, endpoint: str, secrets_dir: Path | None) -> None:
        self.keys, self.endpoint, self.secrets_dir = keys, endpoint, secrets_dir
        self.refused: dict[str, str] = {}
        self.ticks = 0
        self.forged_seen = 0
        self.snooped = 0
        self.forged_sent = 0
        self.sessions: list[zenoh.Session] = []
        self.lock = threading.Lock()

    def conf(self, role: str) -> dict[str, Any]:
        if self.secrets_dir is None:
            return {"mode": "client", "connect": {"endpoints": [self.endpoint]},
                    "scouting": {"multicast": {"enabled": False}}}
        return _client_conf(self.secrets_dir / f"{role_file_stem(role)}.json5")

    def try_outsiders(self, foreign: Path) -> None:
        """(a): no certificate, a certificate of another CA, plain TCP."""
        host_port = self.endpoint.split("/", 1)[1]
        attempts = {
            "no certificate": {"mode": "client", "connect": {"endpoints": [f"tls/{host_port}"]},
                               "transport": {"link": {"tls": {"root_ca_certificate": str(foreign / "ca.pem")}}}},
            "foreign CA": _client_conf(foreign / "plant.json5"),
            "plain tcp": {"mode": "client", "connect": {"endpoints": [f"tcp/{host_port}"]}},
        }
        for name, conf in attempts.items():
            conf["scouting"] = {"multicast": {"enabled": False}}
            try:
                s = _open(conf)
            except zenoh.ZError as exc:
                self.refused[name] = str(exc).splitlines()[0]
            else:
                self.sessions.append(s)

    def attach(self) -> None:
        """(b)/(d): observers with genuine certificates and a forger with the plant's."""
        keys = self.keys
        forger = _open(self.conf("plant"))
        observer = _open(self.conf("plant"))
        snoop = _open(self.conf("plant"))
        sensor_side = _open(self.conf("controller/auv"))
        tx_side = _open(self.conf("attacker"))
        self.sessions += [forger, observer, snoop, sensor_side, tx_side]
        targets = [keys.rx("auv/ca"), keys.rx("auv/sc"), keys.clock(), keys.tx("auv/ca"), keys.status("controller/auv")]

        def on_clock(sample: zenoh.Sample) -> None:
            payload = sample.payload.to_bytes()
            with self.lock:
                if payload == MARKER:
                    self.forged_seen += 1
                    return
                self.ticks += 1
                forge = self.forged_sent < 40
                self.forged_sent += forge
            if forge:
                for key in targets:
                    forger.put(key, MARKER)

        def on_data(sample: zenoh.Sample) -> None:
            with self.lock:
                self.forged_seen += sample.payload.to_bytes() == MARKER

        def on_snoop(sample: zenoh.Sample) -> None:
            with self.lock:
                self.snooped += 1

        observer.declare_subscriber(keys.clock(), on_clock)
        observer.declare_subscriber(keys.rx("auv/ca"), on_data)
        sensor_side.declare_subscriber(keys.rx("auv/sc"), on_data)
        tx_side.declare_subscriber(keys.tx_all(), on_data)
        snoop.declare_subscriber(keys.tx_all(), on_snoop)

    def close(self) -> None:
        for s in self.sessions:
            s.close()


STEPS = 60


def _probed_run(base: Path, insecure: bool) -> dict[str, Any]:
    out = base / "run"
    secrets_dir = base / "secrets"
    run_id = f"probe-{'open' if insecure else 'tls'}-{os.getpid()}"
    listen = free_tcp_endpoint()
    cmd = [*RRMPC, "run", "auv-nominal", "--steps", str(STEPS), "--out", str(out), "--no-figures", "--quiet",
           "--launch", "external", "--listen", listen, "--run-id", run_id, "--secrets-dir", str(secrets_dir)]
    orch = subprocess.Popen([*cmd, *(["--insecure"] if insecure else [])], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, stdin=subprocess.DEVNULL)
    endpoint = listen if insecure else tls_endpoint(listen)
    roles: list[subprocess.Popen[bytes]] = []
    probe = Probe(Keys(run_id), endpoint, None if insecure else secrets_dir)
    try:
        if not insecure:
            while not (secrets_dir / "router.json5").exists():
                assert orch.poll() is None, orch.communicate()
                time.sleep(0.1)
        foreign = create_run_secrets(base / "foreign", AUV_ROLES, endpoint).directory
        for attempt in range(100):  # the router may not be listening yet
            try:
                probe.attach()
                break
            except zenoh.ZError:
                assert orch.poll() is None and attempt < 99, orch.communicate()
                time.sleep(0.2)
        probe.try_outsiders(foreign)
        for role in AUV_ROLES:
            role_cmd = [sys.executable, "-m", "rrmpc.orchestrator.role", "--role", role, "--run-id", run_id,
                        "--mode", "client", "--connect", endpoint]
            if not insecure:
                role_cmd += ["--zenoh-config", str(secrets_dir / f"{role_file_stem(role)}.json5"),
                             "--keys", str(secrets_dir / keyring_filename(role))]
            roles.append(subprocess.Popen(role_cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                          stdin=subprocess.DEVNULL))
        stdout, stderr = orch.communicate(timeout=600)
        for p in roles:
            p.wait(timeout=60)
    finally:
        probe.close()
        for p in (orch, *roles):
            if p.poll() is None:
                p.kill()
                p.wait()
    assert orch.returncode == 0, stderr
    return {"out": out, "probe": probe, "stderr": stderr, "secrets": secrets_dir}


@pytest.fixture(scope="module")
def secure_run(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    return _probed_run(tmp_path_factory.mktemp("secure"), insecure=False)


@pytest.fixture(scope="module")
def insecure_run(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    return _probed_run(tmp_path_factory.mktemp("insecure"), insecure=True)


@pytest.mark.process
def test_a_client_without_a_run_certificate_cannot_connect(secure_run: dict[str, Any]) -> None:
    probe: Probe = secure_run["probe"]
    assert sorted(probe.refused) == ["foreign CA", "no certificate", "plain tcp"]


@pytest.mark.process
def test_a_genuine_certificate_cannot_publish_or_read_another_roles_keys(secure_run: dict[str, Any]) -> None:
    probe: Probe = secure_run["probe"]
    assert probe.ticks == 3 * STEPS + 1  # the observer really was on the run: every tick and the stop
    assert probe.forged_sent == 40  # 40 ticks x 5 keys forged
    assert probe.forged_seen == 0
    assert probe.snooped == 0  # the plant's certificate reads no tx key
    metrics = json.loads((secure_run["out"] / "metrics.json").read_text())
    assert metrics["complete"] is True and metrics["dropped_invalid_packets"] == 0


@pytest.mark.process
def test_secure_run_is_bit_identical_to_the_in_process_harness(secure_run: dict[str, Any], tmp_path: Path) -> None:
    scn = load_scenario("auv-nominal").with_overrides(steps=STEPS)
    np.savez(tmp_path / "harness.npz", **run_in_process(scn).arrays())
    assert_identical(load_npz(secure_run["out"] / "trajectory.npz"), load_npz(tmp_path / "harness.npz"))


@pytest.mark.process
def test_manifest_records_the_ca_fingerprint_and_no_key(secure_run: dict[str, Any]) -> None:
    text = (secure_run["out"] / "manifest.json").read_text()
    security = json.loads(text)["security"]
    ca = x509.load_pem_x509_certificate((secure_run["secrets"] / "ca.pem").read_bytes())
    assert security["secure"] is True and security["mutual_tls"] is True
    assert security["ca_sha256"] == ca.fingerprint(hashes.SHA256()).hex()
    assert "PRIVATE KEY" not in text
    assert f"role credentials in {secure_run['secrets']}" in secure_run["stderr"]
    assert "insecure" not in secure_run["stderr"]


@pytest.mark.process
def test_the_same_probe_gets_through_an_insecure_run(insecure_run: dict[str, Any]) -> None:
    probe: Probe = insecure_run["probe"]
    assert sorted(probe.refused) == ["foreign CA", "no certificate"]  # TLS to a TCP port fails, plain TCP joins
    assert probe.ticks == 3 * STEPS + 1  # an outsider hears every tick
    assert probe.forged_seen > 0 and probe.snooped > 0
    metrics = json.loads((insecure_run["out"] / "metrics.json").read_text())
    assert metrics["dropped_invalid_packets"] > 0  # the roles received the forged bytes (and dropped them)
    assert json.loads((insecure_run["out"] / "manifest.json").read_text())["security"] == {"secure": False}
    warnings = [ln for ln in insecure_run["stderr"].splitlines() if "warning: insecure run" in ln]
    assert len(warnings) == 1
