"""The distributed run: launch one OS process per role, route Zenoh, supervise, record.

The orchestrator embeds a Zenoh router (no external server); the roles connect to it as
clients. It serves the resolved scenario, watches every role's liveliness token and
process, and drives the run's clock through a `Conductor` over the router's `ZenohBus`
(the clocks are described in `rrmpc.orchestrator.conductor`). Every role process is
``python -m rrmpc.orchestrator.role --role ROLE``: it builds its node from the scenario
through the system registry. Local roles are forked with those arguments from the run's
zygote (`rrmpc.orchestrator.zygote`), which imported the roles and built what they share
once (``$RRMPC_ROLE_START=exec``: one fresh interpreter each); what a system computes once
for all its roles (`System` ``role_environment``: the fleet's vehicle designs) goes into
the run's private directory.

Secure by default: the router listens on TLS only and admits a session only with a
certificate of the run's own CA (mutual TLS); its access control lets each role publish
and subscribe only its own keys (`rrmpc.wire.security`). Local role processes get their
credentials as ``--zenoh-config <their file>`` from a private temporary directory removed
at the end of the run; with ``launch="external"`` the credentials are written to
``<run dir>/secrets/`` (or ``secrets_dir``) for an operator to hand out. ``insecure=True``
(or ``[security] insecure = true``) keeps open TCP and prints a warning.

Across networks (``mesh_routers`` > 1, `rrmpc.orchestrator.mesh`): the embedded router is
network 0's; every further network gets a router process of its own
(`rrmpc.orchestrator.router`, started before the roles, in order, and supervised like them: one
that exits ends the run), listening on its own endpoint and linked to the other routers only. Each
role is given only its own network's router endpoint. In a secure run every router speaks TLS with
a certificate of the run's CA and enforces the run's access control, confined to the roles behind
it (`rrmpc.wire.security.confine_acl`). With ``launch="external"`` the further routers are not
started here: their configs go into the secrets directory (``router_<n>.json5``, beside their
certificates), for ``python -m rrmpc.orchestrator.router --secrets-dir DIR --network n`` wherever
network n is; ``mesh_hosts`` says where each router is reached (`rrmpc.orchestrator.mesh.external_endpoints`).

Real-link jamming (a scenario's ``[network]`` with ``[[network.jam]]``, `rrmpc.orchestrator.netjam`):
before anything else the run builds a network namespace and veth pair per jammed role (root), the
embedded router listens on each link's host-side address with the section's transport, the jammed
role starts under ``ip netns exec``, and a jammer thread applies and removes the impairment at its
wall times from the first step's tick. Every change goes into ``attacks.json`` (``network``), the
per-edge precision and recall of the receivers' detected loss into ``metrics.json``
(``network``, `rrmpc.orchestrator.jam_scores`); the links are removed on every way out of `run`
(and, after a SIGKILL, by ``rrmpc cleanup-network``). With ``launch="external"`` the links are
the roles' own (a container's interface): the plan goes into the secrets directory, one
``python -m rrmpc.orchestrator.jammer`` per jammed role applies it from inside the role's
namespace, the clock starts once every jammer is ready, and its changes are read back from
the same directory (`rrmpc.orchestrator.jammer`).

Packet authentication (`rrmpc.wire.auth`): `Orchestrator._secrets` generates fresh keys and
a nonce per run and writes each role's key ring, mode 0600, into ``<run dir>/secrets/``;
each role process gets its file as ``--keys FILE`` (``--launch external``: the operator
passes it). An insecure scenario (``--insecure`` / ``[security] insecure``) keeps
unauthenticated packets, with a warning.
"""

from __future__ import annotations

import json
import os
import platform
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from rrmpc.orchestrator.conductor import Conductor
from rrmpc.orchestrator.events import STEPS_FILE, EventLog, StepLog
from rrmpc.orchestrator.jam_scores import edge_scores
from rrmpc.orchestrator.jammer import PLAN_FILE, T0_FILE, events_file, read_events, ready_file
from rrmpc.orchestrator.mesh import HOME, external_endpoints, latency_figures, plan_mesh, router_name
from rrmpc.orchestrator.netjam import Jammer, Link, NetJam, applied_windows, check_tools, free_port, plan_external_links
from rrmpc.orchestrator.progress import Progress
from rrmpc.orchestrator.realtime import degraded, degraded_line, without_jammed
from rrmpc.orchestrator.role import ROUTER_READY_FILE, RUN_ID_FILE, RUN_NONCE_FILE
from rrmpc.orchestrator.router import RECORDS_WANTED_FILE, Tap, read_json, record_file, write_whole
from rrmpc.orchestrator.system import system_of
from rrmpc.orchestrator.zygote import Zygote
from rrmpc.scenario import AttackPlan, Scenario
from rrmpc.wire.auth import KeyRing, compromised_senders, generate_keyrings, write_keyrings
from rrmpc.wire.bus import ZenohBus, run_qos
from rrmpc.wire.errors import ConfigError, RunError
from rrmpc.wire.keys import ROLE_ORCHESTRATOR, Keys
from rrmpc.wire.packets import encode_control
from rrmpc.wire.runtime import host_identity
from rrmpc.wire.security import (
    SECRETS_DIRNAME,
    RunSecrets,
    access_control,
    confine_acl,
    create_run_secrets,
    endpoint_host,
    role_file_stem,
    router_config,
    tls_endpoint,
    write_private_json,
)
from rrmpc.wire.session import free_tcp_endpoint, zenoh_config

#: The one warning line of an insecure run.
INSECURE_WARNING = ("rrmpc: warning: insecure run (--insecure or [security] insecure = true): open TCP, "
                    "no authentication, no access control; any process that reaches the port can join")

#: The one warning line of a run whose packets are authenticated but whose router is open TCP.
NO_TLS_WARNING = ("rrmpc: warning: transport without TLS or access control (--no-tls or [security] tls = false): "
                  "anyone who reaches the port can join; packets stay authenticated")

#: The module every role process runs.
ROLE_MODULE = "rrmpc.orchestrator.role"

#: The module every further router of a run across networks runs.
ROUTER_MODULE = "rrmpc.orchestrator.router"

#: Environment variable fixing the run nonce (roles launched elsewhere, e.g. compose, share it).
RUN_NONCE_ENV = "RRMPC_RUN_NONCE"

#: Environment variable choosing how local role processes start: ``fork`` (the default where
#: the platform forks: from the run's zygote, `rrmpc.orchestrator.zygote`, which imported and
#: prepared once what every role needs) or ``exec`` (a fresh interpreter per role, ``python -m
#: rrmpc.orchestrator.role``, as roles started by hand are).
ROLE_START_ENV = "RRMPC_ROLE_START"

#: How often the orchestrator polls its role processes for an exit (s).
CHILD_POLL_S = 0.1


class RoleProcess(Protocol):
    """The part of `subprocess.Popen` the orchestrator uses of a local role process."""

    @property
    def pid(self) -> int:
        """The process id (also its process group's: every role starts a session of its own)."""

    def poll(self) -> int | None:
        """The exit code, or None while it runs."""

    def wait(self, timeout: float | None = None) -> int:
        """The exit code once it ended; `subprocess.TimeoutExpired` after ``timeout`` s."""


def role_start_method() -> str:
    """How local role processes start: `ROLE_START_ENV`, else ``fork`` where the platform forks.

    Returns
    -------
    str
        ``fork`` or ``exec``.

    Raises
    ------
    ConfigError
        If `ROLE_START_ENV` holds anything else (one line).
    """
    method = os.environ.get(ROLE_START_ENV, "").strip() or ("fork" if hasattr(os, "fork") else "exec")
    if method not in ("fork", "exec"):
        raise ConfigError(f"${ROLE_START_ENV} must be fork or exec, got {method!r:.40}")
    return method


def _write_private_text(path: Path, text: str) -> None:
    """Write ``text`` and a newline to ``path``, mode 0600, replacing it whole (a reader never sees half)."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w", encoding="utf-8") as f:
        f.write(text + "\n")
    os.replace(tmp, path)


class Orchestrator:
    """One distributed run of a scenario into a run directory.

    Parameters
    ----------
    scn : Scenario
        The resolved scenario.
    out_dir : Path
        The run directory (created).
    run_id : str
        The run's id: every key lives under ``rrmpc/<run_id>/``.
    listen : str or None
        The router's endpoint (default: a free loopback TCP port).
    launch : {"local", "external"}
        Start the role processes here, or wait for roles started elsewhere.
    progress : bool
        Show the progress line.
    phase_timeout_s : float or None
        How long one lockstep phase may take (default: the scenario's
        ``[realtime].phase_timeout_s``).
    label : str or None
        The progress line's label.
    insecure : bool
        Open TCP without authentication or access control (also when the scenario says
        ``[security] insecure = true``); prints `INSECURE_WARNING`.
    tls : bool
        Mutual TLS and access control on the router (also off when the scenario says
        ``[security] tls = false``); packets stay authenticated unless ``insecure``.
    secrets_dir : Path or None
        Where the run's CA certificate and the role credentials go (kept). Default: a
        private temporary directory removed after the run for local launches,
        ``<out_dir>/secrets`` for external ones.
    tls_hosts : sequence of str
        Extra names the router's certificate is valid for (e.g. a compose service name).
    mesh_routers : int
        Routers (networks) of the run, 1 to `rrmpc.orchestrator.mesh.MAX_ROUTERS`; beyond 1
        the roles are spread over networks (`rrmpc.orchestrator.mesh.plan_mesh`). With
        ``launch="external"`` the further routers are started elsewhere too (module docstring).
    mesh_topology : str
        How the routers are linked: ``full`` or ``line`` (`rrmpc.orchestrator.mesh`).
    mesh_hosts : sequence of str
        The address of each network's router, network 0 first (default: loopback); with
        ``launch="external"`` (required there) the ``HOST[:PORT]`` each is reached at.
    mesh_netns : sequence of str
        The Linux network namespaces of networks 1..N-1, whose routers and roles start
        under ``ip netns exec`` (root; the orchestrator runs in network 0's). Needs
        ``mesh_hosts``.
    """

    def __init__(
        self,
        scn: Scenario,
        out_dir: Path,
        run_id: str,
        *,
        listen: str | None = None,
        launch: str = "local",
        progress: bool = True,
        phase_timeout_s: float | None = None,
        label: str | None = None,
        insecure: bool = False,
        tls: bool = True,
        secrets_dir: Path | None = None,
        tls_hosts: Sequence[str] = (),
        mesh_routers: int = 1,
        mesh_topology: str = "full",
        mesh_hosts: Sequence[str] = (),
        mesh_netns: Sequence[str] = (),
    ) -> None:
        self.scn = scn
        self.system = system_of(scn)
        self.out = out_dir
        self.keys = Keys(run_id)
        self.authenticated = not (insecure or scn.security.insecure)  # packets carry MACs
        self.secure = self.authenticated and tls and scn.security.tls  # mutual TLS and access control
        self.endpoint = listen or free_tcp_endpoint()
        if self.secure and self.endpoint.startswith("udp/"):
            raise ConfigError(f"--listen {self.endpoint}: TLS needs a stream (TCP); over UDP give --no-tls "
                              "([security] tls = false), packets stay authenticated")
        if self.secure:
            self.endpoint = tls_endpoint(self.endpoint)
        self.launch = launch
        self.role_start = role_start_method() if launch == "local" else None  # bad $RRMPC_ROLE_START: refused here
        self.secrets_dir = secrets_dir
        self.tls_hosts = tuple(tls_hosts)
        self.secrets: RunSecrets | None = None
        self._temporary_secrets: tempfile.TemporaryDirectory[str] | None = None
        self.phase_timeout_s = (scn.realtime.phase_timeout_s if phase_timeout_s is None
                                else phase_timeout_s)
        # A per-run secret on every role's command line and in the scenario reply: a role
        # joins only the run it was started for (not another run reusing the id and port).
        self.run_nonce = os.environ.get(RUN_NONCE_ENV) or secrets.token_hex(16)
        self.layout = self.system.layout(scn)
        self.roles = self.layout.roles
        self.mesh = plan_mesh(self.roles, mesh_routers, mesh_topology, hosts=mesh_hosts, netns=mesh_netns,
                              external=launch != "local")
        self.external_routers = self.mesh.routers > 1 and launch != "local"  # started elsewhere, not here
        if self.external_routers:
            dial, bind = external_endpoints(self.mesh, listen)
            if self.secure:
                dial, bind = [tls_endpoint(ep) for ep in dial], [tls_endpoint(ep) for ep in bind]
            self.endpoint = bind[HOME]
            self.tls_hosts = (*self.tls_hosts, endpoint_host(dial[HOME]))
            # Network n's router: where it is reached (endpoints) and where it listens (listens).
            self.endpoints, self.listens = dial, bind
        else:
            if self.mesh.hosts:
                if listen is not None:
                    raise ConfigError("--mesh-hosts gives every router its address: not with --listen")
                self.endpoint = self._mesh_endpoint(0)
            # Network n's router endpoint; 0 is the embedded router's.
            self.endpoints = [self.endpoint, *(self._mesh_endpoint(n) for n in range(1, self.mesh.routers))]
            self.listens = self.endpoints
        self.routers: dict[int, subprocess.Popen[str]] = {}
        self.tap: Tap | None = None  # the embedded router's tap (a run across networks)
        self.mesh_records: dict[int, dict[str, Any]] = {}
        self.alive: set[str] = set()
        self.children: dict[str, RoleProcess] = {}
        self.zygote: Zygote | None = None  # the role processes' zygote (role start "fork")
        self._children_polled = 0.0
        self.plan = scn.attack_plan()
        self.progress = Progress(scn.steps, label or f"{scn.name}/{scn.method}", enabled=progress)
        self.progress.startup(0, len(self.roles))  # from the first second: the sink may compute designs first
        self.sink = self.system.sink(scn)
        self.events: EventLog | None = None
        self.bus: ZenohBus | None = None
        self.conductor: Conductor | None = None
        self.step_log: StepLog | None = None
        self.wall_s = 0.0
        self._t_start = 0.0
        self.ready_s: float | None = None  # from the start of the run to every role ready
        self.ring: KeyRing | None = None  # the orchestrator's keys (None: insecure run)
        self.key_files: dict[str, Path] = {}
        self.netjam: NetJam | None = None  # the jammed links ([network] with [[network.jam]])
        self.jammer: Jammer | None = None
        self.external_jam: list[Link] = []  # the jammed links of roles started elsewhere (their own jammers)
        self.external_jammers: dict[int, dict[str, Any]] = {}  # link index -> its jammer's ready record
        self.external_events: list[dict[str, Any]] = []
        self.external_errors: list[str] = []
        self.listen_more: list[str] = []  # the router's further endpoints (one per further jammed link)
        self.role_endpoints: dict[str, str] = {}  # roles connecting elsewhere than `endpoint`
        self.clock_t0: tuple[float, float] | None = None  # the first step's tick: (monotonic, epoch)
        if scn.network is not None:
            self._plan_network(listen, launch, mesh_routers)

    def _plan_network(self, listen: str | None, launch: str, mesh_routers: int) -> None:
        """The router's endpoints of a scenario with ``[network]``, and its jammed links (planned, not built)."""
        net = self.scn.network
        assert net is not None
        proto = net.transport
        kind = socket.SOCK_DGRAM if proto == "udp" else socket.SOCK_STREAM
        if listen is not None and not listen.startswith(f"{proto}/"):
            raise ConfigError(f"--listen {listen}: [network] transport is \"{proto}\" ({proto}/HOST:PORT)")
        if net.jam and mesh_routers > 1:
            raise ConfigError("[network] jam puts roles behind links of their own: not with --mesh")
        for i, role in enumerate(net.roles, start=1):
            if role not in self.roles:
                raise ConfigError(f"network.jam[{i}].role: no role {role!r:.60} in this run ({', '.join(self.roles)})")
        if not net.jam or launch != "local":
            if listen is None and not self.external_routers:
                self.endpoint = f"{proto}/127.0.0.1:{free_port(kind)}"
                self.endpoint = tls_endpoint(self.endpoint) if self.secure else self.endpoint
                self.endpoints[0] = self.endpoint
            if net.jam:  # the roles' own links, jammed by a jammer beside each (rrmpc.orchestrator.jammer)
                self.external_jam = plan_external_links(net, self.scn.steps * self.sink.dt, self.layout.senders,
                                                        self.layout.receivers)
            return
        if listen is not None:
            raise ConfigError("[network] jam: the router listens on the links' addresses; not with --listen")
        check_tools()
        self.netjam = NetJam(net, self.keys.run_id, self.scn.steps * self.sink.dt, self.layout.senders,
                             self.layout.receivers)
        port = free_port(kind)
        endpoints = [f"{proto}/{link.host_ip}:{port}" for link in self.netjam.links]
        if self.secure:
            endpoints = [tls_endpoint(ep) for ep in endpoints]
            self.tls_hosts = (*self.tls_hosts, *(link.host_ip for link in self.netjam.links[1:]))
        self.endpoint = self.endpoints[0] = endpoints[0]
        self.listen_more = endpoints[1:]
        self.role_endpoints = {link.role: ep for link, ep in zip(self.netjam.links, endpoints)}

    # ------------------------------------------------------------------ public
    def run(self) -> dict[str, Any]:
        """Run to the end; returns the outcome. Raises RunError (recording kept) on failure.

        The links of a ``[network]`` jam are built first and removed on every way out (an
        error, SIGINT or SIGTERM included).
        """
        try:
            if self.netjam is not None:
                try:
                    self.netjam.setup()
                except (OSError, subprocess.SubprocessError) as exc:
                    raise RunError(f"[network]: building the jammed links failed: {exc}") from None
            return self._run()
        finally:
            if self.netjam is not None:
                if self.jammer is not None:
                    self.jammer.halt()
                self.netjam.teardown()

    def _run(self) -> dict[str, Any]:
        self.out.mkdir(parents=True, exist_ok=True)
        (self.out / "logs").mkdir(exist_ok=True)
        (self.out / "scenario.toml").write_text(self.scn.to_toml())
        if self.launch != "local":  # what the roles, routers and jammers started elsewhere read, in one place
            self._secret_dir().mkdir(parents=True, exist_ok=True)
        self.events = EventLog(self.out / "events.jsonl")
        self.events.write("run_start", run_id=self.keys.run_id, scenario=self.scn.name, method=self.scn.method,
                          composition=self.scn.composition.as_dict(),
                          clock=self.scn.clock, seed=self.scn.seed, steps=self.scn.steps, endpoint=self.endpoint,
                          secure=self.secure)
        t_start = self._t_start = time.monotonic()
        failure: RunError | None = None
        self._secrets()
        with ZenohBus(self._router_config(), connect_timeout_s=0.0, qos=run_qos(self.keys, self.scn.clock)) as bus:
            self.bus = bus
            # The orchestrator's own liveliness token: every role ends when it disappears
            # (this process killed, its router gone), so no role outlives its run.
            bus.declare_token(self.keys.alive(ROLE_ORCHESTRATOR))
            if self.launch != "local":
                _write_private_text(self._secret_dir() / ROUTER_READY_FILE, self.endpoint)
            self.step_log = StepLog(self.out / STEPS_FILE)
            conductor = self.conductor = Conductor(self.keys, bus, self.layout, self.sink, self.scn.steps,
                                                   events=self.events, progress=self.progress, ring=self.ring,
                                                   step_log=self.step_log, attacked=plan_attacked(self.plan))
            try:
                self._wire(bus)
                self.progress.startup(0, len(self.roles))
                self._start_routers(bus)
                self._launch()
                self._await_ready()
                self._await_jammers()
                self._write_manifest(bus)
                if self.scn.clock == "lockstep":
                    conductor.run_lockstep(self._wait, self.phase_timeout_s)
                else:
                    conductor.run_realtime(self._pump, self.scn.realtime.deadline_fraction, self.phase_timeout_s,
                                           on_start=self._clock_started)
            except RunError as exc:
                failure = exc
            except KeyboardInterrupt:
                failure = RunError("interrupted (SIGINT or SIGTERM)")
            except Exception as exc:  # a bug must still end the run cleanly, recording kept
                import traceback

                (self.out / "logs" / "orchestrator.log").write_text(traceback.format_exc())
                failure = RunError(f"internal error {type(exc).__name__}: {exc} (traceback in logs/orchestrator.log)")
            finally:
                self.wall_s = time.monotonic() - t_start
                self.progress.close()
                if self.jammer is not None:  # every burst ended (and recorded) before the recording closes
                    self.jammer.halt()
                if self.external_jam:
                    self._collect_jammers(wait=failure is None)
                self._stop_roles(conductor, failure)
        self._finish(failure)
        if failure is not None:
            raise failure
        return {"wall_s": self.wall_s, "steps": self.sink.completed}

    # ------------------------------------------------------------------ wiring
    def _router_config(self) -> Any:
        """The router's zenoh.Config; in a secure run, first the run's CA, credentials and ACL."""
        names = {n: router_name(n) for n in range(1, self.mesh.routers)}
        if not self.secure:
            print(INSECURE_WARNING if not self.authenticated else NO_TLS_WARNING, file=sys.stderr)
            if self.launch != "local":  # a role started with --secrets-dir reads its config there
                for role in self.roles:
                    write_private_json(self._secret_dir() / f"{role_file_stem(role)}.json5", {
                        "mode": "client", "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}}})
            for n, name in names.items():
                write_private_json(self._router_file(name), {
                    "mode": "router", "listen": {"endpoints": [self.listens[n]]},
                    "connect": {"endpoints": [self.endpoints[m] for m in self.mesh.connects_to(n)]},
                    "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}}})
            return zenoh_config(mode="router", listen=[self.endpoint, *self.listen_more])
        self.secrets = create_run_secrets(self._secret_dir(), self.roles, self.endpoint, hosts=self.tls_hosts,
                                          connects={r: self._endpoint_of(r) for r in self.roles},
                                          routers={name: self.endpoints[n] for n, name in names.items()})
        acl = access_control(self.keys, self.roles, self.layout.senders, self.layout.receivers,
                             routers=list(names.values()))
        # Each router grants only the roles behind it (one router: every role, the same ACL).
        acls = {n: confine_acl(acl, self.mesh.roles_of(n)) for n in range(self.mesh.routers)}
        write_private_json(self.secrets.router.config, router_config(self.secrets, self.endpoint, acls[HOME]))
        for n, name in names.items():
            write_private_json(self._router_file(name), router_config(
                self.secrets, self.listens[n], acls[n], name=name,
                connect=[self.endpoints[m] for m in self.mesh.connects_to(n)]))
        return zenoh_config(mode="router", listen=[self.endpoint, *self.listen_more],
                            config_file=self.secrets.router.config)

    def _mesh_endpoint(self, network: int) -> str:
        """A fresh endpoint for ``network``'s router: its host (`Mesh.hosts`, else the embedded
        router's), on a port free here (in another namespace: free on this one's loopback,
        each namespace having ports of its own)."""
        host = self.mesh.hosts[network] if self.mesh.hosts else endpoint_host(self.endpoint)
        if self.mesh.netns_of(network) is not None:
            port = free_tcp_endpoint().rsplit(":", 1)[1]
            ep = f"tcp/{host}:{port}"
        else:
            try:
                ep = free_tcp_endpoint(host)
            except OSError as exc:
                raise ConfigError(f"--mesh-hosts: cannot listen on {host} here: {exc.strerror or exc}") from None
        return tls_endpoint(ep) if self.secure else ep

    def _in_netns(self, network: int) -> list[str]:
        """The command prefix that starts a process in ``network``'s namespace (none: here)."""
        ns = self.mesh.netns_of(network)
        return [] if ns is None else ["ip", "netns", "exec", ns]

    def _endpoint_of(self, role: str) -> str:
        """The endpoint of ``role``'s own network's router (the only one it is given); a jammed role: its link's."""
        return self.role_endpoints.get(role) or self.endpoints[self.mesh.networks[role]]

    def _netns_of_role(self, role: str) -> list[str]:
        """The command prefix that starts ``role`` in its namespace: its jammed link's, else its network's."""
        link = self.netjam.link_of(role) if self.netjam is not None else None
        return ["ip", "netns", "exec", link.netns] if link is not None else self._in_netns(self.mesh.networks[role])

    def _clock_started(self, t0: float) -> None:
        """The realtime clock's origin is known: date it in epoch seconds and start the jammer (or
        tell the external jammers)."""
        self.clock_t0 = (t0, time.time() + (t0 - time.monotonic()))
        if self.netjam is not None:
            self.jammer = Jammer(self.netjam.links, t0, self.clock_t0[1])
            self.jammer.start()
        if self.external_jam:
            write_whole(self._secret_dir() / T0_FILE, {"run_id": self.keys.run_id,
                                                       "t0_epoch_s": round(self.clock_t0[1], 6)})

    def _await_jammers(self) -> None:
        """Wait until every external jammer has its qdiscs in place (``jam-<i>.ready`` of this run)."""
        if not self.external_jam:
            return
        directory = self._secret_dir()

        def ready() -> bool:
            for i in range(len(self.external_jam)):
                if i not in self.external_jammers:
                    rec = read_json(ready_file(directory, i))
                    if isinstance(rec, dict) and rec.get("run_id") == self.keys.run_id:
                        self.external_jammers[i] = rec
            return len(self.external_jammers) == len(self.external_jam)

        def missing() -> str:
            return " (no jammer yet for: " + ", ".join(
                lk.role for i, lk in enumerate(self.external_jam) if i not in self.external_jammers) + ")"

        self._wait(ready, "the jammers of the [network] jam to be ready", max(self.scn.realtime.startup_timeout_s,
                                                                              300.0), missing)
        assert self.events is not None
        for i, rec in sorted(self.external_jammers.items()):
            self.events.write("jammer_ready", link=i, **{k: v for k, v in rec.items() if k != "run_id"})

    def _collect_jammers(self, wait: bool) -> None:
        """Read every external jammer's changes; after a complete run wait for each one's "done" first
        (at most until its last burst's end and a few seconds more)."""
        directory = self._secret_dir()
        deadline = time.monotonic()
        if wait and self.clock_t0 is not None:
            last_off = max(w[1] for link in self.external_jam for w in link.windows)
            deadline = self.clock_t0[0] + last_off + 5.0
        events: list[dict[str, Any]] = []
        errors: list[str] = []
        for i, link in enumerate(self.external_jam):
            if i not in self.external_jammers:
                continue
            changes, done = read_events(events_file(directory, i))
            while (done is None or done.get("run_id") != self.keys.run_id) and self.clock_t0 is not None \
                    and time.monotonic() < deadline:
                time.sleep(0.05)
                changes, done = read_events(events_file(directory, i))
            if done is not None and done.get("run_id") != self.keys.run_id:
                changes, done = [], None  # another run's file: this run's jammer wrote nothing yet
            events += changes
            if done is None and self.clock_t0 is not None:
                errors.append(f"the jammer of {link.role} did not say its schedule was done (its changes may be "
                              "incomplete)")
            elif done is not None:
                errors += [str(e) for e in done.get("errors", [])]
        self.external_events = sorted(events, key=lambda e: float(e.get("wall_time_s", 0.0)))
        self.external_errors = errors

    def _router_file(self, name: str) -> Path:
        """The config file of the further router ``name`` (in the run's secrets directory)."""
        return self._secret_dir() / f"{name.replace('/', '_')}.json5"

    def _start_routers(self, bus: ZenohBus) -> None:
        """Start network 1.., in order, each once the ones it links to listen; tap the embedded router."""
        if self.mesh.routers == 1:
            return
        assert self.events is not None
        self.tap = Tap(bus.session, self.keys)
        if self.external_routers:
            for n in range(1, self.mesh.routers):
                print(f"rrmpc: network {n}'s router is started elsewhere: python -m {ROUTER_MODULE} --secrets-dir "
                      f"{self._secret_dir()} --network {n} (listens on {self.listens[n]}, reached at "
                      f"{self.endpoints[n]}; roles {', '.join(self.mesh.roles_of(n))})", file=sys.stderr)
                self.events.write("router_external", router=router_name(n), network=n, endpoint=self.endpoints[n],
                                  listen=self.listens[n], connects_to=list(self.mesh.connects_to(n)),
                                  config=str(self._router_file(router_name(n))))
            return
        (self.out / "mesh").mkdir(exist_ok=True)
        timeout = self.scn.realtime.startup_timeout_s
        for n in range(1, self.mesh.routers):
            name = router_name(n)
            stem = name.replace("/", "_")
            log = (self.out / "logs" / f"{stem}.log").open("wb")
            proc = subprocess.Popen(
                [*self._in_netns(n), sys.executable, "-m", ROUTER_MODULE, "--config", str(self._router_file(name)),
                 "--run-id", self.keys.run_id, "--record", str(self.out / "mesh" / f"{stem}.json")],
                stdout=subprocess.PIPE, stderr=log, stdin=subprocess.DEVNULL, text=True, start_new_session=True)
            log.close()
            self.routers[n] = proc
            line = _first_line(proc, timeout)
            if not line.startswith("ready "):
                raise RunError(f"router {name} (pid {proc.pid}) did not start within {timeout:.0f} s"
                               f"{_last_line(self.out / 'logs' / f'{stem}.log')}")
            self.events.write("router_ready", router=name, network=n, zid=line.split()[1], pid=proc.pid,
                              endpoint=self.endpoints[n], connects_to=list(self.mesh.connects_to(n)))

    def _wire(self, bus: ZenohBus) -> None:
        reply = encode_control("scenario", {"scenario_toml": self.scn.to_toml(), "run_id": self.keys.run_id,
                                            "run_nonce": self.run_nonce}, self.keys.run_id, self.ring)
        bus.serve(self.keys.scenario(), reply)
        bus.subscribe_liveliness(self.keys.alive_all(), self._on_alive)

    def _launch(self) -> None:
        if self.launch != "local":
            if self.external_routers:
                where = "; ".join(f"{', '.join(self.mesh.roles_of(n))} on {self.endpoints[n]}"
                                  for n in range(self.mesh.routers))
                print(f"rrmpc: waiting for roles {where} (run id {self.keys.run_id})", file=sys.stderr)
            else:
                print(f"rrmpc: waiting for roles {', '.join(self.roles)} on {self.endpoint} "
                      f"(run id {self.keys.run_id})", file=sys.stderr)
            if self.external_jam:
                write_whole(self._secret_dir() / PLAN_FILE, {
                    "run_id": self.keys.run_id, "links": [link.to_json() for link in self.external_jam]})
                for link in self.external_jam:
                    print(f"rrmpc: waiting for the jammer of {link.role}: python -m rrmpc.orchestrator.jammer "
                          f"--secrets-dir {self._secret_dir()} --role {link.role} [--dev IF] in its network "
                          "namespace (root or CAP_NET_ADMIN there)", file=sys.stderr)
            if self.secrets is not None:
                print(f"rrmpc: role credentials in {self.secrets.directory}: give each role its <role>.json5 "
                      f"('/' written '_') with ca.pem, <role>.pem and <role>.key; CA sha256 "
                      f"{self.secrets.ca_fingerprint}", file=sys.stderr)
            return
        env = dict(os.environ)
        prepare = getattr(self.system, "role_environment", None)
        if prepare is not None:  # computed once here, not in every role process
            env.update(prepare(self.scn, self._secret_dir() / "shared"))
        if self.role_start == "fork":
            # Not under logs/, which holds one log per role: the zygote's stderr, removed if empty.
            self.zygote = Zygote(self.scn.to_toml(), env, self.out / "zygote.log", self.scn.realtime.startup_timeout_s)
        for role in self.roles:
            # The orchestrator is there (it started the role): the role may wait for its scenario
            # reply as long as the run's start-up may take (64 roles asking at once on 2 cores
            # have seen more than the 5 s a role started by hand waits).
            args = ["--role", role, "--run-id", self.keys.run_id, "--mode", "client", "--connect", self._endpoint_of(role),
                    "--run-nonce", self.run_nonce, "--orchestrator-timeout", f"{self.scn.realtime.startup_timeout_s:g}",
                    *self._keys_arg(role)]
            if self.secrets is not None:
                args += ["--zenoh-config", str(self.secrets.roles[role].config)]
            log_path = self.out / "logs" / f"{role.replace('/', '_')}.log"
            netns = self._netns_of_role(role)
            if self.zygote is not None and not netns:  # a fork stays in the zygote's namespace
                self.children[role] = self.zygote.fork(args, log_path)
                continue
            log = log_path.open("wb")
            self.children[role] = subprocess.Popen([*netns, sys.executable, "-m", ROLE_MODULE, *args], stdout=log,
                                                   stderr=subprocess.STDOUT, env=env, stdin=subprocess.DEVNULL,
                                                   start_new_session=True)
            log.close()

    # ------------------------------------------------------------------ secrets
    def _secret_dir(self) -> Path:
        """Where this run's credentials and key rings go: ``secrets_dir`` if given; for local
        roles a private (0700) temporary directory removed with this object, so the keys
        outlive no run; for external roles ``<run dir>/secrets/``, to hand out."""
        if self.secrets_dir is not None:
            return Path(self.secrets_dir)
        if self.launch == "local":
            if self._temporary_secrets is None:
                remove_orphaned_secrets(Path(tempfile.gettempdir()))
                self._temporary_secrets = tempfile.TemporaryDirectory(prefix=f"{SECRETS_PREFIX}{os.getpid()}-")
            return Path(self._temporary_secrets.name)
        return self.out / SECRETS_DIRNAME

    def _secrets(self) -> None:
        """Fresh keys for this run: the orchestrator's ring, and every role's ring file in ``secrets/``."""
        if not self.authenticated:  # the warning is printed with the router's open configuration
            return
        compromised = compromised_senders(self.plan.compromised_edges, self.roles)
        rings = generate_keyrings(self.keys.run_id, self.roles, self.layout.receivers, compromised=compromised)
        self.ring = rings[ROLE_ORCHESTRATOR]
        self.key_files = write_keyrings(rings, self._secret_dir())
        if self.launch != "local":
            # what a role started with only --secrets-dir DIR needs besides its credentials:
            # the run it joins and the nonce that proves it is this run (`rrmpc.orchestrator.role`)
            _write_private_text(self._secret_dir() / RUN_ID_FILE, self.keys.run_id)
            _write_private_text(self._secret_dir() / RUN_NONCE_FILE, self.run_nonce)
            print(f"rrmpc: key rings, run id and nonce of this run in {self._secret_dir()}: start each role with "
                  f"--secrets-dir {self._secret_dir()} (or --keys FILE)", file=sys.stderr)

    def _keys_arg(self, role: str) -> list[str]:
        return ["--keys", str(self.key_files[role])] if role in self.key_files else []

    def _await_ready(self) -> None:
        assert self.conductor is not None and self.events is not None
        timeout = self.scn.realtime.startup_timeout_s
        if self.launch != "local":
            timeout = max(timeout, 300.0)
        conductor, roles = self.conductor, len(self.roles)

        def all_ready() -> bool:
            self.progress.startup(len(conductor.ready), roles)
            return conductor.all_ready()

        def not_ready() -> str:
            missing = [r for r in self.roles if r not in conductor.ready]
            if self.mesh.routers > 1:
                missing = [f"{r} (network {self.mesh.networks[r]}, router {self.endpoints[self.mesh.networks[r]]})"
                           for r in missing]
            return f" (not ready: {', '.join(missing)})" if missing else ""

        self._wait(all_ready, "every role to be ready", timeout, not_ready)
        self.ready_s = time.monotonic() - self._t_start
        if self.tap is not None:
            self.tap.poll_links()
        for role in self.roles:
            self.events.write("role_ready", role=role, **self.conductor.ready[role])

    # ------------------------------------------------------------------ inbox
    def _wait(self, done: Callable[[], bool], what: str, timeout_s: float,
              missing: Callable[[], str] | None = None) -> None:
        deadline = time.monotonic() + timeout_s
        while not done():
            if time.monotonic() > deadline:
                raise RunError(f"timed out after {timeout_s:.0f} s waiting for {what}{self._who_is_missing()}"
                               f"{missing() if missing is not None else ''}")
            self._pump(0.05)

    def _who_is_missing(self) -> str:
        ready = self.conductor.ready if self.conductor is not None else {}
        gone = [r for r in self.roles if r in ready and r not in self.alive]
        return f" (roles not alive: {', '.join(gone)})" if gone else ""

    def _pump(self, timeout_s: float) -> None:
        assert self.bus is not None
        self.bus.dispatch(timeout_s)
        self._check_children()

    def _check_children(self) -> None:
        now = time.monotonic()
        if now - self._children_polled < CHILD_POLL_S:
            return
        self._children_polled = now
        for role, proc in self.children.items():
            code = proc.poll()
            if code is not None:
                log = self.out / "logs" / f"{role.replace('/', '_')}.log"
                raise RunError(f"role {role} (pid {proc.pid}) exited with code {code} at step "
                               f"{self.sink.completed}{_last_line(log)}")
        for n, router in self.routers.items():
            code = router.poll()
            if code is not None:
                name = router_name(n)
                log = self.out / "logs" / f"{name.replace('/', '_')}.log"
                raise RunError(f"router {name} (pid {router.pid}) exited with code {code} at step "
                               f"{self.sink.completed}{_last_line(log)}")

    def _on_alive(self, key: str, alive: bool) -> None:
        assert self.conductor is not None
        try:
            role = self.keys.role_from_alive_key(key)
        except ValueError as exc:
            self.conductor.drop(key, str(exc))
            return
        if alive:
            self.alive.add(role)
        else:
            self.alive.discard(role)
            if role in self.roles:
                raise RunError(f"role {role} left the run (liveliness token lost) at step {self.sink.completed}")

    # ------------------------------------------------------------------ recording
    def _write_manifest(self, bus: ZenohBus) -> None:
        import casadi

        assert self.conductor is not None
        roles = {}
        for role in self.roles:
            entry = dict(self.conductor.ready[role])
            if role in self.children:
                entry["launched_pid"] = self.children[role].pid
            roles[role] = entry
        roles["orchestrator"] = {"pid": os.getpid(), "zid": bus.zid(), "zenoh_mode": "router", **host_identity()}
        manifest = {
            "run_id": self.keys.run_id,
            "scenario": self.scn.name,
            "system": self.scn.system,
            "method": self.scn.composition.to_json(),
            "solver": self.scn.solver.to_json(),
            "seed": self.scn.seed,
            "steps": self.scn.steps,
            "clock": self.scn.clock,
            "endpoint": self.endpoint,
            "launch": self.launch,
            "security": self._security_manifest(),
            "roles": roles,
            **({"mesh": self._mesh_manifest()} if self.mesh.routers > 1 else {}),
            "versions": {
                "rrmpc": _version(),
                "python": platform.python_version(),
                "eclipse-zenoh": _dist_version("eclipse-zenoh"),
                "casadi": casadi.__version__,  # type: ignore[attr-defined]
                "numpy": np.__version__,
                "msgpack": _dist_version("msgpack"),
            },
            "git_revision": _git_revision(),
            "started_at": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
            "command": sys.argv,
        }
        (self.out / "manifest.json").write_text(json.dumps(manifest, indent=2) + "\n")

    def _mesh_manifest(self) -> dict[str, Any]:
        """``manifest.json``'s ``mesh``: the plan, each router's endpoint, who started the routers."""
        out = {**self.mesh.to_json(), "endpoints": self.endpoints,
               "router_pids": {router_name(n): p.pid for n, p in self.routers.items()}}
        if self.external_routers:
            linked = self.tap.links.values() if self.tap is not None else ()
            out.update(routers_started="external", listens=self.listens,
                       routers_linked=sorted({str(x["cn"]) for x in linked if str(x["cn"]).startswith("router/")}))
        return out

    def _security_manifest(self) -> dict[str, Any]:
        """Whether the run was secure and the CA's fingerprint (never a key)."""
        if self.secrets is None:
            return {"secure": False}
        return {
            "secure": True,
            "transport": "tls",
            "mutual_tls": True,
            "access_control": "default deny; each role only its own keys",
            "ca_sha256": self.secrets.ca_fingerprint,
            "secrets_dir": None if self._temporary_secrets is not None else str(self.secrets.directory),
        }

    def _stop_roles(self, conductor: Conductor, failure: RunError | None) -> None:
        try:
            conductor.stop(str(failure) if failure else "done")
        except Exception:  # the session may already be unusable; the signals below still work
            pass
        try:
            deadline = time.monotonic() + 5.0
            for proc in self.children.values():
                try:
                    proc.wait(timeout=max(0.1, deadline - time.monotonic()))
                except subprocess.TimeoutExpired:
                    _signal_group(proc, signal.SIGTERM)
            for proc in self.children.values():
                _reap(proc, 3.0)
            if self.zygote is not None:
                self.zygote.close()
        finally:
            self._stop_routers()

    def _stop_routers(self) -> None:
        """End the further routers (after the roles: a role's session needs its router to the end); read their records."""
        if self.tap is not None:
            self.tap.close()
            self.mesh_records[HOME] = self.tap.record()
        for proc in self.routers.values():
            if proc.poll() is None:
                _signal_group(proc, signal.SIGTERM)
        if self.external_routers:
            self._collect_router_records()
        for n, proc in self.routers.items():
            _reap(proc, 5.0)
            if proc.stdout is not None:
                proc.stdout.close()
            record = self.out / "mesh" / f"{router_name(n).replace('/', '_')}.json"
            try:
                self.mesh_records[n] = json.loads(record.read_text())
            except (OSError, ValueError):
                continue

    def _collect_router_records(self) -> None:
        """Ask the routers started elsewhere for their records (``records-wanted``) and read them (at most 5 s)."""
        directory = self._secret_dir()
        try:
            write_whole(directory / RECORDS_WANTED_FILE, {"run_id": self.keys.run_id})
        except OSError:
            return
        deadline = time.monotonic() + 5.0
        wanted = set(range(1, self.mesh.routers))
        while wanted and time.monotonic() < deadline:
            for n in sorted(wanted):
                rec = read_json(record_file(directory, n))
                if isinstance(rec, dict) and rec.get("run_id") == self.keys.run_id:
                    self.mesh_records[n] = rec
                    wanted.discard(n)
            time.sleep(0.05)
        if wanted and self.events is not None:
            self.events.write("router_records_missing", networks=sorted(wanted))

    def _mesh_figures(self) -> dict[str, Any]:
        """``metrics.json``'s ``mesh``: the plan, each router's linked sessions, the data packets' latencies."""
        taps = {n: [tuple(row) for row in rec.get("packets", [])] for n, rec in self.mesh_records.items()}
        latency = latency_figures(self.mesh, taps, self.keys.prefix, self.layout.senders, self.layout.receivers)
        sessions = {str(n): {"zid": rec.get("zid"), "links": rec.get("links", [])}
                    for n, rec in sorted(self.mesh_records.items())}
        return {**self.mesh.to_json(), "hops": {f"{a}-{b}": self.mesh.hops(a, b) for a in range(self.mesh.routers)
                                                for b in range(a + 1, self.mesh.routers)},
                "routers_recorded": sorted(self.mesh_records), "sessions": sessions,
                "latency_ms": {"clock": self.scn.clock, **latency}}

    def _finish(self, failure: RunError | None) -> None:
        assert self.conductor is not None
        attacks: dict[str, Any] = {"plan": self.plan.to_json(), "applied": self.conductor.applied}
        if self.netjam is not None or self.external_jam:
            attacks["network"] = self._network_record()
        (self.out / "attacks.json").write_text(json.dumps(attacks, indent=1) + "\n")
        metrics = self.sink.finish(self.out, self.wall_s)
        metrics.update({
            "complete": failure is None and self.sink.completed == self.scn.steps,
            "error": str(failure) if failure else None,
            "clock": self.scn.clock,
            "dropped_invalid_packets": self.conductor.dropped,
            "rejected_forged": self.conductor.drops_by_code().get("forged", 0),
            "drops_by_code": self.conductor.drops_by_code(),
            "drops_by_role": self.conductor.drops_by_role(),
            "authenticated": self.ring is not None,
            "status_traffic": {"payloads": self.conductor.status_payloads,
                               "messages": self.conductor.status_messages,
                               "packet_reports": self.conductor.packet_reports},
            "clock_overruns": 0,
            "realtime_degraded": False,
            "startup": {"roles": len(self.roles), "ready_s": None if self.ready_s is None else round(self.ready_s, 3)},
            **plan_figures(self.plan, self.sink.completed, self.conductor.applied),
        })
        if self.scn.network is not None:
            metrics["network"] = self._network_figures(attacks.get("network"))
        if self.scn.clock == "realtime":
            metrics.update(self._realtime_figures(metrics.get("network", {}).get("edges", {})))
        if self.mesh.routers > 1:
            metrics["mesh"] = self._mesh_figures()
        (self.out / "metrics.json").write_text(json.dumps(metrics, indent=2) + "\n")
        if metrics["realtime_degraded"]:
            print(degraded_line(metrics, self.scn.realtime.degraded_share), file=sys.stderr)
        if self.events is not None:
            self.events.write("run_end", complete=metrics["complete"], error=metrics["error"], wall_s=self.wall_s)
            self.events.close()
        if self.step_log is not None:
            self.step_log.close()

    def _network_record(self) -> dict[str, Any]:
        """``attacks.json``'s ``network``: the links, the first tick, every on/off change (the ground truth)."""
        assert self.scn.network is not None
        t0 = self.clock_t0
        out = {"transport": self.scn.network.transport, "router_endpoints": [self.endpoint, *self.listen_more],
               "t0_epoch_s": None if t0 is None else round(t0[1], 6)}
        if self.netjam is not None:
            return {**out, "jammer": "orchestrator", "links": [link.to_json() for link in self.netjam.links],
                    "events": [] if self.jammer is None else list(self.jammer.events),
                    "errors": [] if self.jammer is None else list(self.jammer.errors)}
        links = []
        for i, link in enumerate(self.external_jam):
            rec = {k: v for k, v in self.external_jammers.get(i, {}).items() if k != "run_id"}
            links.append({**link.to_json(), "jammed_dev": rec.get("dev"), "jammer": rec or None})
        return {**out, "jammer": "external", "links": links, "events": list(self.external_events),
                "errors": list(self.external_errors)}

    def _network_figures(self, record: dict[str, Any] | None) -> dict[str, Any]:
        """``metrics.json``'s ``network``: per edge, precision and recall of the receivers' detected loss
        against the bursts as applied (`rrmpc.orchestrator.jam_scores`), from the recording."""
        assert self.scn.network is not None
        out: dict[str, Any] = {"transport": self.scn.network.transport}
        if record is None:
            return out
        out.update(t0_epoch_s=record["t0_epoch_s"], t0_source="orchestrator", jammer_errors=len(record["errors"]))
        trajectory = self.out / "trajectory.npz"
        if record["t0_epoch_s"] is None or not trajectory.exists():
            return out
        with np.load(trajectory) as z:
            tr = {k: z[k] for k in z.files}
        delta, frac = self.sink.dt, self.scn.realtime.deadline_fraction
        unsent = self.conductor.ledger.unsent if self.conductor is not None else {}
        scores: dict[str, dict[str, Any]] = {}
        jammed: set[str] = set()
        bursts = []
        for link in record["links"]:
            windows = applied_windows(record["events"], link["role"])
            bursts.append({"role": link["role"], "bursts": len(windows),
                           "jammed_s": round(sum(b - a for a, b in windows), 3)})
            scores.update(edge_scores(tr, link["edges"], link["edges"], windows, record["t0_epoch_s"], delta, frac,
                                      unsent))
            jammed.update(link["edges"])
        scores.update(edge_scores(tr, [e for e in self.scn.edges if e not in jammed], [], [], record["t0_epoch_s"],
                                  delta, frac, unsent))
        out["links"] = bursts
        out["edges"] = {e: {k: v for k, v in sc.items() if not k.endswith("_steps")} for e, sc in scores.items()}
        for e, sc in scores.items():
            if sc["jammed"]:
                print(f"rrmpc: network jam on {e}: precision {sc['precision']}, recall {sc['recall']} "
                      f"({sc['intended']} intended, {sc['detected']} detected steps)", file=sys.stderr)
        return out

    def _realtime_figures(self, jam_scores: dict[str, dict[str, Any]]) -> dict[str, Any]:
        """The realtime clock's figures of ``metrics.json`` and its verdict (`rrmpc.orchestrator.realtime`);
        the deadlines a real-link jam explains (``jam_scores``, ``network.edges``) are the jam's, not misses."""
        assert self.conductor is not None
        metronome = self.conductor.metronome
        summary = self.conductor.ledger.summary(metronome.lateness_ms if metronome is not None else ())
        if jam_scores:
            summary = without_jammed(summary, jam_scores)
        threshold = self.scn.realtime.degraded_share
        summary.update({"late_reports": self.conductor.late_reports, "realtime_degraded_threshold": threshold,
                        "realtime_degraded": degraded(summary, threshold),
                        "clock_scheduling": metronome.scheduling if metronome is not None else None})
        return summary


#: Prefix of a local run's private credentials directory: ``rrmpc-secrets-<pid>-<random>``.
SECRETS_PREFIX = "rrmpc-secrets-"


def remove_orphaned_secrets(tmp: Path) -> list[Path]:
    """Remove the credentials directories of local runs whose orchestrator is gone.

    A SIGKILLed orchestrator cannot remove its private directory; the next local run does,
    when the pid in the directory's name is no longer alive (the keys were good for that
    run only, whose CA is gone with it). Only this user's directories are touched.

    Parameters
    ----------
    tmp : Path
        The temporary directory the runs use.

    Returns
    -------
    list of Path
        The directories removed.
    """
    removed: list[Path] = []
    for d in tmp.glob(f"{SECRETS_PREFIX}*-*"):
        pid_text = d.name[len(SECRETS_PREFIX):].split("-", 1)[0]
        try:
            if not pid_text.isdigit() or d.stat().st_uid != os.getuid():
                continue
            os.kill(int(pid_text), 0)
        except ProcessLookupError:
            shutil.rmtree(d, ignore_errors=True)
            removed.append(d)
        except (OSError, ValueError):
            continue
    return removed


def plan_attacked(plan: AttackPlan) -> Callable[[str, int], bool]:
    """``attacked(edge, k)``: whether the plan attacks ``edge`` at step ``k`` (any kind).

    Parameters
    ----------
    plan : AttackPlan
        The run's plan.

    Returns
    -------
    callable
        The plan's ground truth as a function (False for an unknown edge or step).
    """
    tables = {e: plan.attacked(e) for e in plan.edges}

    def attacked(edge: str, k: int) -> bool:
        table = tables.get(edge)
        return bool(table is not None and 0 <= k < table.size and table[k])

    return attacked


def plan_figures(plan: AttackPlan, steps: int, applied: list[dict[str, Any]]) -> dict[str, Any]:
    """The attack's ground truth over the recorded steps, whatever the load.

    The recording's own counts (``attacked_steps``, ``attacked_edge_steps``) are the
    attacker's decisions that reached the orchestrator while their step was open; in an
    overloaded realtime run a decision may come later, or a packet never be sent. These
    figures do not depend on that.

    Parameters
    ----------
    plan : AttackPlan
        The run's plan.
    steps : int
        Steps recorded.
    applied : list of dict
        Every decision the attacker reported (attacks.json's ``applied``), late ones included.

    Returns
    -------
    dict
        ``plan_attacked_edge_steps`` (sum over edges of the steps the plan jams or deceives)
        and ``applied_dropped_packets`` (the attacker's drops of packets stamped in those steps).
    """
    return {
        "plan_attacked_edge_steps": int(sum(int(plan.attacked(e)[:steps].sum()) for e in plan.edges)),
        "applied_dropped_packets": sum(1 for a in applied if not a["forwarded"] and a["k"] < steps),
    }


def _signal_group(proc: RoleProcess, sig: int) -> None:
    try:
        os.killpg(proc.pid, sig)
    except ProcessLookupError:
        pass


def _reap(proc: RoleProcess, timeout_s: float) -> None:
    """Wait up to ``timeout_s`` s for ``proc`` to exit; then SIGKILL its process group and wait."""
    try:
        proc.wait(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        _signal_group(proc, signal.SIGKILL)
        proc.wait()


def _first_line(proc: subprocess.Popen[str], timeout_s: float) -> str:
    """The first line ``proc`` writes on its stdout within ``timeout_s`` s ("" if none, or if it exits)."""
    import select

    assert proc.stdout is not None
    ready, _, _ = select.select([proc.stdout], [], [], timeout_s)
    return proc.stdout.readline().strip() if ready else ""


def _last_line(log: Path) -> str:
    try:
        lines = [ln for ln in log.read_text(errors="replace").splitlines() if ln.strip()]
    except OSError:
        return ""
    return f": {lines[-1].strip()}" if lines else ""


def _dist_version(name: str) -> str | None:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version(name)
    except PackageNotFoundError:
        return None


def _version() -> str | None:
    return _dist_version("rrmpc")


def _git_revision() -> str | None:
    """HEAD of the source tree; in a container image (no git) the revision it was built from."""
    here = Path(__file__).resolve().parent.parent
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], cwd=here, capture_output=True, text=True, timeout=5)
    except (OSError, subprocess.TimeoutExpired):
        out = None
    if out is not None and out.returncode == 0 and out.stdout.strip():
        return out.stdout.strip()
    return os.environ.get("RRMPC_GIT_REVISION") or None
