"""The orchestrator's side of a run, transport-free: the clock, the step book, the recording.

A `Conductor` publishes clock ticks and takes every role's status messages off the bus it
is given; the same object runs a distributed run (over `ZenohBus`, in `runner`) and an
in-process one (over `MemoryBus`, in `harness`). Only *waiting* differs: the runner pumps
Zenoh's queue until a condition holds, the harness drains the memory bus.

lockstep  per step k, the system's phases (AUV: sense, control, actuate; the fleet adds
          mode), each a barrier: a phase ends when every participant said it is done, every
          packet it sent has the attacker's decision, and every forwarded packet was
          acknowledged by its receiver. So no packet is lost except by the attack
          schedule, and the run is a pure function of scenario and seed. Receivers never
          learn about the attack: they only see that a packet stamped k did not arrive
          before the next phase (Remark 2).
realtime  ticks at wall-clock times t0 + k delta (sense) and t0 + (k + deadline_fraction)
          delta (actuate), published by a thread of their own (`rrmpc.orchestrator.realtime.Metronome`)
          that waits for no role; whatever has not arrived by then is lost, whoever lost
          it. Step k is recorded once the plant reported its actuation and either every
          report the step can have is in, or step k+2 has begun and every controller has
          reported a later step (its reports come in order), or `REPORT_GRACE_S` more
          have passed: a controller's report that comes after its step's deadline is
          still recorded; one that comes later still is counted (``late_reports``).
"""

from __future__ import annotations

import functools
import sys
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import Any

from rrmpc.orchestrator.detection_metrics import LinkLog
from rrmpc.orchestrator.dual_mode import REALTIME_FLAG_LAG_STEPS, DualModeFlags
from rrmpc.orchestrator.events import EventLog, StepLog
from rrmpc.orchestrator.progress import Progress
from rrmpc.orchestrator.realtime import SWITCH_INTERVAL_S, Metronome, RealtimeLedger
from rrmpc.orchestrator.status import check_status, report_items
from rrmpc.orchestrator.system import Layout, Sink
from rrmpc.wire.auth import KeyRing
from rrmpc.wire.bus import Bus
from rrmpc.wire.errors import PacketError, RunError
from rrmpc.wire.keys import ROLE_ATTACKER, ROLE_ORCHESTRATOR, ROLE_PLANT, Keys
from rrmpc.wire.packets import decode_control, encode_control, split_status_batch
from rrmpc.wire.runtime import PACKET_REPORT_KINDS, REPORTS

#: Realtime: how long after step k+2 has begun step k waits for a busy controller's report.
REPORT_GRACE_S = 1.0

#: ``wait(done, what, timeout_s)``: return once ``done()`` holds, or raise `RunError` naming ``what``.
Wait = Callable[[Callable[[], bool], str, float], None]

#: Drops written to ``events.jsonl`` one by one per (role, channel, code); beyond, every
#: `DROP_LOG_EVERY`-th with its running count (`Conductor._log_drop`).
DROP_LOG_FIRST = 10
DROP_LOG_EVERY = 1000


@dataclass
class StepBook:
    """What the orchestrator has heard about each (role, step, phase) and (channel, step)."""

    layout: Layout
    done: dict[tuple[str, int, str], dict[str, Any]] = field(default_factory=dict)
    decisions: dict[tuple[str, int], bool] = field(default_factory=dict)
    received: set[tuple[str, int, str]] = field(default_factory=set)
    # Deception (attacker.core): older stamps the attacker published with its decision on
    # (edge, k), and the receivers' rejections (a "drop" naming the stamp) -- a verdict too.
    released: dict[tuple[str, int], list[int]] = field(default_factory=dict)
    rejected: set[tuple[str, int, str]] = field(default_factory=set)

    actions: dict[tuple[str, int], str] = field(default_factory=dict)

    #: Open phases' resumable checks (`phase_complete`), by (step, phase); None once complete.
    _checks: dict[tuple[int, str], Iterator[tuple[str, str]] | None] = field(default_factory=dict)

    def _verdict(self, channel: str, k: int, r: str, may_reject: bool) -> bool:
        """Whether receiver ``r`` acknowledged stamp k of ``channel`` (or, if ``may_reject``, rejected it)."""
        return (channel, k, r) in self.received or (may_reject and (channel, k, r) in self.rejected)

    def _gaps(self, k: int, phase: str, roles: tuple[str, ...], resume: bool = False) -> Iterator[tuple[str, str]]:
        """What keeps step k's phase open, as (role, what it has not reported yet), lazily.

        With ``resume`` the generator yields a gap again until it is closed and only then
        goes on: every condition, once it holds, holds for the rest of the step (the book
        only grows within a step), so one generator serves every check of a phase at a cost
        of one condition per check, plus each condition once (`phase_complete`).
        """
        for role in roles:
            while (body := self.done.get((role, k, phase))) is None:
                yield role, f"no '{phase}' report"
                if not resume:
                    break
            if body is None:
                continue
            for channel, sent in body.get("sent", {}).items():
                if not sent:
                    continue
                receivers = self.layout.receivers.get(channel, ())
                while (forwarded := self.decisions.get((channel, k))) is None:
                    yield ROLE_ATTACKER, f"no decision on {channel}"
                    if not resume:
                        break
                if forwarded is None:
                    continue
                for kr in self.released.get((channel, k), ()):
                    for r in receivers:
                        while not self._verdict(channel, kr, r, True):
                            yield r, f"no verdict on {channel} step {kr}"
                            if not resume:
                                break
                if not forwarded:
                    continue
                # Genuine bytes must be received; a tampered packet may be rejected by its receivers.
                may_reject = self.actions.get((channel, k), "forward") != "forward"
                for r in receivers:
                    while not self._verdict(channel, k, r, may_reject):
                        yield r, f"no receipt of {channel}"
                        if not resume:
                            break

    def phase_complete(self, k: int, phase: str, roles: tuple[str, ...]) -> bool:
        """Every role reported the phase done, every packet it sent has the attacker's
        decision, and every delivered packet was acknowledged by its receivers (or, if the
        proxy tampered with it, rejected).

        Checked after every inbound message: the check resumes where the last one of the
        phase stopped (`_gaps` with ``resume``), so a phase of n conditions costs O(n) over
        all its checks, not O(n) per check."""
        key = (k, phase)
        if key not in self._checks:
            self._checks[key] = self._gaps(k, phase, roles, resume=True)
        check = self._checks[key]
        if check is None:
            return True
        if next(check, None) is not None:
            return False
        self._checks[key] = None
        return True

    def waiting_on(self, k: int, phase: str, roles: tuple[str, ...]) -> list[str]:
        """Who keeps step k's phase open: each role with what it has not reported yet.

        Parameters
        ----------
        k : int
            The step.
        phase : str
            The phase.
        roles : tuple of str
            The roles that act in the phase.

        Returns
        -------
        list of str
            ``"<role> (<what is missing>)"`` entries, empty once `phase_complete` holds.
        """
        missing: dict[str, list[str]] = {}
        for role, what in self._gaps(k, phase, roles):
            missing.setdefault(role, []).append(what)
        return [f"{role} ({', '.join(what)})" for role, what in missing.items()]

    def has_reported(self, role: str, k: int, phase: str) -> bool:
        """Whether ``role`` reported step k's ``phase`` done."""
        return (role, k, phase) in self.done

    def forget(self, k: int) -> None:
        """Drop step k's entries once recorded (keeps the book small on long runs)."""
        for done in [key for key in self.done if key[1] == k]:
            del self.done[done]
        for book in (self.decisions, self.released, self.actions):
            for edge_step in [key for key in book if key[1] == k]:
                del book[edge_step]
        self.received = {r for r in self.received if r[1] > k}
        self.rejected = {r for r in self.rejected if r[1] > k}
        for check in [key for key in self._checks if key[0] <= k]:
            del self._checks[check]


class Conductor:
    """Clock out, status in, recording, over any bus.

    Parameters
    ----------
    keys : Keys
        The run's keys.
    bus : Bus
        Where ticks go and status messages come from.
    layout : Layout
        The run's roles and phases.
    sink : Sink
        The system's recording.
    steps : int
        Steps to run.
    events : EventLog or None
        ``events.jsonl``, if the run writes one.
    progress : Progress or None
        The progress line, if shown.
    ring : KeyRing or None
        The orchestrator's keys: ticks are signed, statuses verified (None: unauthenticated).
    step_log : StepLog or None
        ``steps.jsonl``, if the run writes one: every recorded step's sink input, flushed
        as it is recorded, so a killed orchestrator's run can still be summarised.
    attacked : callable or None
        ``attacked(edge, k) -> bool``, the attack plan's ground truth: the realtime clock
        does not count a step the plan attacked as a missed deadline (`RealtimeLedger`).
    """

    def __init__(self, keys: Keys, bus: Bus, layout: Layout, sink: Sink, steps: int, *,
                 events: EventLog | None = None, progress: Progress | None = None,
                 ring: KeyRing | None = None, step_log: StepLog | None = None,
                 attacked: Callable[[str, int], bool] | None = None) -> None:
        self.keys, self.bus, self.layout, self.sink, self.steps = keys, bus, layout, sink, steps
        self.events, self.progress, self.ring, self.step_log = events, progress, ring, step_log
        self.book = StepBook(layout)
        self.ready: dict[str, dict[str, Any]] = {}
        self.applied: list[dict[str, Any]] = []
        self.drop_counts: dict[tuple[str, str, str], int] = {}  # (role, channel, code) -> drops
        self.next_step = 0  # steps before it are recorded
        self.late_reports = 0  # step reports and decisions that came after their step was recorded
        #: Status payloads taken off the bus and the messages they held (one, or a batch).
        self.status_payloads = 0
        self.status_messages = 0
        self.packet_reports = 0  # receipts and decisions, alone or in "reports" messages
        self.actuated_at: dict[int, float] = {}  # step -> when the plant's actuation report arrived
        self.reported: dict[str, int] = {}  # controller -> the newest step it reported its control of
        self.metronome: Metronome | None = None  # the realtime clock, once it runs
        self.ledger = RealtimeLedger(layout.senders, layout.receivers, attacked)
        self.flags = DualModeFlags(layout.flag_roles) if layout.flag_roles else None
        # The receivers' verdict per edge and step: into the sink's log if it keeps one (RecordSink does).
        sink_links = getattr(sink, "links", None)
        self.links: LinkLog = sink_links if isinstance(sink_links, LinkLog) else LinkLog(steps)
        bus.subscribe(keys.status_all(), self.on_status)

    # ------------------------------------------------------------------ inbound
    def on_status(self, key: str, payload: bytes) -> None:
        """A role's status payload: one control message or a batch of them (`split_status_batch`),
        each verified, checked and booked on its own, in order."""
        try:
            role = self.keys.role_from_status_key(key)
            if role not in self.layout.roles:
                raise PacketError(f"status from unknown role {role!r}", "unknown_role")
            messages = split_status_batch(payload)
        except (PacketError, ValueError) as exc:
            self._drop_unusable(key, exc)
            return
        self.status_payloads += 1
        self.status_messages += len(messages)
        for message in messages:
            self._on_status_message(key, role, message)

    def _on_status_message(self, key: str, role: str, payload: bytes) -> None:
        """One control message of a status payload: verified, then booked; a "reports" message
        (`report_items`) is booked report by report, each checked on its own."""
        try:
            kind, body = decode_control(payload, self.keys.run_id, ring=self.ring, sender=role)  # MAC first
            reports = report_items(body) if kind == REPORTS else [(kind, body)]
        except (PacketError, ValueError) as exc:
            self._drop_unusable(key, exc)
            return
        self.packet_reports += sum(kind in PACKET_REPORT_KINDS for kind, _ in reports)
        for kind, body in reports:
            self._book(key, role, kind, body)

    def _book(self, key: str, role: str, kind: str, body: dict[str, Any]) -> None:
        """Check one status of ``role`` against its kind and enter it in the run's books."""
        try:
            check_status(kind, body, self.sink.check)
        except (PacketError, ValueError) as exc:
            self._drop_unusable(key, exc)
            return
        if "k" in body and not body["k"] < self.steps:  # checked an int >= 0: a step beyond the run is garbage
            self.drop(key, f"status for step {body['k']} beyond the run's {self.steps} steps")
            return
        # A step report or decision of a step already recorded: counted; a decision is still
        # part of the attacker's record (attacks.json), whenever it comes.
        late = kind in ("phase_done", "decision") and body["k"] < self.next_step
        if late:
            self.late_reports += 1
            if self.events is not None:
                self.events.write("late_report", role=role, report=kind, k=body["k"], recorded=self.next_step,
                                  **({"realtime": body["realtime"]} if "realtime" in body else {}))
        if kind == "phase_done" and "realtime" in body:
            self.ledger.outcome(body["realtime"])  # whenever it comes: a late report's overrun still counts
        if kind == "phase_done" and body["phase"] == "control":
            self.reported[role] = max(body["k"], self.reported.get(role, -1))
        if kind == "phase_done" and "in_terminal" in body and self.flags is not None:
            self.flags.heard(role, body["k"], body["in_terminal"])  # a late one is older than the newest
        if kind == "ready":
            self.ready[role] = {"pid": body["pid"], "zid": body["zid"],
                                "host": body.get("host"), "container": body.get("container")}
        elif kind == "phase_done" and not late:
            self.book.done[(role, body["k"], body["phase"])] = body
            if role == ROLE_PLANT and body["phase"] == "actuate":
                at = getattr(self.bus, "received_at", 0.0)
                self.actuated_at[body["k"]] = at if isinstance(at, float) and at > 0 else time.monotonic()
        elif kind == "decision":
            edge, k, fwd = body["edge"], body["k"], body["forwarded"]
            entry = {"edge": edge, "k": k, "forwarded": fwd}
            if not late:
                self.book.decisions[(edge, k)] = fwd
            if "action" in body:
                entry["action"] = body["action"]
                if not late:
                    self.book.actions[(edge, k)] = body["action"]
            if body.get("released"):
                if not late:
                    self.book.released[(edge, k)] = list(body["released"])
                entry["released"] = list(body["released"])
            self.applied.append(entry)
        elif kind == "received":
            self.book.received.add((body["edge"], body["k"], role))
        elif kind == "drop":
            code = body.get("code") or "invalid"
            if "k" in body:  # the receiver's verdict on a packet it could read the stamp of
                self.book.rejected.add((body["edge"], body["k"], role))
            self._log_drop((role, body["edge"], code), body.get("count", 1), role=role, edge=body["edge"],
                           reason=body["reason"], code=code)
        elif kind == "error":
            raise RunError(f"role {role} failed: {body['message']}")

    def _drop_unusable(self, key: str, exc: PacketError | ValueError) -> None:
        """A status the orchestrator could not read: its code if it is a `PacketError`, else ``bad_key``."""
        if isinstance(exc, PacketError):
            self.drop(key, exc.reason, exc.code)
        else:
            self.drop(key, str(exc), "bad_key")

    def drop(self, key: str, reason: str, code: str = "invalid") -> None:
        """A control-plane message the orchestrator itself could not use: count and log it."""
        # Counted by code alone: the key is the sender's choice (a flood may use a new one each time).
        self._log_drop((ROLE_ORCHESTRATOR, "", code), 1, role=ROLE_ORCHESTRATOR, key=key, reason=reason, code=code)

    def _log_drop(self, where: tuple[str, str, str], count: int, **event: Any) -> None:
        """Count one drop; into ``events.jsonl`` the first `DROP_LOG_FIRST` of each (role, channel,
        code), then one each time the running ``count`` passes a multiple of `DROP_LOG_EVERY`:
        a flood of garbage is counted (``metrics.json``) but cannot fill the disk or starve the
        clock. ``count``: how many drops the report stands for (a role's batch)."""
        before = self.drop_counts.get(where, 0)
        n = self.drop_counts[where] = before + count
        if self.events is None:
            return
        if n <= DROP_LOG_FIRST:
            self.events.write("drop", **event)
        elif n // DROP_LOG_EVERY > before // DROP_LOG_EVERY:
            self.events.write("drop", **event, count=n)

    @property
    def dropped(self) -> int:
        """How many drops were reported or made so far."""
        return sum(self.drop_counts.values())

    def drops_by_role(self) -> dict[str, dict[str, int]]:
        """Every drop reported or made so far, by the role that dropped it and its code."""
        out: dict[str, dict[str, int]] = {}
        for (role, _channel, code), n in sorted(self.drop_counts.items()):
            out.setdefault(role, {})[code] = out.get(role, {}).get(code, 0) + n
        return out

    def drops_by_code(self) -> dict[str, int]:
        """Every drop reported or made so far, counted by its code (``forged``, ``stale``, ...)."""
        out: dict[str, int] = {}
        for (_role, _channel, code), n in self.drop_counts.items():
            out[code] = out.get(code, 0) + n
        return dict(sorted(out.items()))

    # ------------------------------------------------------------------ clock
    def all_ready(self) -> bool:
        return all(r in self.ready for r in self.layout.roles)

    def tick(self, k: int, phase: str) -> None:
        """Lockstep: step k's tick of ``phase``, on the clock every role hears."""
        self.bus.publish(self.keys.clock(), self._tick_message(k, phase))

    def _tick_message(self, k: int, phase: str) -> bytes:
        """Step k's tick of ``phase``; in a run with flag roles, with (3.12) as known now
        (`rrmpc.orchestrator.dual_mode`). Realtime: called by the clock's own thread."""
        body: dict[str, Any] = {"k": k, "phase": phase}
        if self.flags is not None:
            lag = 0 if self.metronome is None else REALTIME_FLAG_LAG_STEPS
            body["all_in_terminal"] = self.flags.all_in(k, lag)
        return encode_control("tick", body, self.keys.run_id, self.ring)

    def _send_clock(self, phase: str, payload: bytes) -> None:
        """A realtime tick: the actuation ticks on their own key, which only the plant hears
        (no controller acts on them, and each would be one more message per vehicle and step)."""
        self.bus.publish(self.keys.actuation_clock() if phase == "actuate" else self.keys.clock(), payload)

    def stop(self, reason: str) -> None:
        self.bus.publish(self.keys.clock(), encode_control("stop", {"reason": reason}, self.keys.run_id, self.ring))

    def run_lockstep(self, wait: Wait, phase_timeout_s: float) -> None:
        """Drive every step's phases as barriers; a phase open after ``phase_timeout_s`` ends
        the run with a `RunError` naming the roles it still waits on."""
        for k in range(self.steps):
            for phase, roles in self.layout.phases:
                self.tick(k, phase)
                try:
                    wait(functools.partial(self.book.phase_complete, k, phase, roles), f"step {k} phase '{phase}'",
                         phase_timeout_s)
                except RunError as exc:
                    waiting = self.book.waiting_on(k, phase, roles)
                    if not waiting:
                        raise
                    raise RunError(f"{exc}; still waiting on {'; '.join(waiting)}") from None
            self.record_step(k)

    def run_realtime(self, pump: Callable[[float], None], deadline_fraction: float, report_timeout_s: float,
                     on_start: Callable[[float], None] | None = None) -> None:
        """Wall-clock ticks from the `Metronome`; ``pump(timeout_s)`` handles what arrives meanwhile.

        Parameters
        ----------
        pump : callable
            ``pump(timeout_s)``: handle one inbound message, waiting up to ``timeout_s``.
        deadline_fraction : float
            Where in delta step k's actuation tick falls.
        report_timeout_s : float
            How long after step k+1's sense tick the plant's actuation report of step k may
            still be missing before the run ends with a `RunError`.
        on_start : callable or None
            ``on_start(t0)``: told the first step's sense tick (``time.monotonic()``) before the
            clock starts (the real-link jammer counts its bursts from it).
        """
        dt = self.sink.dt
        metronome = self.metronome = Metronome(time.monotonic() + 0.2, dt, (("sense", 0.0), ("actuate", deadline_fraction)),
                                               self.steps, self._tick_message, self._send_clock)
        if on_start is not None:
            on_start(metronome.t0)
        switch = sys.getswitchinterval()
        sys.setswitchinterval(SWITCH_INTERVAL_S)  # a due tick never waits 5 ms for the GIL
        metronome.start()
        try:
            k = 0
            while k < self.steps:
                if metronome.error is not None:
                    raise RunError(f"the realtime clock failed at step {k}: {type(metronome.error).__name__}: "
                                   f"{metronome.error}")
                now = time.monotonic()
                if self._closes(k, now):
                    self.record_step(k, overran=self.actuated_at.get(k, now) > metronome.due(k + 1, 0.0))
                    k += 1
                    continue
                if not self.book.has_reported(ROLE_PLANT, k, "actuate") and now > metronome.due(k + 1, 0.0) + report_timeout_s:
                    raise RunError(f"timed out after {report_timeout_s:.0f} s waiting for step {k} actuation "
                                   f"(the plant's report)")
                pump(min(0.01, max(0.0005, metronome.due(k + 2, 0.0) - now)))
            end = time.monotonic() + 2 * dt  # stragglers: decisions and receipts after the last step
            while (left := end - time.monotonic()) > 0:
                pump(min(left, 0.01))
        finally:
            metronome.halt()
            sys.setswitchinterval(switch)

    def _closes(self, k: int, now: float) -> bool:
        """Whether realtime step k can be recorded (see the module docstring)."""
        assert self.metronome is not None
        if not self.book.has_reported(ROLE_PLANT, k, "actuate"):
            return False
        if all(self.book.phase_complete(k, phase, roles) for phase, roles in self.layout.phases):
            return True
        after = now - self.metronome.due(k + 2, 0.0)
        if after < 0:
            return False
        return after >= REPORT_GRACE_S or all(self.reported.get(c, -1) > k for c in self.ledger.loops)

    # ------------------------------------------------------------------ recording
    def link_outcomes(self, k: int, done: dict[tuple[str, str], dict[str, Any]]) -> dict[str, str]:
        """What the receivers made of every data packet stamped k that was sent (`LinkLog`)."""
        out: dict[str, str] = {}
        for body in done.values():
            for channel, sent in body.get("sent", {}).items():
                receivers = self.layout.receivers.get(channel, ())
                if not sent or not receivers:
                    continue
                if all((channel, k, r) in self.book.received for r in receivers):
                    out[channel] = "accepted"
                elif any((channel, k, r) in self.book.rejected for r in receivers):
                    out[channel] = "rejected"
                else:
                    out[channel] = "lost"
        return out

    def record_step(self, k: int, overran: bool | None = None) -> None:
        """Record step k from what the book holds, then forget it.

        Parameters
        ----------
        k : int
            The step (the next one not yet recorded).
        overran : bool or None
            Realtime: whether the plant's actuation report came after step k+1's sense
            tick (`RealtimeLedger`); None in lockstep.
        """
        done = {(role, phase): body for (role, kk, phase), body in self.book.done.items() if kk == k}
        dropped = {ch for (ch, kk), fwd in self.book.decisions.items() if kk == k and not fwd}
        links = self.link_outcomes(k, done)
        self.links.add(k, links)
        if overran is not None:
            self.ledger.add(k, done, links, overran)
        self.next_step = k + 1
        self.actuated_at.pop(k, None)
        summary = self.sink.record(k, done, dropped)
        if self.step_log is not None:
            self.step_log.write(k, done, dropped, links)
        if self.events is not None:
            self.events.write("step", k=k, **summary)
        if self.progress is not None:
            self.progress.update(k + 1, **self.sink.progress_fields())
        self.book.forget(k)

