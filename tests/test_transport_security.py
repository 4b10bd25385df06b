"""Authenticated transport and access control (Zenoh's mTLS and ACL), at unit level.

The per-run CA and role certificates, file permissions, the ACL derived from a layout,
and one live router on loopback where a forged put is provably not delivered. A whole
run probed over this transport (outsiders refused at connect, stolen genuine certificates
confined to their own keys, the same probes getting through ``--insecure``) is in
test_adversary.py.
"""

from __future__ import annotations

import json
import os
import stat
import threading
from pathlib import Path
from typing import Any

import pytest
import zenoh
from cryptography import x509
from cryptography.hazmat.primitives import hashes
from cryptography.x509.oid import NameOID
from runs import open_zenoh

from rrmpc.orchestrator.scenarios import load_scenario
from rrmpc.orchestrator.system import get
from rrmpc.scenario import scenario_from_text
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
    assert _rule_keys(acl, "plant:subscribe") == {keys.clock(), keys.actuation_clock(), keys.rx("auv/ca")}
    assert _rule_keys(acl, "controller/auv:deliver") == {keys.clock(), keys.rx("auv/sc")}
    assert _rule_keys(acl, "attacker:deliver") == {keys.clock(), keys.tx_all()}
    assert _rule_keys(acl, "plant:alive") == {keys.alive("plant")}
    assert _rule_keys(acl, "orchestrator:publish") == {keys.clock(), keys.actuation_clock()}
    subjects = {s["id"]: s["cert_common_names"] for s in acl["subjects"]}
    assert subjects == {f"role:{r}": [r] for r in (*AUV_ROLES, "orchestrator")}
    # Nobody but the orchestrator may put on the clock, nobody but the attacker on rx.
    for rule in acl["rules"]:
        if "put" in rule["messages"] and rule["flows"] == ["ingress"] and not rule["id"].startswith("orchestrator:"):
            assert not set(keys.clocks()) & set(rule["key_exprs"])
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
    assert _rule_keys(acl, f"{me}:publish") == {keys.status(me), keys.tx("veh/2/ca"),
                                                *(keys.tx(f"veh/2->{i}") for i in listeners)}
    # Nothing from the other vehicles but their sequences: the dual-mode flags go to the
    # orchestrator in the status reports, and the condition (3.12) comes back on the clock.
    assert _rule_keys(acl, f"{me}:deliver") == {keys.clock(), keys.rx("veh/2/sc"),
                                                *(keys.rx(f"veh/{j}->2") for j in vehicles[1]["neighbors"])}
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
    router = open_zenoh(router_config(secrets, endpoint, _auv_acl(keys)))
    router.declare_queryable(keys.scenario(), lambda q: q.reply(keys.scenario(), b"scenario"))
    seen: list[bytes] = []
    arrived = threading.Event()

    def on_sample(sample: zenoh.Sample) -> None:
        seen.append(sample.payload.to_bytes())
        if seen[-1] == b"control":
            arrived.set()

    try:
        observer = open_zenoh(_client_conf(secrets.roles["plant"].config))
        observer.declare_subscriber(keys.rx("auv/ca"), on_sample)
        forger = open_zenoh(_client_conf(secrets.roles["plant"].config))
        genuine = open_zenoh(_client_conf(secrets.roles["attacker"].config))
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
