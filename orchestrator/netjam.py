"""Real-link jamming of a run (``[network]`` with ``[[network.jam]]``): the links, the jammer, the cleanup.

Each jammed role runs in a Linux network namespace of its own, ``rrjam-<tag>-<i>`` (``tag``:
8 hex digits of the run id's SHA-256), linked to the orchestrator's namespace by a veth pair
``rrj<tag>h<i>`` (host side) / ``rrj<tag>n<i>`` (namespace side) with a /30 of the
documentation range 192.0.2.0/24 (from 192.0.2.200/30 up, never .0-.199: on some machines
eth0 itself is 192.0.2.2/24 with its gateway at 192.0.2.1; a block is taken only if none of its
addresses is in use, a gateway, or inside a more specific route, and no live run of this
program holds it). The embedded router listens on each link's host-side address; the jammed
role connects there, every other role too (a local address).

Layout of this module:

* pure: `plan_links` (names, addresses, the windows and the edges each link carries),
  `setup_commands` / `jam_commands` / `unjam_commands` (the ``ip``/``tc`` argument lists),
  `jam_events` (the on/off schedule of every link, in time order), `applied_windows` (the
  ground truth's windows from the recorded changes);
* the adapter: `NetJam` creates and removes the links (``subprocess`` with argument lists, no
  shell), `Jammer` (a thread of the orchestrator) applies and removes the impairments at
  their wall times, counted from the first step's tick;
* cleanup: every run records what it creates, before creating it, in a state file
  ``<STATE_DIR>/<tag>.json`` with the orchestrator's pid (and its start time, so a reused pid
  is not mistaken for it). `cleanup_network` removes what the state files of dead
  orchestrators list (stopping the processes left in those namespaces first), and nothing
  else: a namespace this program did not record is never touched.
"""

from __future__ import annotations

import hashlib
import ipaddress
import json
import os
import shutil
import signal
import socket
import subprocess
import threading
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from rrmpc.scenario import JamConfig, NetworkConfig, jam_windows
from rrmpc.wire.errors import ConfigError

__all__ = ["NETNS_PREFIX", "STATE_DIR", "Link", "run_tag", "plan_links", "link_edges", "plan_external_links", "external_link",
           "standing_commands", "setup_commands",
           "jam_commands", "unjam_commands", "jam_events", "applied_windows", "check_tools", "NetJam", "Jammer",
           "cleanup_network", "free_port", "run_command"]

#: Every namespace this module creates starts with this.
NETNS_PREFIX = "rrjam-"

#: Where the runs' state files go (tmpfs: gone with the namespaces at a reboot).
STATE_DIR = Path(os.environ.get("RRMPC_NETJAM_STATE_DIR", "/run/rrmpc/netjam"))

#: The /30 blocks of 192.0.2.0/24 a run may take, in order.
POOL = tuple(ipaddress.IPv4Network(f"192.0.2.{base}/30") for base in range(200, 256, 4))

#: Seconds a tc or ip call may take before the jammer counts it as failed.
COMMAND_TIMEOUT_S = 10.0


@dataclass(frozen=True)
class Link:
    """One jammed role's link: its namespace, veth pair, addresses, schedule and edges.

    Attributes
    ----------
    role : str
        The role that runs in the namespace.
    netns : str
        The namespace (``rrjam-<tag>-<i>``); "" for a link the run did not build, jammed from
        inside the role's own namespace (`external_link`, `rrmpc.orchestrator.jammer`).
    host_if : str
        The veth end in the orchestrator's namespace ("" on an external link).
    ns_if : str
        The veth end in ``netns`` (the jam is on its egress: the role's uplink); on an
        external link the role's interface (a container's ``eth0``).
    host_ip : str
        The router's address on this link ("" on an external link).
    ns_ip : str
        The role's address ("" on an external link).
    jam : JamConfig
        The schedule and mode.
    windows : tuple of (float, float)
        The intended bursts, seconds after the first step's tick (`rrmpc.scenario.jam_windows`).
    edges : tuple of str
        The attackable edges whose packets the jam hits (the role's uplink carries those it
        sends; ``down`` also those it receives).
    prefix_len : int
        The link's prefix length (30).
    """

    role: str
    netns: str
    host_if: str
    ns_if: str
    host_ip: str
    ns_ip: str
    jam: JamConfig
    windows: tuple[tuple[float, float], ...]
    edges: tuple[str, ...]
    prefix_len: int = 30

    def to_json(self) -> dict[str, Any]:
        """The link as recorded in attacks.json's ``network``."""
        return {"role": self.role, "netns": self.netns, "host_if": self.host_if, "ns_if": self.ns_if,
                "host_ip": self.host_ip, "ns_ip": self.ns_ip, "prefix_len": self.prefix_len,
                "jammed_dev": f"{self.netns}/{self.ns_if}" if self.netns else self.ns_if,
                "direction": "both" if self.jam.mode == "down" else "egress",
                "schedule": self.jam.to_json(), "edges": list(self.edges),
                "intended_windows_s": [list(w) for w in self.windows]}


def run_tag(run_id: str) -> str:
    """The 8 hex digits that name a run's namespaces and links.

    Parameters
    ----------
    run_id : str
        The run's id.

    Returns
    -------
    str
        The first 8 hex digits of the id's SHA-256.
    """
    return hashlib.sha256(run_id.encode()).hexdigest()[:8]


def link_edges(jam: JamConfig, senders: Mapping[str, str], receivers: Mapping[str, Sequence[str]]) -> tuple[str, ...]:
    """The attackable edges a jam on ``jam.role``'s link hits.

    Parameters
    ----------
    jam : JamConfig
        The jam.
    senders : mapping of str to str
        Attackable edge -> its sending role (the layout's).
    receivers : mapping of str to sequence of str
        Channel -> its receiving roles (the layout's).

    Returns
    -------
    tuple of str
        The edges the role sends (its uplink), and with ``down`` also those it receives.
    """
    out = [e for e, s in senders.items() if s == jam.role]
    if jam.mode == "down":
        out += [e for e in senders if jam.role in receivers.get(e, ()) and e not in out]
    return tuple(out)


def plan_links(network: NetworkConfig, run_id: str, duration_s: float, senders: Mapping[str, str],
               receivers: Mapping[str, Sequence[str]], taken: Iterable[ipaddress.IPv4Network] = ()) -> list[Link]:
    """The links of a run: one per ``[[network.jam]]``, each on a free /30 of `POOL`.

    Parameters
    ----------
    network : NetworkConfig
        The scenario's section.
    run_id : str
        The run's id (`run_tag`).
    duration_s : float
        The run's length, steps x delta (`rrmpc.scenario.jam_windows`).
    senders, receivers : mapping
        The layout's (`link_edges`).
    taken : iterable of IPv4Network
        Blocks not to use (in use on this machine, or held by another live run).

    Returns
    -------
    list of Link
        In the section's order.

    Raises
    ------
    ConfigError
        A jam with no burst inside the run, or no free block left.
    """
    tag = run_tag(run_id)
    busy = list(taken)
    free = [b for b in POOL if not any(b.overlaps(t) for t in busy)]
    if len(free) < len(network.jam):
        raise ConfigError(f"[network]: {len(network.jam)} jammed link(s) need as many free /30 blocks of "
                          f"192.0.2.200-255; only {len(free)} are unused here (ip -4 addr, ip -4 route)")
    links = []
    for i, jam in enumerate(network.jam):
        windows = tuple(jam_windows(jam, duration_s))
        if not windows:
            raise ConfigError(f"network.jam[{i + 1}]: no burst starts before the run ends ({duration_s:g} s)")
        hosts = list(free[i].hosts())
        links.append(Link(jam.role, f"{NETNS_PREFIX}{tag}-{i}", f"rrj{tag}h{i}", f"rrj{tag}n{i}", str(hosts[0]),
                          str(hosts[1]), jam, windows, link_edges(jam, senders, receivers), free[i].prefixlen))
    return links


def plan_external_links(network: NetworkConfig, duration_s: float, senders: Mapping[str, str],
                        receivers: Mapping[str, Sequence[str]]) -> list[Link]:
    """The links of a run whose jammed roles start elsewhere: schedule and edges, no namespace or address.

    Each is applied by a jammer beside its role (`rrmpc.orchestrator.jammer`), on the role's own
    interface, which only that jammer knows.

    Parameters
    ----------
    network : NetworkConfig
        The scenario's section.
    duration_s : float
        The run's length, steps x delta.
    senders, receivers : mapping
        The layout's (`link_edges`).

    Returns
    -------
    list of Link
        In the section's order.

    Raises
    ------
    ConfigError
        A jam with no burst inside the run.
    """
    links = []
    for i, jam in enumerate(network.jam):
        windows = tuple(jam_windows(jam, duration_s))
        if not windows:
            raise ConfigError(f"network.jam[{i + 1}]: no burst starts before the run ends ({duration_s:g} s)")
        links.append(Link(jam.role, "", "", "", "", "", jam, windows, link_edges(jam, senders, receivers)))
    return links


def external_link(record: Mapping[str, Any], dev: str) -> Link:
    """A link of the run's plan that an external jammer applies in its own namespace on ``dev``.

    Parameters
    ----------
    record : mapping
        The link as the orchestrator planned and recorded it (`Link.to_json`).
    dev : str
        The role's interface in the jammer's namespace (a container's ``eth0``).

    Returns
    -------
    Link
        The link, with no namespace, veth pair or addresses of the run's own.
    """
    sched = record["schedule"]
    windows = tuple((float(a), float(b)) for a, b in record["intended_windows_s"])
    jam = JamConfig(role=str(record["role"]), mode=str(sched["mode"]), windows=windows, rate=sched.get("rate"),
                    burst=sched.get("burst"), latency=sched.get("latency"))
    return Link(jam.role, "", "", dev, "", "", jam, windows, tuple(record["edges"]))


def _tc(link: Link) -> list[str]:
    return ["tc", "-n", link.netns] if link.netns else ["tc"]


def _ip(link: Link) -> list[str]:
    return ["ip", "-n", link.netns] if link.netns else ["ip"]


def standing_commands(link: Link) -> list[list[str]]:
    """The qdiscs a burst of ``link`` builds on (drop: an htb, class 1:1 passes, 1:2 holds 0 packets).

    Parameters
    ----------
    link : Link
        The link.

    Returns
    -------
    list of list of str
        Empty for tbf and down.
    """
    if link.jam.mode != "drop":
        return []
    tc, dev = _tc(link), link.ns_if
    return [
        [*tc, "qdisc", "replace", "dev", dev, "root", "handle", "1:", "htb", "default", "1", "r2q", "1000"],
        [*tc, "class", "add", "dev", dev, "parent", "1:", "classid", "1:1", "htb", "rate", "1gbit"],
        [*tc, "class", "add", "dev", dev, "parent", "1:", "classid", "1:2", "htb", "rate", "1gbit"],
        [*tc, "qdisc", "add", "dev", dev, "parent", "1:2", "handle", "20:", "pfifo", "limit", "0"],
    ]


def setup_commands(link: Link) -> list[list[str]]:
    """The ``ip``/``tc`` calls that build ``link`` (namespace, veth pair, addresses, standing qdisc).

    Parameters
    ----------
    link : Link
        The link.

    Returns
    -------
    list of list of str
        In order; the drop jammer's standing htb (class 1:1 passes, class 1:2 holds 0 packets)
        is part of the set-up, so a burst is one filter.
    """
    ns, cidr = link.netns, f"/{link.prefix_len}"
    cmds = [
        ["ip", "netns", "add", ns],
        ["ip", "link", "add", link.host_if, "type", "veth", "peer", "name", link.ns_if],
        ["ip", "link", "set", link.ns_if, "netns", ns],
        ["ip", "addr", "add", link.host_ip + cidr, "dev", link.host_if],
        ["ip", "link", "set", link.host_if, "up"],
        ["ip", "-n", ns, "link", "set", "lo", "up"],
        ["ip", "-n", ns, "addr", "add", link.ns_ip + cidr, "dev", link.ns_if],
        ["ip", "-n", ns, "link", "set", link.ns_if, "up"],
    ]
    return cmds + standing_commands(link)


def jam_commands(link: Link) -> list[list[str]]:
    """The calls that start a burst on ``link``.

    Parameters
    ----------
    link : Link
        The link.

    Returns
    -------
    list of list of str
        drop: a match-all u32 filter to class 1:2; tbf: the token bucket as root qdisc; down: the
        namespace's veth end down.
    """
    tc = _tc(link)
    if link.jam.mode == "drop":
        return [[*tc, "filter", "add", "dev", link.ns_if, "parent", "1:", "protocol", "all", "pref", "1", "u32",
                 "match", "u32", "0", "0", "classid", "1:2"]]
    if link.jam.mode == "tbf":
        return [[*tc, "qdisc", "replace", "dev", link.ns_if, "root", "tbf", "rate", str(link.jam.rate), "burst",
                 str(link.jam.burst), "latency", str(link.jam.latency)]]
    return [[*_ip(link), "link", "set", link.ns_if, "down"]]


def unjam_commands(link: Link) -> list[list[str]]:
    """The calls that end a burst on ``link``.

    Parameters
    ----------
    link : Link
        The link.

    Returns
    -------
    list of list of str
        drop: the filter removed; tbf: the qdisc removed (which purges what it still queued);
        down: the veth end up again.
    """
    tc = _tc(link)
    if link.jam.mode == "drop":
        return [[*tc, "filter", "del", "dev", link.ns_if, "parent", "1:", "pref", "1"]]
    if link.jam.mode == "tbf":
        return [[*tc, "qdisc", "del", "dev", link.ns_if, "root"]]
    return [[*_ip(link), "link", "set", link.ns_if, "up"]]


def jam_events(links: Sequence[Link]) -> list[tuple[float, int, str, tuple[float, float]]]:
    """Every on/off change of the run: ``(seconds after the first tick, link index, "on"|"off", window)``.

    Parameters
    ----------
    links : sequence of Link
        The run's links.

    Returns
    -------
    list of tuple
        Sorted by time; at equal times an "off" comes first.
    """
    out = []
    for i, link in enumerate(links):
        for w in link.windows:
            out += [(w[0], i, "on", w), (w[1], i, "off", w)]
    return sorted(out, key=lambda e: (e[0], e[2] != "off", e[1]))


def applied_windows(events: Sequence[Mapping[str, Any]], role: str) -> list[tuple[float, float]]:
    """The bursts as applied on one link: each "on" change paired with the next "off" (wall times).

    Parameters
    ----------
    events : sequence of mapping
        The jammer's recorded changes (attacks.json's ``network.events``).
    role : str
        The link's role (one link per role).

    Returns
    -------
    list of (float, float)
        ``(on, off)`` epoch seconds, after tc returned; a failed change is skipped.
    """
    out, on = [], None
    for e in events:
        if e.get("role") != role or not e.get("ok", False):
            continue
        if e["event"] == "on":
            on = e["wall_time_s"]
        elif e["event"] == "off" and on is not None:
            out.append((on, e["wall_time_s"]))
            on = None
    return out


# ---------------------------------------------------------------------------- the adapter
def check_tools() -> None:
    """Raise a one-line `ConfigError` unless this process is root and has iproute2 (``ip``, ``tc``)."""
    if os.geteuid() != 0:
        raise ConfigError("[network] jam builds network namespaces and qdiscs (ip netns, tc): it needs root "
                          "(rrmpc cleanup-network too)")
    missing = [t for t in ("ip", "tc") if shutil.which(t) is None]
    if missing:
        raise ConfigError(f"[network] jam needs iproute2: no {' or '.join(missing)} on PATH")


def run_command(cmd: Sequence[str], check: bool = True) -> subprocess.CompletedProcess[str]:
    """One ``ip``/``tc`` call (an argument list, no shell).

    Parameters
    ----------
    cmd : sequence of str
        The command.
    check : bool
        Raise `OSError` (with the command's last line of output) when it fails.

    Returns
    -------
    subprocess.CompletedProcess
        Its exit code and output.
    """
    out = subprocess.run(list(cmd), capture_output=True, text=True, timeout=COMMAND_TIMEOUT_S, stdin=subprocess.DEVNULL)
    if check and out.returncode != 0:
        raise OSError(f"{' '.join(cmd)}: {(out.stderr or out.stdout).strip().splitlines()[-1:] or ['failed']}")
    return out


def _used_blocks() -> list[ipaddress.IPv4Network]:
    """What on this machine rules a /30 out: every local address and gateway (as /32), every route more
    specific than a /24, and the blocks of the live runs' state files."""
    out: list[ipaddress.IPv4Network] = []
    for line in run_command(["ip", "-4", "-o", "addr", "show"]).stdout.splitlines():
        words = line.split()
        if "inet" in words:
            out.append(ipaddress.IPv4Network(words[words.index("inet") + 1].split("/")[0] + "/32"))
    for line in run_command(["ip", "-4", "route", "show", "table", "all"]).stdout.splitlines():
        words = line.split()
        if "via" in words:
            out.append(ipaddress.IPv4Network(words[words.index("via") + 1] + "/32"))
        dest = words[1] if words and words[0] in ("local", "broadcast", "unicast") and len(words) > 1 else (
            words[0] if words else "")
        try:
            net = ipaddress.IPv4Network(dest, strict=False)
        except ValueError:
            continue
        if net.prefixlen > 24:
            out.append(net)
    for state in _states():
        if _alive(state):
            out += [ipaddress.IPv4Network(b) for b in state.get("blocks", [])]
    return out


def free_port(kind: int) -> int:
    """A port that was free a moment ago on every address (released before returning).

    Parameters
    ----------
    kind : int
        ``socket.SOCK_STREAM`` (TCP) or ``socket.SOCK_DGRAM`` (UDP).

    Returns
    -------
    int
        The port.
    """
    with socket.socket(socket.AF_INET, kind) as sock:
        sock.bind(("0.0.0.0", 0))
        return int(sock.getsockname()[1])


def _proc_start(pid: int) -> str | None:
    """The start time of process ``pid`` (``/proc/<pid>/stat`` field 22), None if it is gone or a zombie."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except (OSError, IndexError):
        return None
    return None if fields[0] in ("Z", "X") else fields[19]


def _alive(state: Mapping[str, Any]) -> bool:
    pid = state.get("pid")
    return isinstance(pid, int) and _proc_start(pid) is not None and _proc_start(pid) == state.get("pid_start")


def _states(state_dir: Path | None = None) -> list[dict[str, Any]]:
    d = STATE_DIR if state_dir is None else state_dir
    out = []
    for path in sorted(d.glob("*.json")) if d.is_dir() else []:
        try:
            state = json.loads(path.read_text())
        except (OSError, ValueError):
            continue
        if isinstance(state, dict):
            out.append({**state, "_path": str(path)})
    return out


def _write_state(path: Path, state: Mapping[str, Any]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True, mode=0o755)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(json.dumps({k: v for k, v in state.items() if not k.startswith("_")}, indent=1) + "\n")
    os.replace(tmp, path)


def _netns_exists(name: str) -> bool:
    return Path("/run/netns", name).exists()


def _link_exists(name: str) -> bool:
    return Path("/sys/class/net", name).exists()


def _remove(state: Mapping[str, Any], why: str) -> list[str]:
    """Remove what ``state`` lists (processes left in its namespaces first); one line per thing removed."""
    lines: list[str] = []
    run = state.get("run_id", "?")
    for ns in state.get("netns", []):
        if not (isinstance(ns, str) and ns.startswith(NETNS_PREFIX) and _netns_exists(ns)):
            continue
        pids = [int(p) for p in run_command(["ip", "netns", "pids", ns], check=False).stdout.split() if p.isdigit()]
        for sig in (signal.SIGTERM, signal.SIGKILL):
            for pid in pids:
                try:
                    os.kill(pid, sig)
                except ProcessLookupError:
                    continue
                if sig == signal.SIGTERM:
                    lines.append(f"stopped process {pid} in network namespace {ns} (run {run})")
            deadline = time.monotonic() + 3.0
            while pids and time.monotonic() < deadline and any(_proc_start(p) is not None for p in pids):
                time.sleep(0.05)
            pids = [p for p in pids if _proc_start(p) is not None]
            if not pids:
                break
        if run_command(["ip", "netns", "del", ns], check=False).returncode == 0:
            lines.append(f"removed network namespace {ns} (run {run}, {why})")
    for dev in state.get("links", []):
        if isinstance(dev, str) and dev.startswith("rrj") and _link_exists(dev):
            if run_command(["ip", "link", "del", dev], check=False).returncode == 0:
                lines.append(f"removed link {dev} (run {run}, {why})")
    return lines


def cleanup_network(state_dir: Path | None = None) -> list[str]:
    """Remove the namespaces, veth pairs and qdiscs of runs whose orchestrator is gone.

    Only what a state file of this module lists, and only names with this module's prefixes;
    a run whose orchestrator still runs is left alone.

    Parameters
    ----------
    state_dir : Path or None
        Where the state files are (default `STATE_DIR`).

    Returns
    -------
    list of str
        One line per thing removed (a namespace's qdiscs and veth end go with it).
    """
    lines: list[str] = []
    for state in _states(state_dir):
        if _alive(state):
            continue
        lines += _remove(state, f"orchestrator pid {state.get('pid')} gone")
        Path(state["_path"]).unlink(missing_ok=True)
    return lines


@dataclass
class NetJam:
    """The links of one run: created by `setup`, removed by `teardown` (also after a failure).

    Parameters
    ----------
    network : NetworkConfig
        The scenario's section.
    run_id : str
        The run's id.
    duration_s : float
        steps x delta.
    senders, receivers : mapping
        The layout's.
    """

    network: NetworkConfig
    run_id: str
    duration_s: float
    senders: Mapping[str, str]
    receivers: Mapping[str, Sequence[str]]
    links: list[Link] = field(init=False)
    state_path: Path = field(init=False)
    _state: dict[str, Any] = field(init=False)

    def __post_init__(self) -> None:
        self.links = plan_links(self.network, self.run_id, self.duration_s, self.senders, self.receivers,
                                _used_blocks())
        tag = run_tag(self.run_id)
        self.state_path = STATE_DIR / f"{tag}.json"
        for state in _states():
            if state.get("tag") == tag and _alive(state):
                raise ConfigError(f"[network]: a run with the same id (tag {tag}) is running (pid {state['pid']}); "
                                  "give another --run-id")
        for link in self.links:
            if _netns_exists(link.netns) or _link_exists(link.host_if):
                raise ConfigError(f"[network]: network namespace {link.netns} or link {link.host_if} exists and "
                                  "no dead run of this program recorded it; remove it (ip netns del, ip link del)")
        self._state = {"tag": tag, "run_id": self.run_id, "pid": os.getpid(), "pid_start": _proc_start(os.getpid()),
                       "started": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "netns": [], "links": [], "blocks": []}

    def link_of(self, role: str) -> Link | None:
        """The link of ``role`` (None: not jammed)."""
        return next((lk for lk in self.links if lk.role == role), None)

    def setup(self) -> None:
        """Create every link (recorded in the state file before each is created); `OSError` on failure."""
        for link in self.links:
            # intent first: a SIGKILL between the record and the creation leaves nothing unrecorded
            self._state["netns"].append(link.netns)
            self._state["links"].append(link.host_if)
            self._state["blocks"].append(str(ipaddress.IPv4Interface(f"{link.host_ip}/{link.prefix_len}").network))
            _write_state(self.state_path, self._state)
            for cmd in setup_commands(link):
                run_command(cmd)
            route = run_command(["ip", "-4", "route", "get", link.ns_ip]).stdout.split()
            if "dev" not in route or route[route.index("dev") + 1] != link.host_if:
                raise OSError(f"{link.ns_ip} is not routed over {link.host_if}: {' '.join(route)}")

    def teardown(self) -> list[str]:
        """Remove every link of this run (its processes in them stopped) and the state file."""
        lines = _remove(self._state, "run ended")
        self.state_path.unlink(missing_ok=True)
        return lines


class Jammer(threading.Thread):
    """The jammer: every link's bursts at their wall times, each change recorded after tc returned.

    Parameters
    ----------
    links : sequence of Link
        The run's links.
    t0_monotonic : float
        The first step's tick (``time.monotonic()``).
    t0_epoch : float
        The same instant in epoch seconds (``time.time()``).
    run : callable
        ``run(cmd)``: one ``ip``/``tc`` call; raises `OSError` on failure.
    on_change : callable or None
        ``on_change(entry)``: called with each change's record as soon as it is made (the
        external jammer writes it to its events file).
    """

    def __init__(self, links: Sequence[Link], t0_monotonic: float, t0_epoch: float,
                 run: Callable[[Sequence[str]], Any] = run_command,
                 on_change: Callable[[dict[str, Any]], None] | None = None) -> None:
        super().__init__(name="rrmpc-jammer", daemon=True)
        self.links, self.t0, self.t0_epoch, self._call = list(links), t0_monotonic, t0_epoch, run
        self._on_change = on_change
        self.events: list[dict[str, Any]] = []
        self.errors: list[str] = []
        self._on: set[int] = set()
        self._halt = threading.Event()
        self._lock = threading.Lock()

    def _change(self, i: int, event: str, window: tuple[float, float] | None, reason: str = "schedule") -> None:
        link = self.links[i]
        cmds = jam_commands(link) if event == "on" else unjam_commands(link)
        started = time.monotonic()
        error = None
        try:
            for cmd in cmds:
                self._call(cmd)
        except (OSError, subprocess.SubprocessError) as exc:
            error = str(exc)
            self.errors.append(error)
        now_epoch, now = time.time(), time.monotonic()
        if error is None:
            (self._on.add if event == "on" else self._on.discard)(i)
        entry: dict[str, Any] = {
            "event": event, "role": link.role, "netns": link.netns, "dev": link.ns_if, "mode": link.jam.mode,
            "edges": list(link.edges), "wall_time_s": round(now_epoch, 6), "t_s": round(now - self.t0, 6),
            "command_ms": round((now - started) * 1e3, 3), "ok": error is None, "reason": reason,
        }
        if window is not None:
            entry["intended_s"] = list(window)
            entry["intended_epoch_s"] = [round(self.t0_epoch + w, 6) for w in window]
        if error is not None:
            entry["error"] = error
        self.events.append(entry)
        if self._on_change is not None:
            self._on_change(entry)

    @property
    def finished(self) -> bool:
        """Whether the schedule has run out (every burst applied and ended) or was halted."""
        return not self.is_alive() and not self._on

    def run(self) -> None:
        for t, i, event, window in jam_events(self.links):
            if self._halt.wait(max(0.0, self.t0 + t - time.monotonic())):
                return
            with self._lock:
                if self._halt.is_set():
                    return
                if event == "off" and i not in self._on:
                    continue  # its "on" failed: nothing to undo
                self._change(i, event, window)

    def halt(self) -> None:
        """Stop the schedule and end every burst still on (recorded with reason "end")."""
        self._halt.set()
        if self.is_alive():
            self.join(timeout=COMMAND_TIMEOUT_S * 2)
        with self._lock:
            for i in sorted(self._on):
                self._change(i, "off", None, reason="end")
