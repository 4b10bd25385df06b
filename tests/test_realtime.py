"""The realtime clock's runtime: ticks on absolute times, newest measurements only, budgets, the degraded rule.

Unit level (no processes, nothing timed in the assertions):

* tick jitter statistics, the degraded rule and its one line;
* the metronome's schedule: every tick at t0 + (k + offset) delta, none before its time;
* the controller's deadline estimate from tick arrivals;
* the deadline ledger: misses, overruns, what the plan excuses;
* the AUV controller node on a memory bus: of several queued measurements only the newest
  is solved, the others are reported stale; a measurement taken up past its send-by time
  is not solved; a solve that ends past it sends nothing;
* the publishers' QoS per clock; late step reports are counted, late decisions kept.

Process level (acceptance): a realtime run whose solves are slowed by the test hook
``RRMPC_TEST_SOLVE_DELAY`` proves from its own records that no stale measurement is ever
solved for and that an overrun leaves the actuator's buffer to act, with no stale sequence
applied. The assertions hold whatever the machine's load; only the counts vary.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import zenoh
from runs import RRMPC

from rrmpc.agents.build import auv_controller_from_scenario
from rrmpc.agents.node import SOLVE_DELAY_ENV, AuvControllerNode, solve_delay_from_env
from rrmpc.orchestrator.conductor import Conductor
from rrmpc.orchestrator.fuzz import build_targets
from rrmpc.orchestrator.realtime import (
    Metronome,
    RealtimeLedger,
    degraded,
    degraded_line,
    jitter_stats,
    raise_priority,
)
from rrmpc.orchestrator.runner import plan_attacked, plan_figures
from rrmpc.orchestrator.scenarios import load_scenario
from rrmpc.orchestrator.system import system_of
from rrmpc.plant.actuator_buffer import SOURCE_BUFFERED, SOURCE_EXHAUSTED, SOURCE_FRESH
from rrmpc.scenario import AttackPlan
from rrmpc.wire.bus import MemoryBus, run_qos
from rrmpc.wire.errors import ConfigError
from rrmpc.wire.keys import AUV_CA, AUV_SC, ROLE_CONTROLLER_AUV, ROLE_PLANT, Keys
from rrmpc.wire.messages import AuvMeasurement, payload_arrays
from rrmpc.wire.packets import DataPacket, decode_control, encode, encode_control
from rrmpc.wire.runtime import RoleRuntime, StepDeadlines

#: Times real-time deadlines, real links or machine-wide state: `make test` runs it by itself.
pytestmark = pytest.mark.alone

RUN = "rt-test"
X0 = np.array([-0.1, 0.1, 0.0349, 5.0, np.cos(np.pi / 18.0), 0.0])


# ----------------------------------------------------------------------------- statistics and rule
def test_jitter_stats() -> None:
    assert jitter_stats([]) == {"ticks": 0, "p50": None, "p99": None, "max": None}
    lateness = [0.1] * 98 + [3.0, 40.0]
    stats = jitter_stats(lateness)
    assert stats["ticks"] == 100 and stats["max"] == 40.0
    assert stats["p50"] == pytest.approx(0.1)
    assert stats["p99"] == pytest.approx(float(np.percentile(lateness, 99)))


def _summary(misses: int, loops: int, overruns: int, steps: int) -> dict[str, Any]:
    return {"deadline_misses": misses, "deadline_loops": loops, "deadline_miss_share": misses / loops,
            "clock_overruns": overruns, "steps": steps, "clock_overrun_share": overruns / steps,
            "budget_overruns": 2, "stale_measurements_skipped": 3, "tick_jitter_ms": jitter_stats([0.5, 1.0])}


@pytest.mark.parametrize("misses, overruns, expected", [(0, 0, False), (5, 5, False), (6, 0, True), (0, 6, True)])
def test_degraded_rule_is_a_share_above_the_threshold(misses: int, overruns: int, expected: bool) -> None:
    assert degraded(_summary(misses, 100, overruns, 100), 0.05) is expected


def test_degraded_line_is_one_line_with_the_figures() -> None:
    line = degraded_line(_summary(30, 300, 40, 300), 0.05)
    assert "\n" not in line and line.startswith("rrmpc: warning: realtime_degraded:")
    for figure in ("30 of 300 deadlines", "10.0 %", "40 of 300 steps", "13.3 %", "threshold 5 %", "p99 1.0 ms"):
        assert figure in line


# ----------------------------------------------------------------------------- the metronome
def test_metronome_ticks_on_absolute_times_and_measures_its_lateness() -> None:
    sent: list[tuple[bytes, float]] = []
    t0, dt = time.monotonic() + 0.05, 0.02
    m = Metronome(t0, dt, (("sense", 0.0), ("actuate", 0.9)), 5, lambda k, ph: f"{k}:{ph}".encode(),
                  lambda ph, p: sent.append((p, time.monotonic())))
    m.start()
    m.join(timeout=10)
    assert m.error is None and not m.is_alive()
    assert [p for p, _ in sent] == [f"{k}:{ph}".encode() for k in range(5) for ph in ("sense", "actuate")]
    dues = [m.due(k, f) for k in range(5) for f in (0.0, 0.9)]
    assert dues == [t0 + (k + f) * dt for k in range(5) for f in (0.0, 0.9)]  # one origin: no drift
    assert all(t >= due for (_, t), due in zip(sent, dues))  # never early
    assert len(m.lateness_ms) == 10 and min(m.lateness_ms) >= 0.0


def test_metronome_priority_is_what_the_process_may_have() -> None:
    import threading

    got: list[str] = []
    t = threading.Thread(target=lambda: got.append(raise_priority()))  # a thread of its own: this one keeps its class
    t.start()
    t.join()
    assert got[0] in ("SCHED_FIFO", "nice -10", "default")


@pytest.mark.parametrize(("role", "roles", "added"), [
    ("controller/veh/2", ("plant", "attacker", "controller/veh/1", "controller/veh/2"), 5),
    ("plant", ("plant", "attacker", "controller/veh/1", "controller/veh/2"), 0),
    ("attacker", ("plant", "attacker", "controller/veh/1", "controller/veh/2"), 0),
    ("controller/auv", ("plant", "attacker", "controller/auv"), 0),  # a run's only controller keeps its share
])
def test_several_controllers_yield_the_cpu_to_the_shared_roles(role: str, roles: tuple[str, ...], added: int) -> None:
    probe = ("import os, sys\nfrom rrmpc.orchestrator.role import yield_to_shared_roles\n"
             f"before = os.nice(0)\nadded = yield_to_shared_roles({role!r}, {roles!r})\n"
             "print(added, os.nice(0) - before)\n")
    res = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stderr
    assert res.stdout.split() == [str(added), str(added)]  # reported, and really applied to the process


def test_metronome_halts_before_its_next_tick() -> None:
    sent: list[bytes] = []
    m = Metronome(time.monotonic() + 30.0, 0.1, (("sense", 0.0),), 3, lambda k, ph: b"t", lambda ph, p: sent.append(p))
    m.start()
    m.halt()
    assert not m.is_alive() and sent == [] and m.lateness_ms == []


# ----------------------------------------------------------------------------- deadline estimate
def test_deadline_estimate_takes_the_earliest_arrival() -> None:
    d = StepDeadlines(0.1, 0.9, 0.005, window=4)
    assert d.send_by(3) is None
    d.observe(0, 100.002)
    d.observe(1, 100.105)  # 4 ms late in transit: ignored by the minimum
    d.observe(2, 100.201)  # the earliest: origin 100.001
    assert d.send_by(3) == pytest.approx(100.001 + 0.39 - 0.005)
    for k in range(3, 7):  # the window forgets the oldest arrivals
        d.observe(k, 100.003 + k * 0.1)
    assert d.send_by(3) == pytest.approx(100.003 + 0.39 - 0.005)


# ----------------------------------------------------------------------------- the ledger
def _auv_layout() -> Any:
    return system_of(load_scenario("auv-nominal")).layout(load_scenario("auv-nominal"))


def test_ledger_counts_misses_the_plan_does_not_excuse() -> None:
    layout = _auv_layout()
    attacked_sc = {3}
    ledger = RealtimeLedger(layout.senders, layout.receivers, lambda e, k: e == AUV_SC and k in attacked_sc)
    assert ledger.loops == {ROLE_CONTROLLER_AUV: ([AUV_SC], [AUV_CA])}
    ctrl = {(ROLE_CONTROLLER_AUV, "control"): {"realtime": {"outcome": "sent"}}}
    ledger.add(0, ctrl, {AUV_CA: "accepted"}, overran=False)  # in time
    ledger.add(1, ctrl, {AUV_CA: "rejected"}, overran=True)  # sent, arrived late: a miss, and an overrun
    ledger.add(2, {}, {}, overran=False)  # no report at all (measurement lost on the way): a miss
    ledger.add(3, {}, {}, overran=False)  # the plan jammed the measurement: no miss
    alarm = {(ROLE_CONTROLLER_AUV, "control"): {"detection": {"alarm": True}}}
    ledger.add(4, alarm, {}, overran=False)  # the residual test refused x(4): no miss
    ledger.outcome({"outcome": "overrun"})
    ledger.outcome({"outcome": "stale"})
    s = ledger.summary([1.0, 2.0])
    assert (s["deadline_misses"], s["deadline_loops"], s["clock_overruns"], s["steps"]) == (2, 3, 1, 5)
    assert s["deadline_miss_share"] == pytest.approx(2 / 3) and s["clock_overrun_share"] == pytest.approx(0.2)
    assert (s["budget_overruns"], s["stale_measurements_skipped"]) == (1, 1)
    assert ledger.missed == [(1, ROLE_CONTROLLER_AUV), (2, ROLE_CONTROLLER_AUV)]
    assert s["tick_jitter_ms"]["ticks"] == 2


def test_plan_figures_count_the_plan_whatever_arrived() -> None:
    plan = AttackPlan([{"edges": ["auv/ca"], "kind": "intervals", "intervals": [[5, 3]]}], [AUV_CA, AUV_SC], 20, 1)
    attacked = plan_attacked(plan)
    assert [k for k in range(20) if attacked(AUV_CA, k)] == [5, 6, 7] and not attacked("nope", 5)
    # No decision arrived (an overloaded run): the plan's figure does not depend on it.
    assert plan_figures(plan, 20, []) == {"plan_attacked_edge_steps": 3, "applied_dropped_packets": 0}
    applied = [{"edge": AUV_CA, "k": 5, "forwarded": False}, {"edge": AUV_CA, "k": 6, "forwarded": True}]
    assert plan_figures(plan, 6, applied) == {"plan_attacked_edge_steps": 1, "applied_dropped_packets": 1}


# ----------------------------------------------------------------------------- QoS
def test_qos_blocks_in_lockstep_and_drops_data_in_realtime() -> None:
    keys = Keys(RUN)
    lock, real = run_qos(keys, "lockstep"), run_qos(keys, "realtime")
    for policy in (lock, real):
        for key in keys.clocks():
            clock = policy.for_key(key)
            assert clock.priority == zenoh.Priority.REAL_TIME and clock.express
            assert clock.congestion_control == zenoh.CongestionControl.BLOCK
        assert policy.for_key(keys.status(ROLE_PLANT)).congestion_control == zenoh.CongestionControl.BLOCK
    for key in (keys.tx(AUV_CA), keys.rx(AUV_SC)):
        assert lock.for_key(key).congestion_control == zenoh.CongestionControl.BLOCK
        assert real.for_key(key).congestion_control == zenoh.CongestionControl.DROP
        assert lock.for_key(key).reliability == zenoh.Reliability.RELIABLE
        assert real.for_key(key).reliability == zenoh.Reliability.BEST_EFFORT
    assert real.for_key(keys.status(ROLE_PLANT)).reliability == zenoh.Reliability.RELIABLE
    assert real.for_key(keys.status(ROLE_CONTROLLER_AUV)).congestion_control == zenoh.CongestionControl.BLOCK


def test_only_the_plant_hears_the_actuation_ticks() -> None:
    # Realtime's actuation ticks have a key of their own: a controller or the proxy acts on
    # none of them, and each would be one more delivery per vehicle and step.
    targets = build_targets(("auv-nominal", "fleet-thesis"))
    assert len(targets) == 4 + 7  # the AUV: 3 roles and the conductor; the thesis fleet: 6 and the conductor
    for target in targets:
        hears = {c.key.rsplit("/", 1)[1] for c in target.channels if c.key.endswith(("/ctl/clock", "/ctl/actuate"))}
        assert hears == ({"clock", "actuate"} if target.name.endswith("/plant") else
                         set() if target.name.endswith("/conductor") else {"clock"}), target.name


def test_the_realtime_clock_sends_its_actuation_ticks_apart() -> None:
    scn = load_scenario("auv-nominal")
    system, keys, bus = system_of(scn), Keys(RUN), MemoryBus()
    conductor = Conductor(keys, bus, system.layout(scn), system.sink(scn), 10)
    heard: list[tuple[str, str]] = []
    for key in keys.clocks():
        bus.subscribe(key, lambda k, p: heard.append((str(k), decode_control(p, RUN)[1]["phase"])))
    for phase in ("sense", "actuate"):
        conductor._send_clock(phase, conductor._tick_message(0, phase))
    conductor.tick(1, "actuate")  # lockstep: every tick on the one clock
    bus.drain()
    assert heard == [(keys.clock(), "sense"), (keys.actuation_clock(), "actuate"), (keys.clock(), "actuate")]


def test_tls_over_a_udp_endpoint_is_refused_in_one_line(tmp_path: Path) -> None:
    out = tmp_path / "run"
    res = subprocess.run([*RRMPC, "run", "auv-nominal", "--clock", "realtime", "--steps", "3", "--quiet",
                          "--listen", "udp/127.0.0.1:7999", "--out", str(out)], capture_output=True, text=True, timeout=60)
    assert res.returncode == 2 and res.stderr.count("\n") == 1, res.stderr
    assert "TLS needs a stream (TCP); over UDP give --no-tls" in res.stderr
    assert not (out / "metrics.json").exists()


# ----------------------------------------------------------------------------- late reports
def test_reports_of_a_recorded_step_are_counted_and_decisions_kept() -> None:
    scn = load_scenario("auv-nominal")
    system = system_of(scn)
    bus = MemoryBus()
    keys = Keys(RUN)
    conductor = Conductor(keys, bus, system.layout(scn), system.sink(scn), 10)
    conductor.next_step = 5
    ctl = RoleRuntime(ROLE_CONTROLLER_AUV, RUN, bus)
    attacker = RoleRuntime("attacker", RUN, bus)
    ctl.status("phase_done", k=3, phase="control", sent={AUV_CA: False}, control=None,
               realtime={"outcome": "overrun", "newest_step": 3, "previous_step": 2, "solve_ms": 250.0,
                         "slack_ms": -160.0})
    attacker.status("decision", edge=AUV_CA, k=4, forwarded=False, action="drop")
    ctl.status("phase_done", k=6, phase="control", sent={AUV_CA: False}, control=None)
    bus.drain()
    assert conductor.late_reports == 2
    assert not any(kk < 5 for (_, kk, _) in conductor.book.done) and (AUV_CA, 4) not in conductor.book.decisions
    assert (ROLE_CONTROLLER_AUV, 6, "control") in conductor.book.done
    assert conductor.applied == [{"edge": AUV_CA, "k": 4, "forwarded": False, "action": "drop"}]
    assert conductor.ledger.outcomes["overrun"] == 1  # a late report's outcome still counts


# ----------------------------------------------------------------------------- the controller node
class _Deadlines:
    """A deadline a fixed time from now for every step (the tests' stand-in for the clock)."""

    def __init__(self, left_s: float) -> None:
        self.left_s = left_s

    def observe(self, k: int, at: float) -> None:
        pass

    def send_by(self, k: int) -> float:
        return time.monotonic() + self.left_s


@pytest.fixture(scope="module")
def auv_controller_factory() -> Any:
    scn = load_scenario("auv-nominal")
    return lambda: auv_controller_from_scenario(scn)


def _realtime_node(factory: Any, left_s: float) -> tuple[MemoryBus, AuvControllerNode, list[dict], list[int]]:
    bus = MemoryBus()
    keys = Keys(RUN)
    rt = RoleRuntime(ROLE_CONTROLLER_AUV, RUN, bus)
    node = AuvControllerNode(rt, factory(), 0.1, realtime=True)
    node.deadlines = node.newest.deadlines = _Deadlines(left_s)  # type: ignore[union-attr,assignment]
    reports: list[dict] = []
    sent: list[int] = []
    bus.subscribe(keys.status(ROLE_CONTROLLER_AUV),
                  lambda _k, p: reports.append(decode_control(p, RUN)[1]))
    bus.subscribe(keys.tx(AUV_CA), lambda _k, _p: sent.append(1))
    return bus, node, reports, sent


def _measure(bus: MemoryBus, k: int) -> None:
    keys = Keys(RUN)
    bus.publish(keys.clock(), encode_control("tick", {"k": k, "phase": "sense"}, RUN))
    pkt = DataPacket(run_id=RUN, sender=ROLE_PLANT, edge=AUV_SC, k=k, t_gen=0.1 * k,
                     arrays=payload_arrays(AuvMeasurement(X0)), meta={})
    bus.publish(keys.rx(AUV_SC), encode(pkt))


def _controls(reports: list[dict]) -> list[dict]:
    return [r for r in reports if r.get("phase") == "control"]


def test_only_the_newest_queued_measurement_is_solved(auv_controller_factory: Any) -> None:
    bus, node, reports, sent = _realtime_node(auv_controller_factory, left_s=60.0)
    for k in (3, 4, 5):
        _measure(bus, k)
    bus.drain()
    node.rt.run_idle()  # the controller caught up: x(3) and x(4) were overtaken by x(5)
    bus.drain()
    first = _controls(reports)
    assert [(r["k"], r["realtime"]["outcome"]) for r in first] == [(3, "stale"), (4, "stale"), (5, "sent")]
    assert all(r["realtime"]["newest_step"] == 5 for r in first)
    assert first[-1]["control"] is not None and first[-1]["sent"] == {AUV_CA: True} and len(sent) == 1
    assert all(r["control"] is None and r["sent"] == {AUV_CA: False} for r in first[:2])
    _measure(bus, 6)
    bus.drain()
    node.rt.run_idle()
    bus.drain()
    last = _controls(reports)[-1]
    assert (last["k"], last["realtime"]["outcome"], last["realtime"]["previous_step"]) == (6, "sent", 5)
    node.rt.run_idle()  # nothing new: nothing solved again
    bus.drain()
    assert len(_controls(reports)) == 4 and len(sent) == 2


def test_a_measurement_past_its_send_by_time_is_not_solved(auv_controller_factory: Any) -> None:
    bus, node, reports, sent = _realtime_node(auv_controller_factory, left_s=-1.0)
    _measure(bus, 2)
    bus.drain()
    node.rt.run_idle()
    bus.drain()
    (report,) = _controls(reports)
    assert report["realtime"]["outcome"] == "late" and report["realtime"]["solve_ms"] is None
    assert report["sent"] == {AUV_CA: False} and sent == []


def test_a_solve_past_its_send_by_time_sends_nothing(auv_controller_factory: Any,
                                                     monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(SOLVE_DELAY_ENV, "1:0.2")  # every solve sleeps 0.2 s: past a 0.05 s budget
    bus, node, reports, sent = _realtime_node(auv_controller_factory, left_s=0.05)
    _measure(bus, 2)
    bus.drain()
    node.rt.run_idle()
    bus.drain()
    (report,) = _controls(reports)
    rec = report["realtime"]
    assert rec["outcome"] == "overrun" and rec["solve_ms"] >= 200.0 and rec["slack_ms"] < 0
    assert report["sent"] == {AUV_CA: False} and report["control"] is None and sent == []


@pytest.mark.parametrize("text", ["x", "0:1", "3:-1", "3:11", "3"])
def test_solve_delay_hook_refuses_bad_values(text: str, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(SOLVE_DELAY_ENV, text)
    with pytest.raises(ConfigError, match=SOLVE_DELAY_ENV):
        solve_delay_from_env()


def test_solve_delay_hook_is_off_by_default(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv(SOLVE_DELAY_ENV, raising=False)
    assert solve_delay_from_env() is None
    monkeypatch.setenv(SOLVE_DELAY_ENV, "10:0.35")
    assert solve_delay_from_env() == (10, 0.35)


# ----------------------------------------------------------------------------- acceptance, processes
def _steps(out: Path) -> list[dict]:
    return [json.loads(line) for line in (out / "steps.jsonl").read_text().splitlines()]


@pytest.mark.process
def test_realtime_overruns_never_use_a_stale_measurement_and_leave_the_buffer_to_act(tmp_path: Path) -> None:
    out = tmp_path / "rt"
    env = {**os.environ, SOLVE_DELAY_ENV: "10:0.35"}  # solves of steps 10, 20, ... overrun by > 2 delta
    res = subprocess.run([*RRMPC, "run", "auv-nominal", "--clock", "realtime", "--steps", "60", "--out", str(out),
                          "--quiet", "--no-figures"], capture_output=True, text=True, timeout=300,
                         stdin=subprocess.DEVNULL, env=env)
    assert res.returncode == 0, res.stderr
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["complete"] is True and metrics["tick_jitter_ms"]["ticks"] == 120
    traj = dict(np.load(out / "trajectory.npz"))
    source, F_cmd, seqs = traj["source"], traj["F_commanded"], traj["torque_sequence"]

    reports: dict[int, dict] = {}
    for step in _steps(out):
        for role, phase, body in step["done"]:
            if role == ROLE_CONTROLLER_AUV and phase == "control":
                assert step["k"] not in reports
                reports[step["k"]] = body
    for event in (json.loads(line) for line in (out / "events.jsonl").read_text().splitlines()):
        if event["event"] == "late_report" and event["role"] == ROLE_CONTROLLER_AUV and "realtime" in event:
            assert event["k"] not in reports
            reports[event["k"]] = {"realtime": event["realtime"], "sent": {AUV_CA: False}}
    outcomes = {k: r["realtime"]["outcome"] for k, r in reports.items()}
    assert "overrun" in outcomes.values() and "stale" in outcomes.values()  # the hook forced both

    # A stale measurement is never used: every solve took the newest measurement there was,
    # and a newer one than every solve before it (each solve names its predecessor).
    solved = sorted(k for k, o in outcomes.items() if o in ("sent", "overrun", "refused"))
    for k in solved:
        rec = reports[k]["realtime"]
        assert rec["newest_step"] == k, (k, rec)
    assert [reports[k]["realtime"]["previous_step"] for k in solved] == [-1, *solved[:-1]]
    for k, o in outcomes.items():
        if o == "stale":
            assert reports[k]["realtime"]["newest_step"] > k and reports[k]["sent"] == {AUV_CA: False}

    # An overrun leaves the buffer to act: nothing of that step reached the actuator, which
    # applied the newest sequence that was fresh at its own step, at its age (2.25).
    for k, o in outcomes.items():
        if o != "sent":
            assert source[k] != SOURCE_FRESH, (k, o)
    overruns = [k for k, o in outcomes.items() if o == "overrun"]
    assert any(source[k] == SOURCE_BUFFERED for k in overruns)
    t_s = None
    for k in range(len(source)):
        if source[k] == SOURCE_FRESH:
            assert outcomes.get(k) == "sent", k  # a fresh row is only ever a sequence sent in time
            t_s = k
        if source[k] in (SOURCE_FRESH, SOURCE_BUFFERED):
            assert t_s is not None
            np.testing.assert_array_equal(F_cmd[k], seqs[t_s][k - t_s])  # no stale sequence applied
        elif source[k] == SOURCE_EXHAUSTED:
            assert t_s is not None
            np.testing.assert_array_equal(F_cmd[k], seqs[t_s][-1])
    # The figures agree with the records.
    counted = metrics["controller_outcomes"]
    for o in ("sent", "overrun", "stale"):
        assert counted[o] == sum(1 for v in outcomes.values() if v == o)
    assert isinstance(metrics["realtime_degraded"], bool) and metrics["deadline_misses"] >= len(overruns)

