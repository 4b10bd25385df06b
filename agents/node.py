"""The controllers' nodes: the AUV controller and one node per vehicle controller.

ROLE `controller/auv`, the remote AUV controller per step k (section 2.3.3, Algorithm 1):
  rx(auv/sc)          the measurement x(k) arrives (unless jammed)
  tick(k, "control")  with ``[detection] residual``: test x(k) against the one-step
                      prediction (agents.detector); an alarm makes it a lost measurement;
                      solve (2.18), transform to F^a(.|k), publish the whole sequence on
                      tx(auv/ca); without a measurement for k nothing is sent

ROLE `controller/veh/<i>`, vehicle i's controller per step k (Algorithm 2):
  rx(veh/i/sc)        the measurement x_i(k)
  rx(veh/j->i)        neighbour j's lengthened state sequence x_j^l(.|k_g); held until the
                      step after k_g, so agent i solves at k with what j sent at k-1 or
                      before ((3.10)-(3.11)), never with j's sequence of the same step
  tick(k, "mode")     report the flag (3.12) x_i(k) in Omega(eps_i) to the orchestrator
                      (the detection mechanism section 3.3.3 assumes: never attacked)
  tick(k, "control")  the tick carries every agent's flag's conjunction
                      (`rrmpc.orchestrator.dual_mode`): dual mode (3.13) if it holds, else
                      solve P_i; publish the input sequence (torques) on veh/i/ca and the
                      lengthened state sequence (3.9) on veh/i->j for every j that listens to i
In the realtime clock a controller acts as soon as it has caught up with its messages, on
the newest measurement only (`NewestFirst`), in dual mode if its own flag of that step is
set and so is the newest tick's conjunction of the others' (their flags of a step or two
before), and reports its flag with its control. A measurement
overtaken by a newer one while the controller was busy is skipped (``stale``), never
solved for. The solve of step k gets what is left before step k's send-by time (the
actuation tick minus ``[realtime].send_margin_s``, `rrmpc.wire.runtime.StepDeadlines`): a
measurement taken up past it is not solved (``late``), a solve that ends past it sends
nothing (``overrun``), and the actuator's buffer covers the step as it covers a packet lost
to DoS (2.25). Each control report of the realtime clock carries its
`rrmpc.wire.messages.RealtimeRecord`. The nodes are transport-free: they talk through a
`RoleRuntime` over any bus.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from rrmpc.agents.auv_controller import AuvController
from rrmpc.agents.build import control_record, vehicle_control_record, vehicle_torque_sequence
from rrmpc.agents.detector import ResidualDetector, Verdict
from rrmpc.agents.vehicle_controller import VehicleController
from rrmpc.wire.errors import ConfigError
from rrmpc.wire.keys import AUV_CA, AUV_SC, neighbour_edge, parse_neighbour_edge, vehicle_edge
from rrmpc.wire.messages import (
    AuvCommand,
    AuvMeasurement,
    NeighbourSequence,
    RealtimeRecord,
    VehicleCommand,
    VehicleMeasurement,
    payload_arrays,
    payload_shapes,
    to_wire,
)
from rrmpc.wire.runtime import Node, RoleRuntime, StepDeadlines

#: Test hook, never set in a real run: ``EVERY:SECONDS`` makes a realtime controller sleep
#: SECONDS after each solve of a step k > 0 divisible by EVERY, so a test can force budget
#: overruns without depending on the machine's speed.
SOLVE_DELAY_ENV = "RRMPC_TEST_SOLVE_DELAY"


def solve_delay_from_env() -> tuple[int, float] | None:
    """The test hook `SOLVE_DELAY_ENV` as (every, seconds), or None when it is not set.

    Returns
    -------
    tuple of (int, float) or None
        Every how many steps a solve is slowed, and by how much.

    Raises
    ------
    ConfigError
        If the variable is set but is not ``EVERY:SECONDS`` with EVERY >= 1 and 0 <= SECONDS <= 10.
    """
    text = os.environ.get(SOLVE_DELAY_ENV)
    if not text:
        return None
    every, _, seconds = text.partition(":")
    try:
        n, d = int(every), float(seconds)
    except ValueError:
        n, d = 0, -1.0
    if n < 1 or not 0.0 <= d <= 10.0:
        raise ConfigError(f"{SOLVE_DELAY_ENV}: expected EVERY:SECONDS (EVERY >= 1, 0 <= SECONDS <= 10), got {text!r:.40}")
    return n, d


@dataclass
class Budget:
    """One realtime solve: x(k), its send-by time, and what the controller knew when it took x(k) up.

    Attributes
    ----------
    k : int
        The measurement's (and the solve's) step.
    send_by : float or None
        The latest ``time.monotonic()`` the result may be sent at (None: no tick heard yet).
    newest : int
        The newest measurement step received when x(k) was taken up (k).
    previous : int
        The step of the controller's previous solve (-1: none).
    delay : tuple of (int, float) or None
        The test hook `SOLVE_DELAY_ENV`.
    """

    k: int
    send_by: float | None
    newest: int
    previous: int
    delay: tuple[int, float] | None = None
    started: float = 0.0

    def start(self) -> None:
        """The solve begins."""
        self.started = time.monotonic()

    def finish(self, produced: bool) -> RealtimeRecord:
        """The solve ended: its record, ``sent`` if in time, ``overrun`` if not (nothing may be
        sent then), ``refused`` if there was nothing to solve for (the residual test)."""
        if self.delay is not None and self.k > 0 and self.k % self.delay[0] == 0:
            time.sleep(self.delay[1])
        end = time.monotonic()
        in_time = self.send_by is None or end <= self.send_by
        outcome = "refused" if not produced else "sent" if in_time else "overrun"
        return RealtimeRecord(outcome, self.newest, self.previous, (end - self.started) * 1e3,
                              _slack_ms(self.send_by, end))


class NewestFirst:
    """The realtime discipline of one controller: solve only for the newest measurement, within its budget.

    Measurements are noted as they arrive (`arrived`); once the controller has caught up
    with every message (`RoleRuntime.when_idle`), every noted step but the newest is
    reported ``stale`` and dropped, the newest is reported ``late`` if its send-by time has
    passed, and otherwise handed to ``solve(k, budget)``.

    Parameters
    ----------
    rt : RoleRuntime
        The controller's runtime.
    deadlines : StepDeadlines
        The realtime clock's deadlines on this process's clock (observed by the node).
    solve : callable
        ``solve(k, budget)``: solve for x(k) and report, sending only by ``budget.send_by``
        (`Budget`).
    skip : callable
        ``skip(k, record)``: report x(k) not solved, with its `RealtimeRecord`.
    """

    def __init__(self, rt: RoleRuntime, deadlines: StepDeadlines,
                 solve: Callable[[int, Budget], None], skip: Callable[[int, RealtimeRecord], None]) -> None:
        self.deadlines, self.solve, self.skip = deadlines, solve, skip
        self.waiting: set[int] = set()
        self.previous = -1  # the step last solved
        self.delay = solve_delay_from_env()
        rt.when_idle(self.work)

    def arrived(self, k: int) -> None:
        """x(k) arrived and is valid."""
        self.waiting.add(k)

    def work(self) -> None:
        """Handle the newest measurement noted since the last call (the idle work)."""
        if not self.waiting:
            return
        newest = max(self.waiting)
        older, self.waiting = sorted(self.waiting - {newest}), set()
        now = time.monotonic()
        for k in older:
            self.skip(k, RealtimeRecord("stale", newest, self.previous, None, _slack_ms(self.deadlines.send_by(k), now)))
        send_by = self.deadlines.send_by(newest)
        if send_by is not None and now > send_by:
            self.skip(newest, RealtimeRecord("late", newest, self.previous, None, _slack_ms(send_by, now)))
            return
        budget = Budget(newest, send_by, newest, self.previous, self.delay)
        self.previous = newest
        self.solve(newest, budget)


def _slack_ms(send_by: float | None, t: float) -> float | None:
    return None if send_by is None else (send_by - t) * 1e3


class Measurements:
    """The sensor channel of one controller: x(k) by step, stale steps forgotten.

    Parameters
    ----------
    rt : RoleRuntime
        The controller's runtime.
    edge : str
        The sensor->controller edge.
    message : type
        The measurement's declaration (`rrmpc.wire.messages`), one array named ``x``.
    on_measurement : callable
        Called with the step k of every valid measurement received.
    """

    def __init__(self, rt: RoleRuntime, edge: str, message: type, on_measurement: Any) -> None:
        self.rt, self.edge, self.expected = rt, edge, payload_shapes(message)
        self.by_step: dict[int, np.ndarray] = {}
        self.step_now = 0
        self.on_measurement = on_measurement
        rt.subscribe(rt.keys.rx(edge), self.on_packet)

    def on_packet(self, key: str, payload: bytes) -> None:
        # x(k) may overtake the clock's tick k on its way here (Zenoh orders per publisher only),
        # so one step ahead is legitimate; the MAC makes sure only the plant stamped it.
        pkt = self.rt.receive(self.edge, payload, k_now=self.step_now, max_past_steps=0, max_future_steps=1,
                              expected=self.expected)
        if pkt is None:
            return
        self.by_step[pkt.k] = np.array(pkt.arrays["x"], dtype=float)
        self.rt.packet_report("received", edge=self.edge, k=pkt.k)
        self.on_measurement(pkt.k)

    def advance(self, k: int) -> None:
        self.step_now = max(self.step_now, k)
        for old in [s for s in self.by_step if s < self.step_now]:
            del self.by_step[old]  # a measurement older than the current step is useless

    def take(self, k: int) -> np.ndarray | None:
        return self.by_step.pop(k, None)


def screen(detector: ResidualDetector | None, k: int, x: np.ndarray | None) -> tuple[np.ndarray | None, Verdict | None]:
    """The measurement after the residual test (the lying-sensor case).

    Parameters
    ----------
    detector : ResidualDetector or None
        The controller's chi-square residual test (None: no detection).
    k : int
        The step of the measurement.
    x : numpy.ndarray or None
        The measurement (None: none arrived).

    Returns
    -------
    x : numpy.ndarray or None
        The measurement to use: None when the test raised an alarm (treated as lost), or the
        prediction after N lost steps.
    verdict : Verdict or None
        The test's verdict (None without a detector or a measurement).
    """
    if detector is None or x is None:
        return x, None
    verdict = detector.check(k, x)
    if not verdict.alarm:
        return x, verdict
    return verdict.substitute, verdict  # None (a loss), or the prediction after N lost steps


def detection_body(edge: str, verdict: Verdict | None) -> dict[str, Any]:
    """The ``detection`` field of a control phase report.

    Parameters
    ----------
    edge : str
        The sensor edge the measurement came on.
    verdict : Verdict or None
        The residual test's verdict (None: no detector).

    Returns
    -------
    dict
        ``{"detection": {...}}``, or empty without a detector.
    """
    if verdict is None:
        return {}
    g = verdict.statistic
    return {"detection": {"edge": edge, "alarm": verdict.alarm, "statistic": None if g != g else float(g)}}


class AuvControllerNode(Node):
    """The remote AUV controller over a bus (Algorithm 1).

    Parameters
    ----------
    rt : RoleRuntime
        The controller's runtime.
    controller : AuvController
        The pure core: (2.18) and the torque transform.
    sample_period_s : float
        delta (s).
    realtime : bool
        The realtime clock: solve on the newest measurement once caught up (`NewestFirst`)
        instead of on the control tick.
    detector : ResidualDetector or None
        The measurement test of ``[detection]`` (None: every valid packet is used).
    deadline_fraction : float
        ``[realtime].deadline_fraction`` (realtime only).
    send_margin_s : float
        ``[realtime].send_margin_s`` (realtime only).
    """

    def __init__(self, rt: RoleRuntime, controller: AuvController, sample_period_s: float, realtime: bool,
                 detector: ResidualDetector | None = None, deadline_fraction: float = 0.9,
                 send_margin_s: float = 0.005) -> None:
        super().__init__(rt)
        self.controller, self.dt, self.realtime = controller, sample_period_s, realtime
        self.detector = detector
        self.sensor = Measurements(rt, AUV_SC, AuvMeasurement, self.on_measurement)
        self.newest: NewestFirst | None = None
        if realtime:
            self.deadlines = StepDeadlines(sample_period_s, deadline_fraction, send_margin_s)
            self.newest = NewestFirst(rt, self.deadlines, self.control, self.skip)

    def on_measurement(self, k: int) -> None:
        if self.newest is not None:
            self.newest.arrived(k)

    def on_tick(self, k: int, phase: str) -> None:
        self.sensor.advance(k)
        if phase == "control" and not self.realtime:
            self.control(k)

    def skip(self, k: int, record: RealtimeRecord) -> None:
        """Report x(k) not solved (realtime: stale or late); nothing is sent."""
        self.sensor.take(k)
        self.rt.status("phase_done", k=k, phase="control", sent={AUV_CA: False}, control=None,
                       realtime=to_wire(record))

    def control(self, k: int, budget: Budget | None = None) -> None:
        """Solve (2.18) for x(k) and send F^a(.|k); realtime: only by ``budget.send_by``.

        Parameters
        ----------
        k : int
            The step.
        budget : Budget or None
            Realtime: the solve's budget (`NewestFirst`); None in lockstep.
        """
        rt = self.rt
        x, verdict = screen(self.detector, k, self.sensor.take(k))
        extra: dict[str, Any] = {}
        if budget is not None:
            budget.start()
        out = self.controller.step(k, x)
        if budget is not None:
            record = budget.finish(produced=out is not None)
            extra["realtime"] = to_wire(record)
            if record.outcome == "overrun":
                out = None  # computed for step k, past step k's deadline: never sent (the buffer covers k)
        sent = out is not None
        if out is not None:
            rt.send(AUV_CA, k, k * self.dt, payload_arrays(AuvCommand(np.asarray(out.torque_sequence, dtype=float))),
                    {"status": out.status})
            if self.detector is not None:
                self.detector.inputs.record(k, out.torque_sequence)
        rt.status("phase_done", k=k, phase="control", sent={AUV_CA: sent},
                  control=to_wire(control_record(out)) if out is not None else None, **detection_body(AUV_SC, verdict),
                  **extra)


class VehicleControllerNode(Node):
    """Vehicle i's controller over a bus (Algorithm 2).

    Parameters
    ----------
    rt : RoleRuntime
        The controller's runtime.
    controller : VehicleController
        The pure core: P_i, lengthened sequences (3.9), dual mode (3.13).
    agent : int
        i (1-based).
    neighbours : sequence of int
        N_i, the agents i receives from.
    listeners : sequence of int
        The agents that receive from i.
    sample_period_s : float
        T_c (s).
    realtime : bool
        The realtime clock: flag and solve on the newest measurement once caught up
        (`NewestFirst`) instead of on the mode/control ticks.
    detector : ResidualDetector or None
        The measurement test of ``[detection]`` (None: every valid packet is used).
    deadline_fraction : float
        ``[realtime].deadline_fraction`` (realtime only).
    send_margin_s : float
        ``[realtime].send_margin_s`` (realtime only).
    initial_state : sequence of float or None
        Realtime: x_i(0) of the scenario, whose step-0 solve is done before the role reports
        ready and used at step 0 when its inputs are these (`VehicleController.prime`); None:
        step 0 solves when it comes.
    """

    def __init__(self, rt: RoleRuntime, controller: VehicleController, agent: int, neighbours: list[int],
                 listeners: list[int], sample_period_s: float, realtime: bool,
                 detector: ResidualDetector | None = None, deadline_fraction: float = 0.9,
                 send_margin_s: float = 0.005, initial_state: Sequence[float] | None = None) -> None:
        super().__init__(rt)
        self.detector = detector
        self.verdicts: dict[int, Verdict | None] = {}
        self.controller, self.i, self.dt, self.realtime = controller, agent, sample_period_s, realtime
        self.listeners = list(listeners)
        self.length = controller.config.horizon_steps + controller.n_a + 1
        self.pending: list[tuple[int, int, np.ndarray]] = []  # (k_generated, j, sequence) not yet usable
        self.x_now: dict[int, np.ndarray] = {}
        self.sensor = Measurements(rt, vehicle_edge(agent, "sc"), VehicleMeasurement, self.on_measurement)
        for j in neighbours:
            rt.subscribe(rt.keys.rx(neighbour_edge(j, agent)), self.on_neighbour)
        self.newest: NewestFirst | None = None
        if realtime:
            self.deadlines = StepDeadlines(sample_period_s, deadline_fraction, send_margin_s)
            self.newest = NewestFirst(rt, self.deadlines, self.flag_and_control, self.skip)
            if initial_state is not None:
                controller.prime(np.asarray(initial_state, float))

    def on_measurement(self, k: int) -> None:
        if self.newest is not None:
            self.newest.arrived(k)

    def flag_and_control(self, k: int, budget: Budget) -> None:
        """Realtime: the flag (3.12) and the solve of step k, sent only by ``budget.send_by``.

        Dual mode (3.13) if this vehicle's flag of step k is set and the newest tick (of
        step k-1 or later) says every vehicle's newest flag is."""
        flag = self.flag(k)
        fleet = self.fleet_in_terminal
        self.control(k, budget, all_in=flag and fleet is not None and fleet[0] >= k - 1 and fleet[1], flag=flag)

    def skip(self, k: int, record: RealtimeRecord) -> None:
        """Report x_i(k) not solved (realtime: stale or late); nothing is sent, no flag reported."""
        self.sensor.take(k)
        sent = {vehicle_edge(self.i, "ca"): False, **{neighbour_edge(self.i, j): False for j in self.listeners}}
        self.rt.status("phase_done", k=k, phase="control", sent=sent, control=None, realtime=to_wire(record))

    def on_neighbour(self, key: str, payload: bytes) -> None:
        rt = self.rt
        edge = rt.keys.edge_from_rx_key(key)
        # Lockstep: j sends its sequence of step k in the control phase, after this role reported
        # the mode phase of step k (its step is k): never a future step. Realtime: j acts on its
        # measurement, which may overtake the tick k here: one step ahead is legitimate.
        pkt = rt.receive(edge, payload, k_now=self.sensor.step_now, max_past_steps=self.controller.n_a + 1,
                         max_future_steps=1 if self.realtime else 0,
                         expected=payload_shapes(NeighbourSequence, {"length": self.length}))
        if pkt is None:
            return
        j = parse_neighbour_edge(edge)[0]  # type: ignore[index]
        self.pending.append((pkt.k, j, np.array(pkt.arrays["x"], dtype=float)))
        rt.packet_report("received", edge=edge, k=pkt.k)

    def flag(self, k: int) -> bool:
        """The flag (3.12) of step k: x_i(k), screened by the detector, in Omega(eps_i)
        (no measurement: unset)."""
        x, self.verdicts[k] = screen(self.detector, k, self.sensor.take(k))
        if x is not None:
            self.x_now[k] = x
        return x is not None and self.controller.in_terminal(x)

    def control(self, k: int, budget: Budget | None = None, *, all_in: bool,
                flag: bool | None = None) -> None:
        """Solve P_i (or dual mode) for x_i(k) and send; realtime: only by ``budget.send_by``.

        Parameters
        ----------
        k : int
            The step.
        budget : Budget or None
            Realtime: the solve's budget (`NewestFirst`); None in lockstep.
        all_in : bool
            (3.12) for the fleet at step k, as this step's tick and flag say.
        flag : bool or None
            Realtime: this vehicle's flag of step k, reported with the control (lockstep
            reports it in the mode phase).
        """
        rt, i = self.rt, self.i
        for kg, j, seq in sorted(p for p in self.pending if p[0] <= k - 1):
            self.controller.receive(j, kg, seq)
        self.pending[:] = [p for p in self.pending if p[0] > k - 1]
        x = self.x_now.pop(k, None)
        sent: dict[str, bool] = {vehicle_edge(i, "ca"): False, **{neighbour_edge(i, j): False for j in self.listeners}}
        record: dict[str, Any] | None = None
        extra: dict[str, Any] = {}
        out = None
        if budget is not None:
            budget.start()
        if x is not None:
            out = self.controller.step(k, x, all_in)
        if budget is not None:
            rt_record = budget.finish(produced=out is not None)
            extra["realtime"] = to_wire(rt_record)
            if rt_record.outcome == "overrun":
                out = None  # computed for step k, past step k's deadline: never sent (buffers cover k)
        if out is not None:
            torques = VehicleCommand(vehicle_torque_sequence(out, self.controller.params))
            rt.send(vehicle_edge(i, "ca"), k, k * self.dt, payload_arrays(torques), {"mode": out.mode})
            sequence = payload_arrays(NeighbourSequence(np.asarray(out.lengthened_states, dtype=float)))
            for j in self.listeners:
                rt.send(neighbour_edge(i, j), k, k * self.dt, sequence)
            sent = {key: True for key in sent}
            record = to_wire(vehicle_control_record(out))
            if self.detector is not None:
                self.detector.inputs.record(k, torques.T)
        if flag is not None:
            extra["in_terminal"] = flag
        rt.status("phase_done", k=k, phase="control", sent=sent, control=record,
                  **detection_body(vehicle_edge(i, "sc"), self.verdicts.pop(k, None)), **extra)

    def on_tick(self, k: int, phase: str) -> None:
        self.sensor.advance(k)
        if self.realtime:
            return
        if phase == "mode":
            self.rt.status("phase_done", k=k, phase="mode", sent={}, in_terminal=self.flag(k))
        elif phase == "control":
            fleet = self.fleet_in_terminal  # the control tick of step k: every flag of step k is in
            self.control(k, all_in=fleet == (k, True))
