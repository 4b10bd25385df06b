"""A role's runtime over a bus, the base of every node, and a role process's entry helpers.

A node (plant, controller, attacker) is a class whose member handlers react to messages;
it talks only through its `RoleRuntime`, which stands on a `rrmpc.wire.bus.Bus`: Zenoh in
a role process (`RoleRuntime.join`: own session and liveliness token, handlers run one at
a time on the main thread), memory in the in-process harness.

Protocol of the control plane (never attacked; docs/contracts.md sections 2-3):

* the orchestrator serves the resolved scenario on `Keys.scenario()` (a queryable);
* each role declares a liveliness token `Keys.alive(role)` and publishes status messages
  on `Keys.status(role)`: "ready" {pid, zid, host, container}, "phase_done" {k, phase, sent{edge: bool}, ...},
  "received" {edge, k}, "decision" {edge, k, forwarded}, "reports" {items} (realtime: the
  receipts or decisions held together), "drop" {edge, reason}, "error";
  one payload carries one message or a batch of them in order (`RoleRuntime.serve`,
  `RoleRuntime.packet_report`; `rrmpc.wire.packets.encode_status_batch`);
* the orchestrator publishes on `Keys.clock()`: "tick" {k, phase[, all_in_terminal]} and
  "stop" {reason}, except realtime's actuation ticks, on `Keys.actuation_clock()`, which the
  plant alone subscribes to; a fleet run's ticks carry the dual-mode condition (3.12) over every
  vehicle's flag, which each vehicle controller reports in its "phase_done" as
  ``in_terminal`` (`rrmpc.orchestrator.dual_mode`).

Security (`rrmpc.wire.auth`): a runtime given a `KeyRing` signs every packet and status it
sends and verifies every packet it receives, the MAC first, under the key of the role the
key expression or the edge allows (the orchestrator for the clock and the scenario). A
packet that fails is dropped, counted (code ``forged``), logged with its key and reported.
Freshness per data edge: a packet stamped at or before the newest one accepted on its edge
(a duplicate or a replay) is ``stale``; a first packet of a step whose deadline has passed is
``late`` (a deadline miss). A handler that raises is a counted drop (``handler_error``),
never the end of the role; only `Stop` and KeyboardInterrupt/SystemExit propagate.
"""

from __future__ import annotations

import argparse
import logging
import os
import re
import signal
import socket
import sys
import threading
import time
from collections import deque
from collections.abc import Callable
from pathlib import Path
from typing import Any, NoReturn

import zenoh

from rrmpc.wire.auth import KeyRing
from rrmpc.wire.bus import Bus, Handler, QosPolicy, ZenohBus
from rrmpc.wire.errors import ConfigError, PacketError, Stop
from rrmpc.wire.keys import ROLE_ORCHESTRATOR, Keys, validate_role, validate_run_id
from rrmpc.wire.packets import (
    MAX_STATUS_BATCH,
    MAX_STEP,
    DataPacket,
    DropCounter,
    Shape,
    decode,
    decode_control,
    encode,
    encode_control,
    encode_status_batch,
    peek_step,
)
from rrmpc.wire.session import add_zenoh_args

log = logging.getLogger("rrmpc.role")

#: Drop codes of the freshness rules: a duplicate/replay of this run, and a deadline miss.
STALE = "stale"
LATE = "late"
#: Drop code of a handler that raised.
HANDLER_ERROR = "handler_error"
#: Realtime: how long a role's packet reports may wait for its next status
#: (`RoleRuntime.packet_report`), well inside the orchestrator's grace for a step's reports
#: (a second after step k+2 began).
PACKET_REPORT_HOLD_S = 0.25
#: The status kinds about one data packet (`RoleRuntime.packet_report`): a receiver's receipt and
#: the attacker proxy's decision.
PACKET_REPORT_KINDS = ("received", "decision")
#: Realtime: the packet reports a role held together, as one status message
#: ``{"items": [[kind, body], ...]}``, each item what the lone report's kind and body would be.
REPORTS = "reports"
#: Most packet reports one "reports" message carries.
MAX_REPORTS = 256


#: A role reports its drops to the orchestrator one by one up to this many per (channel, code);
#: beyond, in batches of `DROP_REPORT_BATCH` (one "drop" status with ``count``), so a flood of
#: garbage on a key is not multiplied into as many status messages (`DropReports`).
DROP_REPORT_FIRST = 100
DROP_REPORT_BATCH = 100
#: A drop naming a step within this many steps of the receiver's own is a
#: verdict the lockstep barrier may wait on: reported at once, once per (channel, step).
VERDICT_WINDOW_STEPS = 256


class DropReports:
    """Which drops a role reports to the orchestrator at once, and which in batches.

    The role's `DropCounter` counts every drop; the orchestrator's count (``metrics.json``)
    is the sum of the reports, so it lags the role's by fewer than `DROP_REPORT_BATCH` per
    (channel, code) still unreported when the run ends. A drop that names a step k (a
    verdict on (channel, k), which the lockstep barrier may wait on) is reported at once the
    first time its (channel, k) comes, if k lies within `VERDICT_WINDOW_STEPS` of the
    receiver's own step (a step far off, which an injected packet may name, is batched).

    Parameters
    ----------
    first : int
        Drops of each (channel, code) reported one by one.
    batch : int
        Drops one batch report stands for, beyond ``first``.
    window : int
        How far (in steps) from the receiver's step a named step is still a verdict.
    """

    def __init__(self, first: int = DROP_REPORT_FIRST, batch: int = DROP_REPORT_BATCH,
                 window: int = VERDICT_WINDOW_STEPS) -> None:
        self.first, self.batch, self.window = first, batch, window
        self._lock = threading.Lock()
        self._pending: dict[tuple[str, str], int] = {}  # (channel, code) -> drops not yet reported
        self._verdicts: dict[str, set[int]] = {}  # channel -> steps whose verdict was reported

    def decide(self, channel: str, code: str, n: int, k: int | None,
               k_now: int | None = None) -> tuple[int, int | None] | None:
        """One more drop; the report to send now as (count, step or None), or None (batched).

        ``n`` is the drops of (channel, code) so far, this one included (the role's
        `DropCounter`), ``k`` the step the dropped packet names (None: unreadable), ``k_now``
        the receiver's step (None: unknown, any k is a verdict).
        """
        with self._lock:
            key = (channel, code)
            if k is not None and (k_now is None or abs(k - k_now) <= self.window):
                seen = self._verdicts.setdefault(channel, set())
                if k not in seen:
                    seen.add(k)
                    if k_now is not None and len(seen) > 4 * self.window:  # forget verdicts out of the window
                        seen.intersection_update(range(k_now - self.window, k_now + self.window + 1))
                    return 1, k
            if n <= self.first:
                return 1, None
            pending = self._pending[key] = self._pending.get(key, 0) + 1
            if pending < self.batch:
                return None
            self._pending[key] = 0
            return pending, None


class RoleRuntime:
    """One role's view of the bus: its keys, its status channel, its data sends, its drop counter.

    Parameters
    ----------
    role : str
        The role name (``plant``, ``attacker``, ``controller/auv``, ``controller/veh/<i>``, ...).
    run_id : str
        The run every key lives under.
    bus : Bus
        The transport (`ZenohBus` in a role process, `MemoryBus` in the in-process harness).
    zid : str
        The transport's id of this role, reported in its "ready" message.
    ring : KeyRing or None
        This role's keys: sign and verify everything. None: unauthenticated packets
        (``--insecure``).
    """

    def __init__(self, role: str, run_id: str, bus: Bus, zid: str = "memory", ring: KeyRing | None = None) -> None:
        self.role = validate_role(role)
        self.keys = Keys(validate_run_id(run_id))
        self.bus = bus
        self.zid = zid
        if ring is not None and (ring.role != self.role or ring.run_id != run_id):
            raise ConfigError(f"the key ring is for {ring.role} of run {ring.run_id}, not {self.role} of run {run_id}")
        self.ring = ring
        self.drops = DropCounter(logger=logging.getLogger(f"rrmpc.{role}"))
        self.reports = DropReports()
        self.finished = False  # set by the node on the clock's "stop"
        self.newest: dict[str, int] = {}  # per data edge: the newest step accepted (freshness)
        self.steps: int | None = None  # the run's length once known: a tick beyond it is dropped
        self._owned: ZenohBus | None = None
        self._idle: list[Callable[[], None]] = []
        # Status messages held while `serve` has more inbound messages to handle, then published
        # as one payload (`flush_status`); only the serving thread holds them.
        self._outbox: list[bytes] = []
        self._reports: list[list[Any]] = []  # held packet reports not yet in a message: [kind, body]
        self._serving: int | None = None  # the serving thread's id while `serve` runs
        #: Realtime: receipts and decisions wait for the role's next status, at most this
        #: long (`packet_report`); None (lockstep: the barrier waits on them) sends them at once.
        self.packet_report_hold_s: float | None = None
        self._held_since: float | None = None  # when the oldest packet report still held was
        self._held_step: int | None = None  # the earliest step a held packet report is about
        self._urgent = False  # the outbox holds a status that is not a packet report

    @classmethod
    def join(cls, role: str, run_id: str, config: zenoh.Config, connect_timeout_s: float = 30.0,
             ring: KeyRing | None = None, give_up: Callable[[], str | None] | None = None) -> RoleRuntime:
        """A role process's runtime: its own Zenoh session and liveliness token.

        Use it as a context manager (``with RoleRuntime.join(...) as rt:``): leaving the
        block closes the session, which also withdraws the token.

        Parameters
        ----------
        role, run_id : str
            As for the constructor.
        config : zenoh.Config
            The session's configuration.
        connect_timeout_s : float
            How long to retry reaching the router.
        ring : KeyRing or None
            As for the constructor.
        give_up : callable or None
            As for `ZenohBus`: a reason it returns ends the retries to reach the router.

        Returns
        -------
        RoleRuntime
            The runtime, owning its `ZenohBus`.
        """
        keys = Keys(validate_run_id(run_id))
        bus = ZenohBus(config, connect_timeout_s, give_up=give_up)
        try:
            bus.declare_token(keys.alive(validate_role(role)))
            rt = cls(role, run_id, bus, zid=bus.zid(), ring=ring)
        except BaseException:
            bus.close()
            raise
        rt._owned = bus
        return rt

    def __enter__(self) -> RoleRuntime:
        return self

    def __exit__(self, *exc: object) -> None:
        if self._owned is not None:
            self._owned.close()
            self._owned = None

    def fetch_scenario(self, timeout_s: float = 30.0) -> dict[str, Any]:
        """Ask the orchestrator for the resolved scenario (retried until it answers)."""
        bus = self._zenoh()
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            for payload in bus.query(self.keys.scenario(), timeout_s=2.0):
                try:
                    kind, body = decode_control(payload, self.keys.run_id, ring=self.ring, sender=ROLE_ORCHESTRATOR)
                except PacketError as exc:
                    hint = "" if self.ring is not None else " (an authenticated run needs --keys)"
                    raise ConfigError(f"bad scenario reply from the orchestrator: {exc}{hint}") from None
                if kind == "scenario":
                    return body
            time.sleep(0.2)
        raise ConfigError(f"no orchestrator answered on {self.keys.scenario()} within {timeout_s:.0f} s")

    def serve(self) -> None:
        """Run the role's handlers until the clock says "stop"; the idle work whenever nothing waits.

        The status messages the handlers send are held while more inbound messages wait and
        go out together, in order, as one payload (`flush_status`) once the handlers have
        caught up, before the idle work and after it: a burst of packets (the attacker proxy
        deciding one per vehicle) costs the orchestrator and the network one message, not
        one per decision, and no status waits longer than the messages queued before it.
        """
        bus = self._zenoh()
        self._serving = threading.get_ident()
        try:
            while not self.finished:
                wait = 0.2
                if self._held_since is not None:  # a packet report is held: wake when its hold runs out
                    assert self.packet_report_hold_s is not None  # only then are reports held
                    wait = min(wait, max(0.0, self._held_since + self.packet_report_hold_s - time.monotonic()))
                bus.dispatch(wait)
                if not bus.pending():
                    self.flush_status()
                    if self._idle:
                        self.run_idle()
                        self.flush_status()
        finally:
            self._serving = None
            try:
                self.flush_status(force=True)
            except Exception:  # a session already gone: the run is over for this role anyway
                log.debug("could not flush %d held status messages and %d packet reports", len(self._outbox),
                          len(self._reports), exc_info=True)

    def when_idle(self, work: Callable[[], None]) -> None:
        """Call ``work()`` each time the handlers have caught up with every message that arrived.

        A realtime controller solves there, so it sees every measurement that came while it
        was busy and solves only for the newest. An exception in ``work`` is a counted,
        logged drop (``handler_error``) on ``ctl:idle``, never the end of the role.

        Parameters
        ----------
        work : callable
            ``work()``, run on the dispatch thread between messages.
        """
        self._idle.append(work)

    def run_idle(self) -> None:
        """Run the idle work once (`serve` does; a memory-bus driver may call it after draining)."""
        for work in self._idle:
            try:
                work()
            except Stop:
                raise
            except Exception as exc:
                log.debug("idle work %r failed", work, exc_info=True)
                self.reject("ctl:idle", PacketError(f"idle work failed: {type(exc).__name__}: {str(exc)[:120]}",
                                                    HANDLER_ERROR))

    def received_at(self) -> float:
        """When the message being handled arrived (``time.monotonic()``; now if the bus does not say)."""
        at = getattr(self.bus, "received_at", 0.0)
        return at if isinstance(at, float) and at > 0.0 else time.monotonic()

    def use_qos(self, qos: QosPolicy) -> None:
        """Declare this role's publishers with ``qos`` (`rrmpc.wire.bus.run_qos`); no-op off Zenoh.

        Parameters
        ----------
        qos : QosPolicy
            The run's policy, known once the scenario (its clock) is.
        """
        if isinstance(self.bus, ZenohBus):
            self.bus.use_qos(qos)

    def _zenoh(self) -> ZenohBus:
        if not isinstance(self.bus, ZenohBus):
            raise TypeError("only a runtime over Zenoh fetches its scenario or serves a process")
        return self.bus

    def subscribe(self, key: str, handler: Handler) -> None:
        """Subscribe ``handler``; an exception in it becomes a counted, logged drop (``handler_error``)."""
        name = getattr(handler, "__qualname__", repr(handler))

        def guarded(got: str, payload: bytes) -> None:
            try:
                handler(got, payload)
            except Stop:
                raise
            except Exception as exc:
                log.debug("handler %s failed on %s", name, got, exc_info=True)
                self.reject(self.channel(got), PacketError(
                    f"handler {name} failed: {type(exc).__name__}: {str(exc)[:120]}", HANDLER_ERROR))

        self.bus.subscribe(key, guarded)

    def publish(self, key: str, payload: bytes) -> None:
        self.bus.publish(key, payload)

    def send(self, edge: str, k: int, t_gen: float, arrays: dict[str, Any], meta: dict[str, Any] | None = None) -> None:
        """Publish this role's data packet for step k on the edge's tx key (the attacker's side), signed."""
        packet = DataPacket(run_id=self.keys.run_id, sender=self.role, edge=edge, k=k, t_gen=t_gen,
                            arrays=arrays, meta=meta or {})
        self.publish(self.keys.tx(edge), encode(packet, self.ring))

    def control_message(self, kind: str, **body: Any) -> bytes:
        """A control message of this role, signed if the run is authenticated."""
        return encode_control(kind, body, self.keys.run_id, self.ring)

    def status(self, kind: str, **body: Any) -> None:
        """Send a status message to the orchestrator: at once, or, from a handler `serve`
        runs, with the others of its burst (`flush_status`)."""
        message = self.control_message(kind, **body)
        if self._serving != threading.get_ident():
            self.publish(self.keys.status(self.role), message)
            return
        self._seal_reports()  # the reports held so far go before it, as they came
        self._urgent = True
        self._hold(message)

    def packet_report(self, kind: str, **body: Any) -> None:
        """A status about one data packet: a receiver's "received" or the proxy's "decision".

        Lockstep: like every status (the phase's barrier waits on them). Realtime
        (`packet_report_hold_s` set): from a handler `serve` runs, the report of step k
        waits for the role's next other status and goes out with it, but never past the
        first clock tick of a later step nor longer than `packet_report_hold_s`. A realtime
        step is recorded once its reports are in, or once step k+2 has begun and every
        controller has reported a later step, so a report of step k must be in before
        step k+2: it is, by the tick rule, at any sampling period. A controller's receipt of
        its measurement rides on its step report, the plant's receipts on its actuation
        report, and the proxy sends its decisions a few times a step instead of one message
        each. The reports held together are one signed "reports" message (`REPORTS`), up to
        `MAX_REPORTS` of them, so each costs its sender one signature and the orchestrator one
        verification per message, not per packet.
        """
        if self.packet_report_hold_s is None or self._serving != threading.get_ident():
            self.status(kind, **body)
            return
        if self._held_since is None:
            self._held_since = time.monotonic()
        k = body.get("k")
        if isinstance(k, int):
            self._held_step = k if self._held_step is None else min(self._held_step, k)
        self._reports.append([kind, body])
        if len(self._reports) >= MAX_REPORTS:
            self._seal_reports()

    def _seal_reports(self) -> None:
        """The held packet reports into the outbox as one message: a lone one as itself, else `REPORTS`."""
        if not self._reports:
            return
        reports, self._reports = self._reports, []
        if len(reports) == 1:
            message = self.control_message(reports[0][0], **reports[0][1])
        else:
            message = self.control_message(REPORTS, items=reports)
        self._hold(message)

    def _hold(self, message: bytes) -> None:
        """Put ``message`` in the outbox; a full one goes at once."""
        self._outbox.append(message)
        if len(self._outbox) >= MAX_STATUS_BATCH:
            self._publish_outbox()

    def flush_status(self, force: bool = False) -> None:
        """Publish the held status messages, in order, as one payload (`encode_status_batch`):
        if any is not a packet report, or the oldest has waited `packet_report_hold_s`, or ``force``."""
        if not (self._outbox or self._reports):
            return
        if not (force or self._urgent or self._waited_out()):
            return
        self._seal_reports()
        if self._outbox:
            self._publish_outbox()

    def _publish_outbox(self) -> None:
        """The outbox as one status payload, now."""
        held, self._outbox = self._outbox, []
        self._urgent, self._held_since, self._held_step = False, None, None
        self.publish(self.keys.status(self.role), encode_status_batch(held))

    def _waited_out(self) -> bool:
        """Whether the oldest held packet report has waited its `packet_report_hold_s`."""
        if self._held_since is None or self.packet_report_hold_s is None:
            return False
        return time.monotonic() - self._held_since >= self.packet_report_hold_s

    def ready(self) -> None:
        """Tell the orchestrator this role is wired and waits for the clock."""
        self.status("ready", pid=os.getpid(), zid=self.zid, **host_identity())

    def channel(self, key: str) -> str:
        """The channel a key's drops are reported under: its edge for an rx key, else ``ctl:<section>``."""
        try:
            return self.keys.edge_from_rx_key(key)
        except ValueError:
            pass
        head = f"{self.keys.prefix}/ctl/"
        section = str(key)[len(head):].split("/", 1)[0] if str(key).startswith(head) else ""
        return f"ctl:{section}" if section.isidentifier() else "ctl:unknown"

    def reject(self, channel: str, exc: PacketError, k: int | None = None, k_now: int | None = None) -> None:
        """Drop a packet: count it, log it (rate-limited) and report it to the orchestrator.

        Parameters
        ----------
        channel : str
            The edge (or key) it came on.
        exc : PacketError
            Why it was dropped.
        k : int or None
            The step its header claims, if readable: the lockstep barrier's verdict on
            (edge, k) for a packet the proxy forwarded but the receiver refused.
        k_now : int or None
            The receiver's step, if known: a ``k`` far from it is not a verdict (`DropReports`).
        """
        self.drops.drop(channel, exc)
        report = self.reports.decide(channel, exc.code, self.drops.count(edge=channel, reason=exc.code), k, k_now)
        if report is None:
            return
        count, step = report
        try:
            self.status("drop", edge=channel, reason=exc.reason, code=exc.code, **({} if step is None else {"k": step}),
                        **({} if count == 1 else {"count": count}))
        except Exception:  # reporting must never turn a drop into a failure (e.g. a closing session)
            log.debug("could not report a drop on %s", channel, exc_info=True)

    def receive(self, edge: str, payload: bytes, *, k_now: int, max_past_steps: int | None = 0,
                max_future_steps: int = 0, expected: dict[str, Shape] | None = None) -> DataPacket | None:
        """Verify, decode and check the freshness of a data packet on ``edge``; None if dropped.

        Parameters
        ----------
        edge : str
            The edge of the rx key it came on.
        payload : bytes
            The packet.
        k_now : int
            The receiver's current step.
        max_past_steps : int or None
            How many steps old a first packet of its step may be (None: any); older is ``late``.
        max_future_steps : int
            How far ahead of ``k_now`` a packet may be stamped (0: never).
        expected : dict, optional
            The arrays and shapes (`rrmpc.wire.messages.payload_shapes`).

        Returns
        -------
        DataPacket or None
            The packet, or None once it was dropped, counted, logged and reported: forged
            (MAC first), malformed, from the future, ``stale`` (a step at or before the
            newest one accepted on the edge: a duplicate or a replay) or ``late`` (a first
            packet of its step past its deadline).
        """
        try:
            pkt = decode(payload, run_id=self.keys.run_id, edge=edge, k_now=k_now, max_past_steps=None,
                         max_future_steps=max_future_steps, expected=expected, ring=self.ring)
            newest = self.newest.get(edge)
            if newest is not None and pkt.k <= newest:
                raise PacketError(f"stale packet: step {pkt.k} is not newer than step {newest} (now {k_now})", STALE)
            if max_past_steps is not None and pkt.k < k_now - max_past_steps:
                self.newest[edge] = pkt.k
                raise PacketError(f"late packet: step {pkt.k} missed its deadline (now {k_now})", LATE)
        except PacketError as exc:
            self.reject(edge, exc, peek_step(payload, tagged=self.ring is not None), k_now)
            return None
        self.newest[edge] = pkt.k
        return pkt

    def control(self, key: str, payload: bytes) -> tuple[str, dict[str, Any]] | None:
        """Decode a control-plane message; a bad one is dropped and counted, never raised.

        With a key ring the message must be signed by the role its key names: the
        orchestrator on the clock, ``<role>`` on ``status/<role>``. The clock's own kinds
        are checked beyond the envelope: a "tick" needs an int ``k >= 0``, a known
        ``phase`` and at most a bool ``all_in_terminal``, a "stop" an optional string
        ``reason``.
        """
        try:
            sender = self._sender_of(key) if self.ring is not None else None
            kind, body = decode_control(payload, self.keys.run_id, ring=self.ring, sender=sender)
            _check_clock_body(kind, body)
            if kind == "tick" and self.steps is not None and body["k"] >= self.steps:
                raise PacketError(f"tick for step {body['k']} beyond the run's {self.steps} steps", "bad_body")
            if kind == "tick" and self._held_step is not None and body["k"] > self._held_step:
                self.flush_status(force=True)  # a later step has begun: its packet reports go now
        except PacketError as exc:
            self.drops.drop(key, exc)
            # Every role hears the clock: reporting each drop would multiply a flood onto the
            # orchestrator. Report the first 10 of each kind, then every 1000th (the log counts all).
            n = self.drops.count(edge=key, reason=exc.code)
            if n <= 10 or n % 1000 == 0:
                try:
                    self.status("drop", edge=self.channel(key), reason=exc.reason, code=exc.code)
                except Exception:
                    log.debug("could not report a drop on %s", key, exc_info=True)
            return None
        return kind, body

    def _sender_of(self, key: str) -> str:
        """The role allowed to publish on a control key."""
        text = str(key)
        if text in (*self.keys.clocks(), self.keys.scenario()):
            return ROLE_ORCHESTRATOR
        try:
            return self.keys.role_from_status_key(text)
        except ValueError:
            raise PacketError(f"forged packet: nobody may send on {text[:80]}", "forged") from None


#: A container id (64 hex digits) in a cgroup path: ``/docker/<id>``, ``docker-<id>.scope``, ``libpod-<id>``, ...
_CGROUP_CONTAINER_RE = re.compile(r"(?:docker|libpod|crio|cri-containerd)[/-]([0-9a-f]{64})(?:\.scope)?(?:/|$)")
#: The files a container engine bind-mounts from the container's own directory, ``.../containers/<id>/hostname``.
_ENGINE_MOUNTS = ("/etc/hostname", "/etc/hosts", "/etc/resolv.conf")
_MOUNT_CONTAINER_RE = re.compile(r"/containers/([0-9a-f]{64})/")


def container_id(cgroup: str | os.PathLike[str] = "/proc/self/cgroup",
                 mountinfo: str | os.PathLike[str] = "/proc/self/mountinfo") -> str | None:
    """The id of the container this process runs in, or None outside a container.

    The cgroup path names it under cgroup v1 (``.../docker/<id>``); under cgroup v2 with a
    private cgroup namespace it reads ``0::/``, so the engine's bind mounts of
    ``/etc/hostname``, ``/etc/hosts`` and ``/etc/resolv.conf`` from
    ``.../containers/<id>/`` are looked at next. Only those mount points count: the host's
    own mount table also lists containers' directories (their ``shm``), which says nothing
    about this process.

    Parameters
    ----------
    cgroup, mountinfo : path-like
        The files to read (the defaults are this process's; tests pass others).

    Returns
    -------
    str or None
        64 lowercase hex digits, or None if neither file names a container (or cannot be read).
    """
    try:
        for line in Path(cgroup).read_text().splitlines():
            m = _CGROUP_CONTAINER_RE.search(line.split(":", 2)[-1])
            if m:
                return m.group(1)
    except OSError:
        pass
    try:
        for line in Path(mountinfo).read_text().splitlines():
            fields = line.split()
            if len(fields) > 4 and fields[4] in _ENGINE_MOUNTS:
                m = _MOUNT_CONTAINER_RE.search(fields[3] + "/")
                if m:
                    return m.group(1)
    except OSError:
        pass
    return None


def host_identity() -> dict[str, str | None]:
    """Where this process runs: ``{"host": socket.gethostname(), "container": container_id()}``.

    Every role reports it with its "ready" status; the orchestrator writes it into the
    run's ``manifest.json`` (a compose run: one service name and container id per role).

    Returns
    -------
    dict
        ``host`` (the host name; in a compose service, the service's ``hostname:``) and
        ``container`` (the container id, or None outside a container).
    """
    return {"host": socket.gethostname(), "container": container_id()}


class StepDeadlines:
    """Where the realtime clock's deadlines fall on this process's clock, learned from its sense ticks.

    The orchestrator publishes step k's sense tick at t0 + k delta and its actuation tick at
    t0 + (k + f) delta on its own clock; a controller hears the sense ticks only (the
    actuation ticks are the plant's, `Keys.actuation_clock`). A tick reaches this process
    some latency later, so ``arrival - k delta`` is t0 plus that latency on this process's
    clock; the smallest value over the last ``window`` ticks estimates t0 plus the least
    latency, and a tick delayed in transit or in the dispatch queue does not move it. The
    estimate needs no shared clock between machines.

    Parameters
    ----------
    period_s : float
        delta.
    deadline_fraction : float
        f: step k's actuation tick is at (k + f) delta.
    margin_s : float
        The transport's share: a sequence for step k must be sent by the actuation tick
        minus this (``[realtime].send_margin_s``).
    window : int
        How many of the newest ticks the estimate is taken over (clocks of two machines
        drift apart by a few parts per million).
    """

    def __init__(self, period_s: float, deadline_fraction: float, margin_s: float, window: int = 64) -> None:
        self.period_s, self.fraction, self.margin_s = period_s, deadline_fraction, margin_s
        self._origins: deque[float] = deque(maxlen=window)

    def observe(self, k: int, at: float) -> None:
        """Step k's sense tick arrived at ``at`` (``time.monotonic()``)."""
        self._origins.append(at - k * self.period_s)

    def send_by(self, k: int) -> float | None:
        """The latest ``time.monotonic()`` a sequence for step k may be sent at; None before any tick."""
        if not self._origins:
            return None
        return min(self._origins) + (k + self.fraction) * self.period_s - self.margin_s


class Node:
    """Base of every role's node: listens to the clock, ends on "stop", hands ticks to `on_tick`.

    A tick's dual-mode condition (3.12), if it carries one, is kept as `fleet_in_terminal`
    before `on_tick` sees the tick.

    Parameters
    ----------
    rt : RoleRuntime
        The role's runtime; the node subscribes its handlers there.
    """

    #: The realtime clock's deadlines on this process's clock, if the node keeps them
    #: (a realtime controller); every sense tick is observed before `on_tick`.
    deadlines: StepDeadlines | None = None

    def __init__(self, rt: RoleRuntime) -> None:
        self.rt = rt
        #: (k, all_in_terminal) of the newest tick that carried the condition (3.12), if any.
        self.fleet_in_terminal: tuple[int, bool] | None = None
        rt.subscribe(rt.keys.clock(), self.on_clock)

    def on_clock(self, key: str, payload: bytes) -> None:
        msg = self.rt.control(key, payload)
        if msg is None:
            return
        kind, body = msg
        if kind == "stop":
            self.rt.finished = True
        elif kind == "tick":
            if self.deadlines is not None and body["phase"] == "sense":
                self.deadlines.observe(int(body["k"]), self.rt.received_at())
            if "all_in_terminal" in body and (self.fleet_in_terminal is None or body["k"] >= self.fleet_in_terminal[0]):
                self.fleet_in_terminal = (int(body["k"]), bool(body["all_in_terminal"]))
            self.on_tick(int(body["k"]), str(body["phase"]))

    def on_tick(self, k: int, phase: str) -> None:
        """Step k's phase began (lockstep) or its wall-clock instant came (realtime)."""


#: Phases a "tick" may announce: every phase orchestrator.runner drives (AUV: sense, control,
#: actuate; the fleet adds "mode"). A tick naming any other phase is dropped as malformed.
TICK_PHASES = ("sense", "mode", "control", "actuate")
#: What a "tick" may carry: its step, its phase, and in a fleet run the dual-mode condition (3.12).
TICK_FIELDS = frozenset({"k", "phase", "all_in_terminal"})


def _check_clock_body(kind: str, body: dict[str, Any]) -> None:
    """Raise ``PacketError`` if a "tick" or "stop" body is malformed (other kinds pass)."""
    if kind == "tick":
        k, phase = body.get("k"), body.get("phase")
        if not isinstance(k, int) or isinstance(k, bool) or not 0 <= k <= MAX_STEP:
            raise PacketError(f"tick with a bad step k {k!r:.40}", "bad_body")
        if phase not in TICK_PHASES:
            raise PacketError(f"tick with an unknown phase {phase!r:.40}", "bad_body")
        if set(body) - TICK_FIELDS:
            raise PacketError(f"tick with unknown fields {sorted(set(body) - TICK_FIELDS)!r:.60}", "bad_body")
        if not isinstance(body.get("all_in_terminal", False), bool):
            raise PacketError(f"tick with a bad all_in_terminal {body['all_in_terminal']!r:.40}", "bad_body")
    elif kind == "stop":
        if set(body) - {"reason"} or not isinstance(body.get("reason", ""), str):
            raise PacketError("malformed stop message", "bad_body")


def role_arg_parser(prog: str, description: str, run_id_required: bool = True) -> argparse.ArgumentParser:
    """The command line every role process shares: ``--run-id``, ``--log-level`` and Zenoh's options.

    Parameters
    ----------
    prog : str
        The program name shown in messages.
    description : str
        One line for ``--help``.
    run_id_required : bool
        Whether ``--run-id`` must be given (False: the role learns it otherwise and checks
        for itself that it has one).

    Returns
    -------
    argparse.ArgumentParser
        The parser, for the role to add its own options to.
    """
    parser = argparse.ArgumentParser(prog=prog, description=description)
    parser.add_argument("--run-id", required=run_id_required, help="run id (the orchestrator prints it)")
    parser.add_argument("--log-level", default="INFO", choices=["DEBUG", "INFO", "WARNING", "ERROR"])
    add_zenoh_args(parser)
    return parser


def run_role(main: Callable[[argparse.Namespace], None], parser: argparse.ArgumentParser) -> NoReturn:
    """Run a role's main with clean signals and one-line errors, then exit.

    SIGINT/SIGTERM end the loop (via `Stop`); configuration problems exit 2 with one line;
    anything unexpected exits 1 with one line (the traceback goes to the log at DEBUG).

    Parameters
    ----------
    main : callable
        ``main(args)``: the role's body.
    parser : argparse.ArgumentParser
        Parses the process's command line into ``args``.
    """
    args = parser.parse_args()
    logging.basicConfig(level=args.log_level, format=f"%(asctime)s {parser.prog} %(levelname)s %(message)s")

    def on_signal(signum: int, _frame: Any) -> None:
        raise Stop(signal.Signals(signum).name)

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    try:
        main(args)
    except Stop:
        sys.exit(0)
    except (ConfigError, ValueError) as exc:
        print(f"{parser.prog}: error: {exc}", file=sys.stderr)
        sys.exit(2)
    except Exception as exc:  # pragma: no cover - last resort, keep it to one line
        log.debug("unexpected failure", exc_info=True)
        print(f"{parser.prog}: error: {type(exc).__name__}: {exc}", file=sys.stderr)
        sys.exit(1)
    sys.exit(0)

