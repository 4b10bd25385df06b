"""The ``[network]`` section: the transport of a run and the real-link jamming of its roles' links.

A scenario with ``[network]`` runs over a real network the orchestrator builds (root, Linux):

.. code-block:: toml

    [network]
    transport = "udp"            # "tcp" (default: TLS over TCP unless [security] tls = false) | "udp"
    [[network.jam]]
    role = "controller/auv"      # this role gets a network namespace of its own, linked to the router by a veth pair
    mode = "drop"                # "drop" | "tbf" | "down"
    start_s = 2.0                # first burst, seconds after the first step's tick
    on_s = 0.5                   # each burst's length
    off_s = 1.5                  # the pause between bursts
    count = 0                    # bursts; 0: until the run ends
    # windows = [[2.0, 2.5], [4.0, 4.6]]   instead of start_s/on_s/off_s/count: explicit bursts
    # tbf only: rate = "8kbit", burst = 1600, latency = "20ms"

Modes (the jam is on the role's uplink, its namespace's side of the veth pair, except ``down``):

* ``drop``: every packet the role sends is lost during a burst (an htb qdisc whose u32 filter
  steers everything to a class with a 0-packet pfifo while the burst lasts);
* ``tbf``: the uplink is throttled to ``rate`` (a token bucket of ``burst`` bytes; packets that
  would wait longer than ``latency`` are dropped);
* ``down``: the link itself is set down (both directions; a transport may see send errors).

This module is pure: `network_config` validates the section (one-line `ConfigError`
messages), `jam_windows` turns one jam schedule into its bursts relative to the first step.
The orchestrator (`rrmpc.orchestrator.netjam`) builds the links and runs the jammer.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from rrmpc.scenario.checks import REQUIRED, Check, Spec, choice, integer, number, text, validate_table
from rrmpc.wire.errors import ConfigError

__all__ = ["TRANSPORTS", "JAM_MODES", "NETWORK_SPEC", "JAM_SPEC", "JamConfig", "NetworkConfig", "network_config",
           "jam_windows"]

#: The values of [network].transport.
TRANSPORTS = ("tcp", "udp")

#: The values of [[network.jam]].mode.
JAM_MODES = ("drop", "tbf", "down")

#: The keys only a ``tbf`` jam takes, with their defaults.
TBF_DEFAULTS: dict[str, Any] = {"rate": "8kbit", "burst": 1600, "latency": "20ms"}

_RATE = re.compile(r"[0-9]+(\.[0-9]+)?(bit|kbit|mbit|gbit|bps|kbps|mbps|gbps)")
_LATENCY = re.compile(r"[0-9]+(\.[0-9]+)?(us|ms|s)")


def _pattern(regex: re.Pattern[str], what: str) -> Check:
    """A string that `regex` matches whole (``what``: how the message names it)."""

    def check(key: str, v: Any) -> str:
        if not isinstance(v, str) or not regex.fullmatch(v):
            raise ConfigError(f"{key}: expected {what}, got {v!r:.40}")
        return v

    return check


def _windows(key: str, v: Any) -> list[list[float]]:
    """Explicit bursts: a list of ``[on, off]`` pairs (seconds), increasing, not overlapping."""
    if not isinstance(v, list) or not v:
        raise ConfigError(f"{key}: expected a non-empty list of [on_s, off_s] pairs, got {v!r:.60}")
    out: list[list[float]] = []
    for i, w in enumerate(v, start=1):
        pair = number(0.0)
        if not isinstance(w, list) or len(w) != 2:
            raise ConfigError(f"{key}[{i}]: expected [on_s, off_s], got {w!r:.40}")
        on, off = pair(f"{key}[{i}]", w[0]), pair(f"{key}[{i}]", w[1])
        if off <= on:
            raise ConfigError(f"{key}[{i}]: off_s {off} must be after on_s {on}")
        if out and on < out[-1][1]:
            raise ConfigError(f"{key}[{i}]: [{on}, {off}] overlaps or precedes [{out[-1][0]}, {out[-1][1]}]; "
                              "give the bursts in order, without overlap")
        out.append([on, off])
    return out


#: The keys of one [[network.jam]] table (the ``tbf`` keys default to None: see `TBF_DEFAULTS`).
JAM_SPEC: Spec = {
    "role": (text, REQUIRED),
    "mode": (choice(*JAM_MODES), "drop"),
    "start_s": (number(0.0), 2.0),
    "on_s": (number(0.0, open_lo=True), 0.5),
    "off_s": (number(0.0, open_lo=True), 1.5),
    "count": (integer(0, 1_000_000), 0),
    "windows": (_windows, None),
    "rate": (_pattern(_RATE, 'a tc rate such as "8kbit" or "1mbit"'), None),
    "burst": (integer(1, 1 << 30), None),
    "latency": (_pattern(_LATENCY, 'a tc time such as "20ms"'), None),
}

_PERIODIC = ("start_s", "on_s", "off_s", "count")


def _jams(key: str, v: Any) -> list[dict[str, Any]]:
    if not isinstance(v, list) or not all(isinstance(t, dict) for t in v):
        raise ConfigError(f"{key}: expected an array of tables ([[network.jam]]), got {type(v).__name__}")
    out: list[dict[str, Any]] = []
    for i, given in enumerate(v, start=1):
        name = f"{key}[{i}]"
        jam = validate_table(name, given, JAM_SPEC)
        if jam["windows"] is not None:
            both = [k for k in _PERIODIC if k in given]
            if both:
                raise ConfigError(f"{name}.windows: not with {both[0]} (explicit bursts or a periodic schedule)")
        if jam["mode"] == "tbf":
            for k, default in TBF_DEFAULTS.items():
                if jam[k] is None:
                    jam[k] = default
        else:
            extra = [k for k in TBF_DEFAULTS if k in given]
            if extra:
                raise ConfigError(f"{name}.{extra[0]}: only for mode = \"tbf\", got mode = \"{jam['mode']}\"")
        for earlier, other in enumerate(out, start=1):
            if other["role"] == jam["role"]:
                raise ConfigError(f"{name}.role: {jam['role']} is already jammed by {key}[{earlier}]; one schedule "
                                  "per role (explicit windows can hold any bursts)")
        # The resolved table holds only the keys that apply (TOML has no null; a second validation
        # of the resolved tree must accept it as it is).
        drop = _PERIODIC if jam["windows"] is not None else ()
        out.append({k: v for k, v in jam.items() if v is not None and k not in drop})
    return out


#: The keys of [network].
NETWORK_SPEC: Spec = {
    "transport": (choice(*TRANSPORTS), "tcp"),
    "jam": (_jams, []),
}


@dataclass(frozen=True)
class JamConfig:
    """One validated ``[[network.jam]]`` table: whose link is jammed, how and when.

    Attributes
    ----------
    role : str
        The role whose link to the router is jammed (it runs in a network namespace of its own).
    mode : {"drop", "tbf", "down"}
        Lose everything the role sends, throttle it, or set the link down (module docstring).
    start_s : float
        The first burst, seconds after the first step's tick (periodic schedule).
    on_s : float
        Each burst's length (s).
    off_s : float
        The pause between bursts (s).
    count : int
        Bursts; 0: until the run ends.
    windows : tuple of (float, float) or None
        Explicit bursts ``(on, off)`` in seconds after the first step's tick, instead of the
        periodic schedule.
    rate : str or None
        ``tbf``: the rate (tc syntax, e.g. "8kbit").
    burst : int or None
        ``tbf``: the bucket (bytes).
    latency : str or None
        ``tbf``: how long a packet may wait before it is dropped (tc syntax, e.g. "20ms").
    """

    role: str
    mode: str = "drop"
    start_s: float = 2.0
    on_s: float = 0.5
    off_s: float = 1.5
    count: int = 0
    windows: tuple[tuple[float, float], ...] | None = None
    rate: str | None = None
    burst: int | None = None
    latency: str | None = None

    @classmethod
    def from_section(cls, d: dict[str, Any]) -> JamConfig:
        """From a validated [[network.jam]] table."""
        windows = d.get("windows")
        return cls(**{**d, "windows": None if windows is None else tuple((float(a), float(b)) for a, b in windows)})

    def to_json(self) -> dict[str, Any]:
        """The schedule as recorded in attacks.json (only the keys that apply)."""
        out: dict[str, Any] = {"role": self.role, "mode": self.mode}
        if self.windows is not None:
            out["windows"] = [list(w) for w in self.windows]
        else:
            out.update(start_s=self.start_s, on_s=self.on_s, off_s=self.off_s, count=self.count)
        if self.mode == "tbf":
            out.update(rate=self.rate, burst=self.burst, latency=self.latency)
        return out


@dataclass(frozen=True)
class NetworkConfig:
    """The validated ``[network]`` section.

    Attributes
    ----------
    transport : {"tcp", "udp"}
        The router's and every role's transport: TCP (TLS unless ``[security] tls = false``)
        or UDP (needs ``tls = false``; the realtime data keys are best effort, so a datagram
        lost is a packet lost).
    jam : tuple of JamConfig
        The jammed links, one per role.
    """

    transport: str = "tcp"
    jam: tuple[JamConfig, ...] = ()

    @classmethod
    def from_section(cls, d: dict[str, Any]) -> NetworkConfig:
        """From the validated [network] table."""
        return cls(d["transport"], tuple(JamConfig.from_section(j) for j in d["jam"]))

    @property
    def roles(self) -> tuple[str, ...]:
        """The jammed roles, in the section's order."""
        return tuple(j.role for j in self.jam)


def network_config(section: dict[str, Any], *, clock: str, tls: bool, insecure: bool,
                   roles: Sequence[str] | None) -> NetworkConfig:
    """Check the validated ``[network]`` table against the rest of the scenario.

    Parameters
    ----------
    section : dict
        The [network] table as `NETWORK_SPEC` validated it.
    clock : str
        ``[scenario].clock``: the section needs "realtime" (a jam is timed in wall time).
    tls : bool
        ``[security].tls``: UDP needs false (TLS needs a stream).
    insecure : bool
        ``[security].insecure`` (no TLS either: UDP is fine).
    roles : sequence of str or None
        The system's role processes (None: not known in this layer, checked by the orchestrator).

    Returns
    -------
    NetworkConfig
        The typed section.

    Raises
    ------
    ConfigError
        One line naming the key and the fix.
    """
    if clock != "realtime":
        raise ConfigError(f"[network]: needs the realtime clock (a jam is timed in wall time); set [scenario] "
                          f"clock = \"realtime\", got \"{clock}\"")
    if section["transport"] == "udp" and tls and not insecure:
        raise ConfigError("network.transport: \"udp\" needs [security] tls = false (TLS needs a stream; packets keep "
                          "their MACs)")
    for i, jam in enumerate(section["jam"], start=1):
        if roles is not None and jam["role"] not in roles:
            raise ConfigError(f"network.jam[{i}].role: no role {jam['role']!r:.60} in this scenario "
                              f"(roles: {', '.join(roles)})")
    return NetworkConfig.from_section(section)


def jam_windows(jam: JamConfig, duration_s: float) -> list[tuple[float, float]]:
    """The bursts ``(on, off)`` of one jam schedule, seconds after the first step's tick.

    Parameters
    ----------
    jam : JamConfig
        The schedule.
    duration_s : float
        The run's length (steps x delta): bursts that would start at or after it are left
        out, one that would outlast it ends with it.

    Returns
    -------
    list of (float, float)
        Increasing, non-overlapping windows with ``on < off <= duration_s``.
    """
    out: list[tuple[float, float]] = []
    if jam.windows is not None:
        candidates: Sequence[tuple[float, float]] = jam.windows
    else:
        period = jam.on_s + jam.off_s
        n = jam.count if jam.count else max(0, int((duration_s - jam.start_s) // period) + 1)
        candidates = [(jam.start_s + i * period, jam.start_s + i * period + jam.on_s) for i in range(n)]
    for on, off in candidates:
        if on >= duration_s:
            break
        out.append((round(on, 9), round(min(off, duration_s), 9)))
    return out
