"""A run across networks: the mesh of Zenoh routers, which role sits behind which, and its figures.

Pure description, validated once (`plan_mesh`); the processes are `rrmpc.orchestrator.router`,
started and supervised by the orchestrator (`rrmpc.orchestrator.runner`). Network 0 is the
orchestrator's own embedded router; networks 1..N-1 each have a router process of their own.
The routers are linked to each other only:

* ``full``: every router connects to every router of a lower number (each pair linked once);
* ``line``: router n connects to router n-1 (0 - 1 - 2 - ...), so network 2 reaches network 0
  through network 1 (two router hops).

Where each role sits, deterministically: the plant and the attacker proxy on network 0 (with the
orchestrator, whose clock and recording they serve every step); the controllers, in the layout's
order, round robin starting at network 1 (controller j on network ``(j + 1) mod N``), so with N-1
controllers or more no network is empty. A role's session connects to its own network's router
only; every data packet still goes through the attacker proxy (senders put ``tx/<edge>``, the
proxy, on network 0, republishes ``rx/<edge>``), so a packet between networks a and b crosses the
router links a -> 0 -> b.

Routers started elsewhere (``rrmpc run --launch external --mesh N --mesh-hosts H0,H1,..``, the
compose profile ``docker-compose.mesh.yml``): the orchestrator writes every further router's
config into the secrets directory and starts none; each is started by whoever runs network n
(``python -m rrmpc.orchestrator.router --secrets-dir DIR --network n``). Then ``hosts`` are the
names (or addresses) a network's roles and the other routers reach its router at, each
optionally with ``:PORT``; every further router listens on all its addresses
(`external_endpoints`).

Figures (`latency_figures`): every router taps the run's data keys and notes when each packet
passed it (``time.monotonic()``, one clock for every process of the host). Per packet, the added
latency of h router hops is the time at a router h links away from the packet's first router
minus the time at its first router; per attackable edge, the path latency is from the sender's
router (its ``tx`` put) to the receiver's router (the proxy's ``rx`` put of the same bytes),
grouped by the router hops on that path (0: sender, proxy and receiver behind one router).
A router's time is when its tap's callback ran: in a router process that follows the packet's
arrival closely; network 0's tap runs in the orchestrator's process, whose main thread (the clock,
the recording) it waits for (Python's GIL), so figures involving network 0 include that wait;
``pair`` (per first router and router) tells them apart.
"""

from __future__ import annotations

import ipaddress
import re
import statistics
from collections import deque
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from rrmpc.wire.errors import ConfigError
from rrmpc.wire.keys import ROLE_ATTACKER, ROLE_PLANT

__all__ = ["TOPOLOGIES", "MAX_ROUTERS", "DEFAULT_PORT", "Mesh", "plan_mesh", "router_name", "split_host",
           "external_endpoints", "latency_figures"]

#: How the routers are linked.
TOPOLOGIES = ("full", "line")

#: The most routers a run may have (one process each).
MAX_ROUTERS = 8

#: The network of the orchestrator's router, the plant and the attacker proxy.
HOME = 0

#: The port a router started elsewhere listens on when neither its host entry nor ``--listen`` names one.
DEFAULT_PORT = 7447

#: A host name (RFC 1123 labels) or an IPv4 address.
HOST_RE = re.compile(r"(?=.{1,253}$)[A-Za-z0-9]([A-Za-z0-9-]{0,61}[A-Za-z0-9])?(\.[A-Za-z0-9]([A-Za-z0-9-]{0,61}[A-Za-z0-9])?)*")


def router_name(network: int) -> str:
    """The name (and certificate CN) of network ``network``'s router: ``orchestrator`` for 0, else ``router/<n>``.

    Parameters
    ----------
    network : int
        The network's number.

    Returns
    -------
    str
        The router's name.
    """
    return "orchestrator" if network == HOME else f"router/{network}"


@dataclass(frozen=True)
class Mesh:
    """The routers of a run and the network of every role.

    Attributes
    ----------
    routers : int
        Number of routers (networks), 1 for the single-router run.
    topology : str
        One of `TOPOLOGIES`.
    networks : dict of str to int
        Role -> the network whose router its session connects to.
    hosts : tuple of str
        Per network, the IPv4 address its router listens on (empty: every router on loopback);
        routers started elsewhere: the ``HOST[:PORT]`` its router is reached at.
    netns : tuple of (str or None)
        Per network, the Linux network namespace its router and roles run in (None: where
        the orchestrator runs; always None for network 0). Empty: no namespaces.
    """

    routers: int
    topology: str
    networks: dict[str, int]
    hosts: tuple[str, ...] = ()
    netns: tuple[str | None, ...] = ()

    def netns_of(self, network: int) -> str | None:
        """The network namespace of ``network``'s router and roles (None: the orchestrator's)."""
        return self.netns[network] if self.netns else None

    @property
    def links(self) -> tuple[tuple[int, int], ...]:
        """``(n, m)``: router n connects to router m (m < n); every router-to-router link once."""
        if self.topology == "line":
            return tuple((n, n - 1) for n in range(1, self.routers))
        return tuple((n, m) for n in range(1, self.routers) for m in range(n))

    def connects_to(self, network: int) -> tuple[int, ...]:
        """The routers router ``network`` opens links to (lower numbers, already listening)."""
        return tuple(m for n, m in self.links if n == network)

    def hops(self, a: int, b: int) -> int:
        """Router-to-router links between networks ``a`` and ``b`` on the shortest path."""
        seen = {a: 0}
        todo = deque([a])
        while todo:
            n = todo.popleft()
            if n == b:
                return seen[n]
            for x, y in self.links:
                for nxt in ((y,) if x == n else (x,) if y == n else ()):
                    if nxt not in seen:
                        seen[nxt] = seen[n] + 1
                        todo.append(nxt)
        raise ValueError(f"networks {a} and {b} are not linked")

    def roles_of(self, network: int) -> tuple[str, ...]:
        """The roles behind router ``network``, in launch order."""
        return tuple(r for r, n in self.networks.items() if n == network)

    def to_json(self) -> dict[str, Any]:
        """The plan as JSON: routers, topology, links, each router's name and each role's network."""
        out: dict[str, Any] = {"routers": self.routers, "topology": self.topology,
                               "links": [list(link) for link in self.links],
                               "router_names": [router_name(n) for n in range(self.routers)],
                               "networks": dict(self.networks)}
        if self.hosts:
            out["hosts"] = list(self.hosts)
        if self.netns:
            out["netns"] = list(self.netns)
        return out


#: A network namespace's name, as ``ip netns`` keeps it under ``/run/netns``.
NETNS_RE = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]{0,63}")


def split_host(entry: str) -> tuple[str, int | None]:
    """``HOST[:PORT]`` as (host, port or None).

    Parameters
    ----------
    entry : str
        A host name or IPv4 address, optionally followed by ``:PORT``.

    Returns
    -------
    tuple of (str, int or None)
        The host and the port (None: none given).

    Raises
    ------
    ConfigError
        One line: not a host name or IPv4 address, or a port outside 1..65535.
    """
    host, sep, port = entry.partition(":")
    if not HOST_RE.fullmatch(host) or (sep and not re.fullmatch(r"[0-9]{1,5}", port)):
        raise ConfigError(f"--mesh-hosts: not a host name or address with an optional :PORT: {entry!r:.60}")
    if sep and not 1 <= int(port) <= 65535:
        raise ConfigError(f"--mesh-hosts: port out of range in {entry!r:.60}")
    return host, int(port) if sep else None


def external_endpoints(mesh: Mesh, listen: str | None) -> tuple[list[str], list[str]]:
    """Where each router of a mesh started elsewhere is reached, and where it listens.

    Router n is reached at ``tcp/<host n>:<port n>`` and, n >= 1, listens on
    ``tcp/0.0.0.0:<port n>`` (all its addresses: a router on two networks is reached at a
    different address from each). Port n is its host entry's, else the port of ``listen``,
    else `DEFAULT_PORT`. Network 0 listens on ``listen`` (default ``tcp/0.0.0.0:<port 0>``).

    Parameters
    ----------
    mesh : Mesh
        The plan; ``hosts`` holds one ``HOST[:PORT]`` per network.
    listen : str or None
        The embedded router's ``--listen`` (``<proto>/<host>:<port>``), or None.

    Returns
    -------
    tuple of (list of str, list of str)
        Per network, the endpoint to connect to and the endpoint its router listens on.

    Raises
    ------
    ConfigError
        One line: network 0's port is not the one of ``listen``, or two routers would listen
        on one port of one host.
    """
    base = DEFAULT_PORT if listen is None else int(listen.rsplit(":", 1)[1].split("?")[0].split("#")[0])
    dial, bind = [], []
    for n, entry in enumerate(mesh.hosts):
        host, port = split_host(entry)
        if n == HOME and port is not None and port != base:
            raise ConfigError(f"--mesh-hosts: network 0 is the embedded router, listening on port {base} "
                              f"(--listen), not {port}")
        port = base if port is None else port
        dial.append(f"tcp/{host}:{port}")
        bind.append(listen if n == HOME and listen is not None else f"tcp/0.0.0.0:{port}")
    if len(set(dial)) != len(dial):
        raise ConfigError("--mesh-hosts names a router twice: each network needs its own HOST[:PORT]")
    return dial, bind


def plan_mesh(roles: Sequence[str], routers: int, topology: str = "full", *, hosts: Sequence[str] = (),
              netns: Sequence[str] = (), external: bool = False) -> Mesh:
    """The mesh of ``routers`` networks for a run's ``roles`` (module docstring: who sits where).

    Parameters
    ----------
    roles : sequence of str
        The run's role processes (the layout's order).
    routers : int
        Number of routers, 1 to `MAX_ROUTERS`.
    topology : str
        One of `TOPOLOGIES`.
    hosts : sequence of str
        The IPv4 address of each network's router, network 0 first (empty: loopback for all).
    netns : sequence of str
        The network namespaces of networks 1..N-1 (empty: none); network 0 is the
        orchestrator's own. Needs ``hosts``: a router in another namespace is not on the
        orchestrator's loopback.

    Returns
    -------
    Mesh
        The validated plan.

    Raises
    ------
    ConfigError
        One line: a bad count or topology, a network that would have no role, or hosts or
        namespaces that do not fit the routers.
    """
    if isinstance(routers, bool) or not isinstance(routers, int) or not 1 <= routers <= MAX_ROUTERS:
        raise ConfigError(f"--mesh must be a number of routers from 1 to {MAX_ROUTERS}, got {routers!r}")
    if topology not in TOPOLOGIES:
        raise ConfigError(f"--mesh-topology must be one of {', '.join(TOPOLOGIES)}, got {topology!r:.40}")
    home = (ROLE_PLANT, ROLE_ATTACKER)
    spread = [r for r in roles if r not in home]
    if routers > 1 and len(spread) < routers - 1:
        raise ConfigError(f"--mesh {routers} leaves a network without a role: the scenario has {len(spread)} "
                          f"controller(s) for networks 1..{routers - 1} (at most --mesh {len(spread) + 1})")
    networks = {r: HOME for r in roles if r in home}
    for j, role in enumerate(spread):
        networks[role] = (j + 1) % routers
    hosts, netns = tuple(hosts), tuple(netns)
    if external and routers > 1:
        if not hosts:
            raise ConfigError("--mesh with --launch external needs --mesh-hosts H0,H1,..: where each network's "
                              "router is reached (its roles and the other routers connect there)")
        if netns:
            raise ConfigError("--mesh-netns starts the routers and roles here: it needs --launch local")
        if len(hosts) != routers:
            raise ConfigError(f"--mesh-hosts names {len(hosts)} router(s) for {routers} routers (network 0 first)")
        for host in hosts:
            split_host(host)
        if len(set(hosts)) != len(hosts):
            raise ConfigError("--mesh-hosts names a router twice: each network needs its own HOST[:PORT]")
    elif hosts:
        if len(hosts) != routers:
            raise ConfigError(f"--mesh-hosts names {len(hosts)} address(es) for {routers} routers (network 0 first)")
        for host in hosts:
            try:
                ipaddress.IPv4Address(host)
            except ValueError:
                raise ConfigError(f"--mesh-hosts: not an IPv4 address: {host!r:.60}") from None
        if len(set(hosts)) != len(hosts):
            raise ConfigError("--mesh-hosts names an address twice: each router needs its own")
    if netns:
        if len(netns) != routers - 1:
            raise ConfigError(f"--mesh-netns names {len(netns)} namespace(s) for networks 1..{routers - 1} "
                              f"(network 0 is the orchestrator's own)")
        for name in netns:
            if not NETNS_RE.fullmatch(name):
                raise ConfigError(f"--mesh-netns: not a network namespace name: {name!r:.60}")
        if len(set(netns)) != len(netns):
            raise ConfigError("--mesh-netns names a namespace twice: each network needs its own")
        if not hosts:
            raise ConfigError("--mesh-netns needs --mesh-hosts: the routers' addresses in their namespaces")
    return Mesh(routers, topology, {r: networks[r] for r in roles}, hosts, (None, *netns) if netns else ())


def _stats(values: Sequence[float]) -> dict[str, Any]:
    a = np.asarray(values, dtype=float) * 1e3
    return {"p50": round(float(np.percentile(a, 50)), 4), "p99": round(float(np.percentile(a, 99)), 4),
            "max": round(float(a.max()), 4), "mean": round(statistics.fmean(a.tolist()), 4), "n": int(a.size)}


def latency_figures(mesh: Mesh, taps: Mapping[int, Sequence[tuple[str, str, float]]], prefix: str,
                    senders: Mapping[str, str], receivers: Mapping[str, Sequence[str]]) -> dict[str, Any]:
    """Per-hop and per-path latency of the run's data packets, from every router's tap.

    Parameters
    ----------
    mesh : Mesh
        The run's mesh.
    taps : mapping of int to sequence of (str, str, float)
        Per network, what its router saw: (key, digest of the payload, ``time.monotonic()`` s).
    prefix : str
        The run's key prefix (``rrmpc/<run_id>``).
    senders : mapping of str to str
        Attackable edge -> its sending role (the layout's).
    receivers : mapping of str to sequence of str
        Channel -> its receiving roles (the layout's; control-plane channels are skipped).

    Returns
    -------
    dict
        ``hop``: {h: {p50, p99, max, mean, n} in ms} for h >= 1 router links from a packet's
        first router; ``pair``: the same per (first router, router) as ``"a->b"``; ``path``: from
        the sender's router to each receiver's router, keyed by the router hops on the path
        through the proxy; ``packets``: packets seen.
    """
    seen: dict[tuple[str, str], dict[int, float]] = {}
    for network, rows in taps.items():
        for key, digest, t in rows:
            seen.setdefault((key, digest), {}).setdefault(network, t)
    data = f"{prefix}/data/"
    hop: dict[int, list[float]] = {}
    pair: dict[tuple[int, int], list[float]] = {}
    path: dict[int, list[float]] = {}
    attacker = mesh.networks.get(ROLE_ATTACKER, HOME)
    for (key, digest), at in seen.items():
        if not key.startswith(data):
            continue
        direction, _, edge = key[len(data):].partition("/")
        sender = senders.get(edge)
        if direction == "tx" and sender is not None:
            origin = mesh.networks.get(sender)
        elif direction == "rx":
            origin = attacker
        else:
            continue
        if origin is None or origin not in at:
            continue
        for network, t in at.items():
            if network != origin:
                hop.setdefault(mesh.hops(origin, network), []).append(t - at[origin])
                pair.setdefault((origin, network), []).append(t - at[origin])
        if direction == "tx" and sender is not None:
            forwarded = seen.get((f"{data}rx/{edge}", digest), {})
            for receiver in receivers.get(edge, ()):
                r_net = mesh.networks.get(receiver)
                if r_net is not None and r_net in forwarded:
                    hops = mesh.hops(origin, attacker) + mesh.hops(attacker, r_net)
                    path.setdefault(hops, []).append(forwarded[r_net] - at[origin])
    return {"hop": {str(h): _stats(v) for h, v in sorted(hop.items())},
            "pair": {f"{a}->{b}": _stats(v) for (a, b), v in sorted(pair.items())},
            "path": {str(h): _stats(v) for h, v in sorted(path.items())},
            "packets": len(seen)}
