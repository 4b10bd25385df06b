"""Authenticated transport and access control of a run, with Zenoh's own mechanisms.

Every run gets its own certificate authority (CA) and, per role, one certificate and
private key whose subject common name (CN) is the role name (``plant``,
``controller/auv``, ``controller/veh/3``, ``attacker``, ``orchestrator``; '/' is a legal
CN character and Zenoh compares CNs as plain strings, so no mapping is needed). The
orchestrator's router listens on TLS only and demands a client certificate signed by the
run's CA (mutual TLS): a process without one cannot open a session at all.

Authentication says who a session is; the router's access-control list (ACL) says what
it may do. The ACL is derived from the run's layout, default deny:

===============================  ==========================================  ==========================
role                             may publish (put / token / query)           may receive (subscribe)
===============================  ==========================================  ==========================
sender of edge e                 ``data/tx/<e>``                             --
receiver of edge e               --                                          ``data/rx/<e>``
attacker                         ``data/rx/<e>`` for every edge              ``data/tx/**``
every role                       ``ctl/status/<role>``, token                ``ctl/clock``, the
                                 ``ctl/alive/<role>``, a scenario query      scenario reply
plant                            (as every role)                             ``ctl/actuate``
orchestrator (as a client of     ``ctl/clock``, ``ctl/actuate``, the         ``ctl/status/**``,
an external router)              scenario queryable and its replies          ``ctl/alive/**``
===============================  ==========================================  ==========================

The orchestrator normally *is* the router (its own session is not a remote face, so the
ACL does not filter it); its rules matter only when it joins a separate router.

A run across networks has more routers (``router/<n>``, certificates of the same CA, valid
for their own listen address) linked only to each other; every router applies this ACL,
confined to the roles behind it (`confine_acl`: another network's role certificate opens a
session there but may do nothing). A role has one face, on its own network's router, where
its rules above are enforced at ingress (what it may put or declare) and egress (what it is
delivered), exactly as on a single router. A face between two routers carries every role's traffic, so a router's CN
(``orchestrator`` for the embedded router, ``router/<n>`` for the others) may use every
message type on the run's key space, and nothing outside it. No role holds a router's
certificate: a role's session is confined by its own CN whichever Zenoh mode it opens.

Keys, certificates and configs are written to a per-run secrets directory (mode 0700,
files 0600). Nothing here implements cryptography: certificates come from the
``cryptography`` package, TLS and the ACL from Zenoh.
"""

from __future__ import annotations

import datetime
import ipaddress
import json
import os
import re
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import zenoh
from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

from rrmpc.wire.errors import ConfigError
from rrmpc.wire.keys import ROLE_ATTACKER, ROLE_ORCHESTRATOR, ROLE_PLANT, Keys, validate_role

__all__ = [
    "SECRETS_DIRNAME",
    "ROUTER_HOSTS",
    "RoleCredentials",
    "RunSecrets",
    "common_name",
    "role_file_stem",
    "create_run_secrets",
    "load_run_secrets",
    "ACL_MESSAGES",
    "access_control",
    "confine_acl",
    "router_config",
    "client_config",
    "tls_endpoint",
    "write_private_json",
]

#: Name of the secrets directory inside a run directory.
SECRETS_DIRNAME = "secrets"

#: Names the router's certificate is valid for by default (loopback).
ROUTER_HOSTS = ("localhost", "127.0.0.1")

#: Lifetime of a run's certificates; a run that outlives it fails to reconnect, not silently.
_VALIDITY = datetime.timedelta(days=30)
_CLOCK_SKEW = datetime.timedelta(minutes=5)

_ENDPOINT_RE = re.compile(r"(?P<proto>[a-z0-9]+)/(?P<host>\[[^\]]+\]|[^:/\[\]]+):(?P<port>[0-9]{1,5})(?P<rest>[?#].*)?")


def common_name(role: str) -> str:
    """The certificate CN of ``role``: the role name itself (validated).

    Parameters
    ----------
    role : str
        A role name (`rrmpc.wire.keys.validate_role`).

    Returns
    -------
    str
        The CN; '/' is kept (a legal CN character, compared verbatim by Zenoh's ACL).
    """
    return validate_role(role)


def role_file_stem(role: str) -> str:
    """The file name stem of ``role``'s credentials: '/' becomes '_' (``controller_veh_3``).

    Role segments are ``[A-Za-z0-9_.-]``, so this is one-to-one except for roles that
    differ only in '/' versus '_', which `create_run_secrets` rejects.
    """
    return validate_role(role).replace("/", "_")


@dataclass(frozen=True)
class RoleCredentials:
    """One role's files in the secrets directory.

    Attributes
    ----------
    role : str
        The role (also the certificate's CN).
    certificate : Path
        PEM certificate signed by the run's CA.
    private_key : Path
        PEM (PKCS#8) private key, mode 0600.
    config : Path
        The role's Zenoh client config (json5), pointing at the three files.
    """

    role: str
    certificate: Path
    private_key: Path
    config: Path


@dataclass(frozen=True)
class RunSecrets:
    """The per-run CA and the credentials of every role.

    Attributes
    ----------
    directory : Path
        The secrets directory (mode 0700).
    ca_certificate : Path
        The CA certificate (PEM); the CA's private key is never written.
    ca_fingerprint : str
        SHA-256 fingerprint of the CA certificate (hex, lower case), for the manifest.
    router : RoleCredentials
        The orchestrator's router credentials (server certificate; CN ``orchestrator``).
    roles : dict of str to RoleCredentials
        Each role's client credentials.
    mesh_routers : dict of str to RoleCredentials
        The credentials of the run's other routers (``router/<n>``; a run across networks).
    """

    directory: Path
    ca_certificate: Path
    ca_fingerprint: str
    router: RoleCredentials
    roles: dict[str, RoleCredentials]
    mesh_routers: dict[str, RoleCredentials] = field(default_factory=dict)


# --------------------------------------------------------------------------- files
def _private_dir(path: Path) -> Path:
    path.mkdir(parents=True, exist_ok=True, mode=0o700)
    os.chmod(path, 0o700)
    return path


def _write_private(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` created 0600 (never readable by others, even briefly)."""
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    try:
        os.fchmod(fd, 0o600)
        os.write(fd, data)
    finally:
        os.close(fd)


def write_private_json(path: Path, obj: Any) -> None:
    """Write ``obj`` as JSON (valid json5) to ``path`` with mode 0600.

    Parameters
    ----------
    path : Path
        The file (created or replaced).
    obj : object
        A JSON-serialisable value.
    """
    _write_private(path, (json.dumps(obj, indent=2) + "\n").encode())


# --------------------------------------------------------------------------- certificates
def _new_key() -> ec.EllipticCurvePrivateKey:
    return ec.generate_private_key(ec.SECP256R1())


def _key_pem(key: ec.EllipticCurvePrivateKey) -> bytes:
    return key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                             serialization.NoEncryption())


def _san(hosts: Iterable[str]) -> list[x509.GeneralName]:
    names: list[x509.GeneralName] = []
    for host in dict.fromkeys(hosts):
        try:
            names.append(x509.IPAddress(ipaddress.ip_address(host.strip("[]"))))
        except ValueError:
            names.append(x509.DNSName(host))
    return names


def _certificate(cn: str, key: ec.EllipticCurvePrivateKey, ca_name: x509.Name,
                 ca_key: ec.EllipticCurvePrivateKey, *, is_ca: bool = False,
                 hosts: Sequence[str] = ()) -> x509.Certificate:
    now = datetime.datetime.now(datetime.UTC)
    name = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, cn),
                      x509.NameAttribute(NameOID.ORGANIZATION_NAME, "rrmpc run")])
    builder = (
        x509.CertificateBuilder()
        .subject_name(name)
        .issuer_name(name if is_ca else ca_name)
        .public_key(key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(now - _CLOCK_SKEW)
        .not_valid_after(now + _VALIDITY)
        .add_extension(x509.BasicConstraints(ca=is_ca, path_length=0 if is_ca else None), critical=True)
        .add_extension(x509.SubjectKeyIdentifier.from_public_key(key.public_key()), critical=False)
    )
    if is_ca:
        builder = builder.add_extension(
            x509.KeyUsage(digital_signature=True, key_cert_sign=True, crl_sign=True, content_commitment=False,
                          key_encipherment=False, data_encipherment=False, key_agreement=False,
                          encipher_only=False, decipher_only=False), critical=True)
    else:
        builder = builder.add_extension(
            x509.KeyUsage(digital_signature=True, key_cert_sign=False, crl_sign=False, content_commitment=False,
                          key_encipherment=False, data_encipherment=False, key_agreement=True,
                          encipher_only=False, decipher_only=False), critical=True)
        builder = builder.add_extension(
            x509.ExtendedKeyUsage([ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH]), critical=False)
        builder = builder.add_extension(
            x509.AuthorityKeyIdentifier.from_issuer_public_key(ca_key.public_key()), critical=False)
        if hosts:
            builder = builder.add_extension(x509.SubjectAlternativeName(_san(hosts)), critical=False)
    return builder.sign(ca_key, hashes.SHA256())


def tls_endpoint(endpoint: str) -> str:
    """``endpoint`` with its protocol replaced by ``tls`` (``tcp/127.0.0.1:7447`` -> ``tls/...``).

    Raises
    ------
    ConfigError
        If ``endpoint`` is not ``<proto>/<host>:<port>``.
    """
    m = _ENDPOINT_RE.fullmatch(endpoint)
    if m is None:
        raise ConfigError(f"invalid endpoint {endpoint!r}: expected <proto>/<host>:<port>")
    return f"tls/{m.group('host')}:{m.group('port')}{m.group('rest') or ''}"


def endpoint_host(endpoint: str) -> str:
    """The host part of ``<proto>/<host>:<port>`` (brackets of an IPv6 address removed)."""
    m = _ENDPOINT_RE.fullmatch(endpoint)
    if m is None:
        raise ConfigError(f"invalid endpoint {endpoint!r}: expected <proto>/<host>:<port>")
    return m.group("host").strip("[]")


def create_run_secrets(directory: Path, roles: Sequence[str], connect: str,
                       hosts: Sequence[str] = (), *, connects: Mapping[str, str] | None = None,
                       routers: Mapping[str, str] | None = None) -> RunSecrets:
    """Create a fresh CA, the router's and every role's certificate, key and Zenoh config.

    Parameters
    ----------
    directory : Path
        The secrets directory (created 0700; existing files of the same names replaced).
    roles : sequence of str
        The run's role processes (the orchestrator is added as the router).
    connect : str
        The router's TLS endpoint the role configs connect to (``tls/<host>:<port>``).
    hosts : sequence of str
        Extra names/addresses the router certificate is valid for (besides loopback and
        ``connect``'s host), e.g. a compose service name.
    connects : mapping of str to str or None
        Per role, the TLS endpoint its config connects to instead of ``connect`` (a run
        across networks: its own network's router).
    routers : mapping of str to str or None
        The run's other routers (``router/<n>``) and their TLS listen endpoints: each gets a
        certificate (CN its name, valid for loopback, its endpoint's host and ``hosts``) and
        key; their configs are the orchestrator's to write (`router_config`).

    Returns
    -------
    RunSecrets
        Paths of everything written and the CA's fingerprint.
    """
    roles = [validate_role(r) for r in roles]
    connects = dict(connects or {})
    routers = {validate_role(r): ep for r, ep in (routers or {}).items()}
    stems = [role_file_stem(r) for r in (*roles, ROLE_ORCHESTRATOR, *routers)]
    if len(set(stems)) != len(stems):
        raise ConfigError(f"roles {', '.join(roles)} give clashing credential file names")
    directory = _private_dir(Path(directory))
    ca_key = _new_key()
    ca_cert = _certificate("rrmpc run CA", ca_key, x509.Name([]), ca_key, is_ca=True)
    ca_path = directory / "ca.pem"
    _write_private(ca_path, ca_cert.public_bytes(serialization.Encoding.PEM))
    fingerprint = ca_cert.fingerprint(hashes.SHA256()).hex()

    def issue(role: str, server_hosts: Sequence[str] = ()) -> tuple[Path, Path]:
        key = _new_key()
        cert = _certificate(common_name(role), key, ca_cert.subject, ca_key, hosts=server_hosts)
        stem = role_file_stem(role)
        cert_path, key_path = directory / f"{stem}.pem", directory / f"{stem}.key"
        _write_private(key_path, _key_pem(key))
        _write_private(cert_path, cert.public_bytes(serialization.Encoding.PEM))
        return cert_path, key_path

    router_hosts = (*ROUTER_HOSTS, endpoint_host(connect), *hosts)
    r_cert, r_key = issue(ROLE_ORCHESTRATOR, router_hosts)
    router = RoleCredentials(ROLE_ORCHESTRATOR, r_cert, r_key, directory / "router.json5")
    creds: dict[str, RoleCredentials] = {}
    for role in roles:
        cert_path, key_path = issue(role)
        cred = RoleCredentials(role, cert_path, key_path, directory / f"{role_file_stem(role)}.json5")
        write_private_json(cred.config, client_config(ca_path, cred, connects.get(role, connect)))
        creds[role] = cred
    mesh_routers: dict[str, RoleCredentials] = {}
    for name, listen in routers.items():
        cert_path, key_path = issue(name, (*ROUTER_HOSTS, endpoint_host(listen), *hosts))
        mesh_routers[name] = RoleCredentials(name, cert_path, key_path, directory / f"{role_file_stem(name)}.json5")
    _write_private(directory / "ca.sha256", (fingerprint + "\n").encode())
    return RunSecrets(directory, ca_path, fingerprint, router, creds, mesh_routers)


def load_run_secrets(directory: Path, roles: Sequence[str]) -> RunSecrets:
    """The `RunSecrets` of a directory written by `create_run_secrets` (files checked).

    Raises
    ------
    ConfigError
        If a file is missing.
    """
    directory = Path(directory)
    ca_path = directory / "ca.pem"

    def cred(role: str, config_name: str) -> RoleCredentials:
        stem = role_file_stem(role)
        c = RoleCredentials(role, directory / f"{stem}.pem", directory / f"{stem}.key", directory / config_name)
        for p in (c.certificate, c.private_key):
            if not p.is_file():
                raise ConfigError(f"secrets directory {directory}: {p.name} is missing")
        return c

    if not ca_path.is_file():
        raise ConfigError(f"secrets directory {directory}: ca.pem is missing")
    ca_cert = x509.load_pem_x509_certificate(ca_path.read_bytes())
    roles_ = {r: cred(r, f"{role_file_stem(r)}.json5") for r in roles}
    return RunSecrets(directory, ca_path, ca_cert.fingerprint(hashes.SHA256()).hex(),
                      cred(ROLE_ORCHESTRATOR, "router.json5"), roles_)


# --------------------------------------------------------------------------- zenoh configs
def _tls(ca: Path, cred: RoleCredentials) -> dict[str, Any]:
    return {
        "root_ca_certificate": str(ca),
        "listen_private_key": str(cred.private_key),
        "listen_certificate": str(cred.certificate),
        "connect_private_key": str(cred.private_key),
        "connect_certificate": str(cred.certificate),
        "enable_mtls": True,
        "verify_name_on_connect": True,
    }


def client_config(ca: Path, cred: RoleCredentials, connect: str) -> dict[str, Any]:
    """A role's Zenoh client config: TLS only, mutual authentication with its own certificate.

    Parameters
    ----------
    ca : Path
        The run's CA certificate.
    cred : RoleCredentials
        The role's certificate and key.
    connect : str
        The router's ``tls/<host>:<port>`` endpoint.

    Returns
    -------
    dict
        The config tree (write it as JSON; `rrmpc.wire.session.zenoh_config` reads it).
    """
    return {
        "mode": "client",
        "connect": {"endpoints": [connect]},
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
        "transport": {"link": {"protocols": ["tls"], "tls": _tls(ca, cred)}},
    }


def router_config(secrets: RunSecrets, listen: str, acl: Mapping[str, Any], *, name: str | None = None,
                  connect: Sequence[str] = ()) -> dict[str, Any]:
    """A router's config: listens on TLS only, demands client certificates, enforces ``acl``.

    Parameters
    ----------
    secrets : RunSecrets
        The run's credentials (the router's server certificate).
    listen : str
        The ``tls/<host>:<port>`` endpoint.
    acl : mapping
        The ``access_control`` tree (`access_control`).
    name : str or None
        One of the run's other routers (``secrets.mesh_routers``); None: the orchestrator's.
    connect : sequence of str
        The TLS endpoints of the routers this one links to (a run across networks).

    Returns
    -------
    dict
        The config tree.
    """
    cred = secrets.router if name is None else secrets.mesh_routers[name]
    conf: dict[str, Any] = {
        "mode": "router",
        "listen": {"endpoints": [listen]},
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
        "transport": {"link": {"protocols": ["tls"], "tls": _tls(secrets.ca_certificate, cred)}},
        "access_control": dict(acl),
    }
    if connect:
        conf["connect"] = {"endpoints": list(connect)}
    return conf


# --------------------------------------------------------------------------- access control
#: Every message type Zenoh's access control filters (a router-to-router face may use them all).
ACL_MESSAGES = ("put", "delete", "declare_subscriber", "query", "reply", "declare_queryable", "liveliness_token",
                "declare_liveliness_subscriber", "liveliness_query")


def access_control(keys: Keys, roles: Sequence[str], senders: Mapping[str, str],
                   receivers: Mapping[str, Sequence[str]], routers: Sequence[str] = ()) -> dict[str, Any]:
    """The router's ACL of a run (default deny), from who sends and who receives each channel.

    Parameters
    ----------
    keys : Keys
        The run's keys.
    roles : sequence of str
        The role processes (the attacker among them; the orchestrator is added).
    senders : mapping of str to str
        Attackable edge -> the role that sends it (publishes its tx key).
    receivers : mapping of str to sequence of str
        Attackable edge -> the roles that receive it (subscribe its rx key).
    routers : sequence of str
        The run's other routers (``router/<n>``, a run across networks): with the
        orchestrator's router, the faces between routers may use every message type on the
        run's key space (module docstring).

    Returns
    -------
    dict
        The ``access_control`` tree of a Zenoh config.

    Raises
    ------
    ConfigError
        If an edge has no sender, or a channel names a role outside ``roles``.
    """
    roles = [validate_role(r) for r in roles]
    known = set(roles)
    for edge in receivers:
        if edge not in senders:
            raise ConfigError(f"the layout names no sender of edge {edge}: cannot restrict its tx key")
    for channel, who in (*((e, (s,)) for e, s in senders.items()), *receivers.items()):
        for r in who:
            if r not in known:
                raise ConfigError(f"channel {channel} names role {r!r}, not one of the run's roles")
    rules: list[dict[str, Any]] = []
    policies: list[dict[str, Any]] = []
    subjects: list[dict[str, Any]] = []
    grants = {role: _grants(keys, role, senders, receivers) for role in roles}
    # Every subscription of the run (the orchestrator's own included): a publisher learns of
    # those matching its keys (Zenoh's write-side filtering), so a role must be told of them.
    subscriptions = [keys.status_all(), *(k for g in grants.values() for k in g["declares"])]

    def rule(rid: str, messages: list[str], flow: str, key_exprs: list[str]) -> str:
        rules.append({"id": rid, "messages": messages, "flows": [flow], "permission": "allow",
                      "key_exprs": sorted(set(key_exprs))})
        return rid

    for role in (*roles, ROLE_ORCHESTRATOR):
        sid = f"role:{role}"
        subjects.append({"id": sid, "cert_common_names": [common_name(role)]})
        ids: list[str] = []
        if role == ROLE_ORCHESTRATOR:
            ids.append(rule(f"{role}:publish", ["put", "delete"], "ingress", list(keys.clocks())))
            ids.append(rule(f"{role}:matching", ["declare_subscriber"], "egress",
                            [sub for sub in dict.fromkeys(subscriptions) if _intersects(sub, keys.clocks())]))
            ids.append(rule(f"{role}:serve", ["declare_queryable", "reply"], "ingress", [keys.scenario()]))
            ids.append(rule(f"{role}:asked", ["query"], "egress", [keys.scenario()]))
            ids.append(rule(f"{role}:watch", ["declare_subscriber"], "ingress", [keys.status_all()]))
            ids.append(rule(f"{role}:hear", ["put"], "egress", [keys.status_all()]))
            ids.append(rule(f"{role}:watch-alive", ["declare_liveliness_subscriber", "liveliness_query"], "ingress",
                            [keys.alive_all()]))
            ids.append(rule(f"{role}:hear-alive", ["liveliness_token"], "egress", [keys.alive_all()]))
            policies.append({"id": f"policy:{role}", "rules": ids, "subjects": [sid]})
            continue
        g = grants[role]
        matching = [sub for sub in dict.fromkeys(subscriptions) if _intersects(sub, g["puts"])]
        ids.append(rule(f"{role}:publish", ["put"], "ingress", g["puts"]))
        if matching:
            ids.append(rule(f"{role}:matching", ["declare_subscriber"], "egress", matching))
        ids.append(rule(f"{role}:subscribe", ["declare_subscriber"], "ingress", g["declares"]))
        ids.append(rule(f"{role}:deliver", ["put"], "egress", g["delivered"]))
        ids.append(rule(f"{role}:alive", ["liveliness_token"], "ingress", [keys.alive(role)]))
        # Every role watches the orchestrator's token: it ends itself when the orchestrator is gone.
        ids.append(rule(f"{role}:watch-orchestrator", ["declare_liveliness_subscriber", "liveliness_query"],
                        "ingress", [keys.alive(ROLE_ORCHESTRATOR)]))
        ids.append(rule(f"{role}:hear-orchestrator", ["liveliness_token"], "egress", [keys.alive(ROLE_ORCHESTRATOR)]))
        ids.append(rule(f"{role}:ask", ["query"], "ingress", [keys.scenario()]))
        ids.append(rule(f"{role}:answer", ["reply"], "egress", [keys.scenario()]))
        policies.append({"id": f"policy:{role}", "rules": ids, "subjects": [sid]})
    if routers:
        names = [ROLE_ORCHESTRATOR, *(validate_role(r) for r in routers)]
        clash = known.intersection(names)
        if clash:
            raise ConfigError(f"router name {sorted(clash)[0]!r} is also a role of the run")
        subjects.append({"id": "routers", "cert_common_names": names})
        rules.append({"id": "routers:route", "messages": list(ACL_MESSAGES), "flows": ["ingress", "egress"],
                      "permission": "allow", "key_exprs": [keys.all]})
        policies.append({"id": "policy:routers", "rules": ["routers:route"], "subjects": ["routers"]})
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects,
            "policies": policies}


def confine_acl(acl: Mapping[str, Any], roles: Sequence[str]) -> dict[str, Any]:
    """``acl`` for one router of a run across networks: only ``roles`` (those behind it) keep their grants.

    The policies of every other role are removed, so their certificates may open a session on
    this router (they are of the run's CA) but neither put, declare nor be delivered anything
    there (default deny): a role acts only through its own network's router. The
    orchestrator's and the routers' policies stay.

    Parameters
    ----------
    acl : mapping
        The run's ``access_control`` tree (`access_control`).
    roles : sequence of str
        The roles whose sessions connect to this router.

    Returns
    -------
    dict
        The router's ``access_control`` tree.
    """
    keep = {f"policy:{r}" for r in (*roles, ROLE_ORCHESTRATOR)} | {"policy:routers"}
    policies = [p for p in acl["policies"] if p["id"] in keep]
    used_rules = {r for p in policies for r in p["rules"]}
    used_subjects = {sub for p in policies for sub in p["subjects"]}
    return {**acl, "policies": policies, "rules": [r for r in acl["rules"] if r["id"] in used_rules],
            "subjects": [sub for sub in acl["subjects"] if sub["id"] in used_subjects]}


def _grants(keys: Keys, role: str, senders: Mapping[str, str], receivers: Mapping[str, Sequence[str]]
            ) -> dict[str, list[str]]:
    """What ``role`` may put, declare a subscriber on, and be delivered (key expressions)."""
    sends = [keys.tx(e) for e, s in senders.items() if s == role]
    reads = [keys.rx(e) for e, who in receivers.items() if role in who]
    puts = [keys.status(role), *sends]
    clocks = list(keys.clocks()) if role == ROLE_PLANT else [keys.clock()]  # the plant alone actuates
    declares = [*clocks, *reads]
    delivered = [*clocks, *reads]
    if role == ROLE_ATTACKER:
        puts += [keys.rx(e) for e in receivers]
        declares.append(keys.tx_all())
        delivered.append(keys.tx_all())
    return {"puts": puts, "declares": declares, "delivered": delivered}


def _intersects(expr: str, keys_: Iterable[str]) -> bool:
    ke = zenoh.KeyExpr(expr)
    return any(ke.intersects(zenoh.KeyExpr(k)) for k in keys_)
