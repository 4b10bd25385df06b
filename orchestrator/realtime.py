"""The realtime clock's own parts: the metronome, the deadline ledger and the degraded rule.

* `Metronome`: a thread that publishes the ticks of step k at t0 + (k + offset) delta, every
  instant computed from one monotonic origin t0 (a late tick never shifts the next one),
  and measures each tick's lateness: its publish time minus its scheduled time.
* `RealtimeLedger`: per recorded step, whether the plant's actuation report came after the
  next step's sense tick (a clock overrun: the loop did not close within its period) and,
  per controller, whether its loop missed its deadline (a deadline miss: nothing fresh
  reached the actuator at step k although the plan attacked neither the controller's
  measurement nor its command and its residual test raised no alarm). The controllers'
  own realtime records (`rrmpc.agents.node`: budget overruns, measurements skipped as
  stale) are summed here too.
* `degraded`: the rule that marks a run whose deadlines collapsed, and `degraded_line`,
  the one line a degraded run ends with.
"""

from __future__ import annotations

import os
import threading
import time
from collections.abc import Callable, Iterable, Sequence
from typing import Any

import numpy as np

from rrmpc.wire.keys import ROLE_PLANT
from rrmpc.wire.messages import RT_OUTCOMES

#: How long the orchestrator's threads may hold the GIL before handing it over during a
#: realtime run (CPython's default is 5 ms: a tick due while the recording thread holds the
#: GIL would wait that long).
SWITCH_INTERVAL_S = 0.0005

#: The metronome thread's SCHED_FIFO priority, where the process may raise it (Linux, root or
#: CAP_SYS_NICE): the lowest real-time priority, above every ordinary process.
FIFO_PRIORITY = 1


def jitter_stats(lateness_ms: Sequence[float]) -> dict[str, Any]:
    """Median, 99th percentile and maximum of the ticks' lateness.

    Parameters
    ----------
    lateness_ms : sequence of float
        Per tick, its publish time minus its scheduled time (ms; negative never happens
        with a sleeping clock, but is kept as measured).

    Returns
    -------
    dict
        ``{"ticks": n, "p50": ms, "p99": ms, "max": ms}``, the figures None without ticks.
    """
    a = np.asarray(lateness_ms, dtype=float)
    if a.size == 0:
        return {"ticks": 0, "p50": None, "p99": None, "max": None}
    return {"ticks": int(a.size), "p50": float(np.percentile(a, 50)), "p99": float(np.percentile(a, 99)),
            "max": float(a.max())}


def degraded(summary: dict[str, Any], threshold: float) -> bool:
    """Whether a realtime run did not keep real time.

    Parameters
    ----------
    summary : dict
        `RealtimeLedger.summary` (``deadline_miss_share``, ``clock_overrun_share``).
    threshold : float
        The ``[realtime].degraded_share``: the largest share of either that still counts as
        keeping real time.

    Returns
    -------
    bool
        True iff the share of missed deadlines or the share of clock overruns exceeds
        ``threshold``.
    """
    return bool(summary["deadline_miss_share"] > threshold or summary["clock_overrun_share"] > threshold)


def without_jammed(summary: dict[str, Any], edge_scores: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """The summary with the deadlines a real-link jam explains taken out of the verdict's counts.

    A ``[network]`` jam is not in the attack plan, so every step it jams would count as a missed
    deadline; the loops whose deadline fell in a burst (``intended``) and the misses matched to
    them (``matched``, `rrmpc.orchestrator.jam_scores`) are the jam's, not the runtime's.

    Parameters
    ----------
    summary : dict
        `RealtimeLedger.summary`.
    edge_scores : dict
        ``metrics.json``'s ``network.edges``: per scored edge, ``jammed``, ``intended``, ``matched``
        (the controller-to-actuator edges: one loop per step each).

    Returns
    -------
    dict
        A copy with ``deadline_loops`` and ``deadline_misses`` less the jammed ones, the share
        recomputed, and ``deadline_loops_jammed`` / ``deadline_misses_jammed`` saying how many.
    """
    jammed = [sc for sc in edge_scores.values() if sc.get("jammed")]
    loops = min(sum(int(sc.get("intended", 0)) for sc in jammed), int(summary["deadline_loops"]))
    misses = min(sum(int(sc.get("matched", 0)) for sc in jammed), int(summary["deadline_misses"]))
    out = dict(summary)
    out["deadline_loops"] = summary["deadline_loops"] - loops
    out["deadline_misses"] = summary["deadline_misses"] - misses
    out["deadline_miss_share"] = out["deadline_misses"] / out["deadline_loops"] if out["deadline_loops"] else 0.0
    out.update(deadline_loops_jammed=loops, deadline_misses_jammed=misses)
    return out


def degraded_line(summary: dict[str, Any], threshold: float) -> str:
    """The one stderr line of a degraded run, with its figures.

    Parameters
    ----------
    summary : dict
        `RealtimeLedger.summary` with ``tick_jitter_ms``.
    threshold : float
        The ``[realtime].degraded_share``.

    Returns
    -------
    str
        ``rrmpc: warning: realtime_degraded: ...``.
    """
    jitter = summary.get("tick_jitter_ms") or {}
    p99 = jitter.get("p99")
    return (f"rrmpc: warning: realtime_degraded: real time was not kept: {summary['deadline_misses']} of "
            f"{summary['deadline_loops']} deadlines missed ({100 * summary['deadline_miss_share']:.1f} %), "
            f"{summary['clock_overruns']} of {summary['steps']} steps overran "
            f"({100 * summary['clock_overrun_share']:.1f} %), threshold {100 * threshold:g} %; "
            f"{summary['budget_overruns']} budget overruns, {summary['stale_measurements_skipped']} stale "
            f"measurements skipped; tick jitter p99 {'n/a' if p99 is None else f'{p99:.1f} ms'}")


class Metronome(threading.Thread):
    """The realtime clock's thread: every tick at its absolute time, its lateness measured.

    Parameters
    ----------
    t0 : float
        The clock's origin (``time.monotonic()``): step k's tick of offset f is due at
        ``t0 + (k + f) * period_s``.
    period_s : float
        delta.
    phases : sequence of (str, float)
        The ticks of one step, in order, with their offsets in periods (sense 0, actuate
        the deadline fraction).
    steps : int
        Steps to tick.
    payload : callable
        ``payload(k, phase) -> bytes``: the tick's message, built before its instant.
    send : callable
        ``send(phase, payload)``: publish it.
    """

    def __init__(self, t0: float, period_s: float, phases: Sequence[tuple[str, float]], steps: int,
                 payload: Callable[[int, str], bytes], send: Callable[[str, bytes], None]) -> None:
        super().__init__(name="rrmpc-metronome", daemon=True)
        self.t0, self.period_s, self.phases, self.steps = t0, period_s, tuple(phases), steps
        self.payload, self.send = payload, send
        self.lateness_ms: list[float] = []
        self.published = 0  # ticks published so far
        self.error: BaseException | None = None
        self.scheduling = "default"  # what `raise_priority` achieved for this thread
        self._halt = threading.Event()

    def due(self, k: int, offset: float) -> float:
        """When step k's tick of ``offset`` is due (``time.monotonic()``)."""
        return self.t0 + (k + offset) * self.period_s

    def run(self) -> None:
        try:
            self.scheduling = raise_priority()
            for k in range(self.steps):
                for phase, offset in self.phases:
                    message = self.payload(k, phase)
                    due = self.due(k, offset)
                    while (left := due - time.monotonic()) > 0:
                        if self._halt.wait(left):
                            return
                    if self._halt.is_set():
                        return
                    self.send(phase, message)
                    self.lateness_ms.append((time.monotonic() - due) * 1e3)
                    self.published += 1
        except BaseException as exc:  # reported by the conductor's thread, which ends the run
            self.error = exc

    def halt(self) -> None:
        """Stop before the next tick and wait for the thread to end."""
        self._halt.set()
        if self.is_alive():
            self.join(timeout=5.0)


def raise_priority() -> str:
    """Give the calling thread precedence over ordinary processes, as far as it is allowed.

    The metronome sleeps between ticks and works about 0.1 ms per tick; on a machine whose
    cores are all busy (the run's own solvers, other programs) a woken thread of ordinary
    priority waits for the scheduler to find it a core, some milliseconds. ``SCHED_FIFO``
    (Linux, root or CAP_SYS_NICE) lets it run as soon as it wakes; otherwise a nice value
    of -10 for the thread; otherwise nothing changes.

    Returns
    -------
    str
        ``"SCHED_FIFO"``, ``"nice -10"`` or ``"default"``: recorded as ``clock_scheduling``.
    """
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(FIFO_PRIORITY))  # Linux: this thread only
        return "SCHED_FIFO"
    except (AttributeError, OSError):
        pass
    try:
        os.setpriority(os.PRIO_PROCESS, threading.get_native_id(), -10)  # Linux: this thread only
        return "nice -10"
    except (AttributeError, OSError):
        return "default"


class RealtimeLedger:
    """What the realtime clock counts per recorded step (see the module docstring).

    Parameters
    ----------
    senders : dict of str to str
        Every attackable edge's sending role (`rrmpc.orchestrator.system.Layout.senders`).
    receivers : dict of str to tuple of str
        Every channel's receiving roles (`Layout.receivers`).
    attacked : callable or None
        ``attacked(edge, k) -> bool``: the plan's ground truth (any attack kind); None: no
        plan, nothing attacked.
    """

    def __init__(self, senders: dict[str, str], receivers: dict[str, tuple[str, ...]],
                 attacked: Callable[[str, int], bool] | None = None) -> None:
        self.attacked = attacked or (lambda _edge, _k: False)
        self.loops: dict[str, tuple[list[str], list[str]]] = {}  # controller -> (sensor edges, actuator edges)
        for edge, sender in senders.items():
            if sender != ROLE_PLANT and ROLE_PLANT in receivers.get(edge, ()):
                self.loops.setdefault(sender, ([], []))[1].append(edge)
        for edge, sender in senders.items():
            if sender == ROLE_PLANT:
                for r in receivers.get(edge, ()):
                    if r in self.loops:
                        self.loops[r][0].append(edge)
        self.steps = 0
        self.clock_overruns = 0
        self.deadline_loops = 0  # (step, controller) pairs the plan left alone
        self.deadline_misses = 0
        self.missed: list[tuple[int, str]] = []
        self.outcomes: dict[str, int] = dict.fromkeys(RT_OUTCOMES, 0)
        self.unsent: dict[str, list[int]] = {}  # actuator edge -> steps its controller said it sent nothing for

    def add(self, k: int, done: dict[tuple[str, str], dict[str, Any]], links: dict[str, str], overran: bool) -> None:
        """Step k, as recorded.

        Parameters
        ----------
        k : int
            The step.
        done : dict
            Its phase reports ``{(role, phase): body}``.
        links : dict of str to str
            What the receivers made of every packet stamped k (`Conductor.link_outcomes`).
        overran : bool
            The plant's actuation report of k came after step k+1's sense tick.
        """
        self.steps += 1
        self.clock_overruns += bool(overran)
        for role, (sensors, actuators) in self.loops.items():
            body = done.get((role, "control")) or {}
            if (body.get("realtime") or {}).get("outcome") not in (None, "sent"):
                for e in actuators:  # its own budget or a newer measurement: no packet of k to lose
                    self.unsent.setdefault(e, []).append(k)
            if any(self.attacked(e, k) for e in (*sensors, *actuators)):
                continue
            if (body.get("detection") or {}).get("alarm") is True:
                continue  # the controller chose not to act on a measurement it did not trust
            self.deadline_loops += 1
            if not all(links.get(e) == "accepted" for e in actuators):
                self.deadline_misses += 1
                self.missed.append((k, role))

    def outcome(self, record: dict[str, Any]) -> None:
        """Count a controller's `rrmpc.wire.messages.RealtimeRecord` (as checked on arrival), recorded or late.

        Parameters
        ----------
        record : dict
            The ``realtime`` field of a control report.
        """
        outcome = record.get("outcome")
        if outcome in self.outcomes:
            self.outcomes[outcome] += 1

    def summary(self, lateness_ms: Iterable[float]) -> dict[str, Any]:
        """The figures of ``metrics.json``.

        Parameters
        ----------
        lateness_ms : iterable of float
            The ticks' lateness (`Metronome.lateness_ms`).

        Returns
        -------
        dict
            ``deadline_misses``, ``deadline_loops``, ``deadline_miss_share``,
            ``clock_overruns``, ``clock_overrun_share``, ``steps``, ``budget_overruns``
            (solves finished past their send-by time, plus measurements that reached the
            solver past it), ``stale_measurements_skipped``, ``controller_outcomes`` and
            ``tick_jitter_ms``.
        """
        return {
            "steps": self.steps,
            "deadline_misses": self.deadline_misses,
            "deadline_loops": self.deadline_loops,
            "deadline_miss_share": self.deadline_misses / self.deadline_loops if self.deadline_loops else 0.0,
            "clock_overruns": self.clock_overruns,
            "clock_overrun_share": self.clock_overruns / self.steps if self.steps else 0.0,
            "budget_overruns": self.outcomes["overrun"] + self.outcomes["late"],
            "stale_measurements_skipped": self.outcomes["stale"],
            "controller_outcomes": dict(self.outcomes),
            "tick_jitter_ms": jitter_stats(list(lateness_ms)),
        }

