"""Zenoh adapter of a controller role: `python -m rrmpc.agents.node --run-id RUN --role ROLE`.

ROLE `controller/auv`, the remote AUV controller per step k (section 2.3.3, Algorithm 1):
  rx(auv/sc)          the measurement x(k) arrives (unless jammed)
  tick(k, "control")  solve (2.18), transform to F^a(.|k), publish the whole sequence on
                      tx(auv/ca); without a measurement for k nothing is sent

ROLE `controller/veh/<i>`, vehicle i's controller per step k (Algorithm 2):
  rx(veh/i/sc)        the measurement x_i(k)
  rx(veh/j->i)        neighbour j's lengthened state sequence x_j^l(.|k_g); held until the
                      step after k_g, so agent i solves at k with what j sent at k-1 or
                      before ((3.10)-(3.11)), never with j's sequence of the same step
  tick(k, "mode")     publish the flag (3.12) x_i(k) in Omega(eps_i) on ctl/mode/<role>
                      (the detection mechanism section 3.3.3 assumes: never attacked)
  tick(k, "control")  dual mode (3.13) if every agent's flag is set, else solve P_i;
                      publish the input sequence (torques) on veh/i/ca and the lengthened
                      state sequence (3.9) on veh/i->j for every j that listens to i
In the realtime clock a controller acts as soon as its measurement arrives, with the
newest flags it has.
"""

from __future__ import annotations

import argparse
import logging
import re
from typing import Any

import numpy as np

from rrmpc.agents.build import (
    auv_controller_from_scenario,
    control_record,
    vehicle_control_record,
    vehicle_controller_from_scenario,
    vehicle_torque_sequence,
)
from rrmpc.agents.theory import log_startup_warnings
from rrmpc.orchestrator.layout import MODE_PREFIX
from rrmpc.scenario import Scenario, scenario_from_text
from rrmpc.wire.keys import (
    AUV_CA,
    AUV_SC,
    ROLE_CONTROLLER_AUV,
    neighbour_edge,
    parse_neighbour_edge,
    vehicle_controller_role,
    vehicle_edge,
)
from rrmpc.wire.errors import PacketError
from rrmpc.wire.packets import decode, encode_control
from rrmpc.wire.runtime import Inbound, RoleRuntime, pid, role_arg_parser, run_role
from rrmpc.wire.session import zenoh_config_from_args

_VEHICLE_ROLE = re.compile(r"controller/veh/([1-9][0-9]*)")


class Measurements:
    """The sensor channel of one controller: x(k) by step, stale steps forgotten."""

    def __init__(self, rt: RoleRuntime, edge: str, shape: tuple[int, ...]) -> None:
        self.rt, self.edge, self.expected = rt, edge, {"x": shape}
        self.by_step: dict[int, np.ndarray] = {}
        self.step_now = 0
        rt.subscribe(rt.keys.rx(edge), "sc")

    def on_packet(self, item: Inbound) -> int | None:
        try:
            pkt = decode(item.payload, run_id=self.rt.keys.run_id, edge=self.edge, k_now=self.step_now,
                         max_past_steps=0, max_future_steps=1, expected=self.expected)
        except PacketError as exc:
            self.rt.drops.drop(self.edge, exc)
            self.rt.status("drop", edge=self.edge, reason=exc.reason)
            return None
        self.by_step[pkt.k] = np.array(pkt.arrays["x"], dtype=float)
        self.rt.status("received", edge=self.edge, k=pkt.k)
        return pkt.k

    def advance(self, k: int) -> None:
        self.step_now = max(self.step_now, k)
        for old in [s for s in self.by_step if s < self.step_now]:
            del self.by_step[old]  # a measurement older than the current step is useless

    def take(self, k: int) -> np.ndarray | None:
        return self.by_step.pop(k, None)


def run_auv(rt: RoleRuntime, scn: Scenario, role: str) -> None:
    controller = auv_controller_from_scenario(scn.data)
    dt = scn.auv["sample_period_s"]
    realtime = scn.clock == "realtime"
    sensor = Measurements(rt, AUV_SC, (6,))
    rt.status("ready", pid=pid(), zid=str(rt.session.zid()))

    def control(k: int) -> None:
        out = controller.step(k, sensor.take(k))
        sent = out is not None
        if sent:
            rt.send(AUV_CA, k, k * dt, {"F": np.asarray(out.torque_sequence, dtype=float)}, {"status": out.status})
        rt.status("phase_done", k=k, phase="control", sent={AUV_CA: sent},
                  control=control_record(out) if sent else None)

    while True:
        item = rt.next()
        if item is None:
            continue
        if item.tag == "sc":
            k = sensor.on_packet(item)
            if k is not None and realtime:
                control(k)
            continue
        msg = rt.control(item)
        if msg is None:
            continue
        kind, body = msg
        if kind == "stop":
            return
        if kind == "tick":
            sensor.advance(int(body["k"]))
            if body["phase"] == "control" and not realtime:
                control(int(body["k"]))


def run_vehicle(rt: RoleRuntime, scn: Scenario, role: str, i: int) -> None:
    fleet = scn.data["fleet"]
    m = len(fleet["vehicles"])
    if not 1 <= i <= m:
        raise ValueError(f"role {role}: the scenario has vehicles 1..{m}")
    controller = vehicle_controller_from_scenario(scn.data, i)
    log_startup_warnings(scn.data, i, controller.design, logging.getLogger(f"rrmpc.{role}"))  # issue 4: theory checks
    params = controller.params
    dt = fleet["sample_period_s"]
    realtime = scn.clock == "realtime"
    listeners = [j for j, veh in enumerate(fleet["vehicles"], start=1) if i in veh["neighbors"]]
    others = [vehicle_controller_role(j) for j in range(1, m + 1) if j != i]
    sensor = Measurements(rt, vehicle_edge(i, "sc"), (2,))
    for j in fleet["vehicles"][i - 1]["neighbors"]:
        rt.subscribe(rt.keys.rx(neighbour_edge(j, i)), "nbr")
    rt.subscribe(rt.keys.mode_all(), "mode")
    length = fleet["horizon_steps"] + controller.n_a + 1
    pending: list[tuple[int, int, np.ndarray]] = []  # (k_generated, j, sequence) not yet usable
    flags: dict[int, dict[str, bool]] = {}  # step -> role -> in terminal region (3.12)
    x_now: dict[int, np.ndarray] = {}
    rt.status("ready", pid=pid(), zid=str(rt.session.zid()))

    def on_neighbour(item: Inbound) -> None:
        edge = rt.keys.edge_from_rx_key(item.key)
        try:
            pkt = decode(item.payload, run_id=rt.keys.run_id, edge=edge, k_now=sensor.step_now,
                         max_past_steps=controller.n_a + 1, max_future_steps=1, expected={"x": (length, 2)})
        except PacketError as exc:
            rt.drops.drop(edge, exc)
            rt.status("drop", edge=edge, reason=exc.reason)
            return
        j = parse_neighbour_edge(edge)[0]  # type: ignore[index]
        pending.append((pkt.k, j, np.array(pkt.arrays["x"], dtype=float)))
        rt.status("received", edge=edge, k=pkt.k)

    def on_mode(item: Inbound) -> None:
        msg = rt.control(item)
        try:
            sender = rt.keys.role_from_mode_key(item.key)
        except ValueError as exc:
            rt.drops.drop(item.key, str(exc), code="bad_key")
            return
        if msg is None or sender == role:
            return
        kind, body = msg
        k, flag = body.get("k"), body.get("in_terminal")
        if kind != "mode" or sender not in others or not isinstance(k, int) or not isinstance(flag, bool):
            rt.drops.drop(item.key, "malformed mode flag", code="bad_body")
            return
        flags.setdefault(k, {})[sender] = flag
        rt.status("received", edge=MODE_PREFIX + sender, k=k)

    def publish_mode(k: int) -> None:
        x = sensor.take(k)
        if x is not None:
            x_now[k] = x
        flag = x is not None and controller.in_terminal(x)
        flags.setdefault(k, {})[role] = flag
        rt.publish(rt.keys.mode(role), encode_control("mode", {"k": k, "in_terminal": flag}, rt.keys.run_id))

    def all_in_terminal(k: int) -> bool:
        # Realtime: a flag of step k not yet heard falls back to the newest one of k-1.
        have = {**flags.get(k - 1, {}), **flags.get(k, {})} if realtime else flags.get(k, {})
        return len(have) == m and all(have.values())

    def control(k: int) -> None:
        for kg, j, seq in sorted(p for p in pending if p[0] <= k - 1):
            controller.receive(j, kg, seq)
        pending[:] = [p for p in pending if p[0] > k - 1]
        x = x_now.pop(k, None)
        sent: dict[str, bool] = {vehicle_edge(i, "ca"): False, **{neighbour_edge(i, j): False for j in listeners}}
        record: dict[str, Any] | None = None
        if x is not None:
            out = controller.step(k, x, all_in_terminal(k))
            rt.send(vehicle_edge(i, "ca"), k, k * dt, {"T": vehicle_torque_sequence(out, params)}, {"mode": out.mode})
            for j in listeners:
                rt.send(neighbour_edge(i, j), k, k * dt, {"x": np.asarray(out.lengthened_states, dtype=float)})
            sent = {key: True for key in sent}
            record = vehicle_control_record(out)
        for old in [s for s in flags if s < k - 1]:
            del flags[old]
        rt.status("phase_done", k=k, phase="control", sent=sent, control=record)

    while True:
        item = rt.next()
        if item is None:
            continue
        if item.tag == "sc":
            k = sensor.on_packet(item)
            if k is not None and realtime:
                publish_mode(k)
                control(k)
            continue
        if item.tag == "nbr":
            on_neighbour(item)
            continue
        if item.tag == "mode":
            on_mode(item)
            continue
        msg = rt.control(item)
        if msg is None:
            continue
        kind, body = msg
        if kind == "stop":
            return
        if kind != "tick" or realtime:
            if kind == "tick":
                sensor.advance(int(body["k"]))
            continue
        k, phase = int(body["k"]), body["phase"]
        sensor.advance(k)
        if phase == "mode":
            publish_mode(k)
            rt.status("phase_done", k=k, phase="mode", sent={MODE_PREFIX + role: True})
        elif phase == "control":
            control(k)


def main(args: argparse.Namespace) -> None:
    role = args.role
    vehicle = _VEHICLE_ROLE.fullmatch(role)
    if role != ROLE_CONTROLLER_AUV and vehicle is None:
        raise ValueError(f"unknown controller role {role!r} (expected {ROLE_CONTROLLER_AUV} or controller/veh/<i>)")
    rt = RoleRuntime(role, args.run_id, zenoh_config_from_args(args))
    try:
        info = rt.fetch_scenario()
        scn = scenario_from_text(info["scenario_toml"], "scenario from the orchestrator")
        expected = "auv" if vehicle is None else "fleet"
        if scn.system != expected:
            raise ValueError(f"role {role} cannot run a '{scn.system}' scenario")
        if vehicle is None:
            run_auv(rt, scn, role)
        else:
            run_vehicle(rt, scn, role, int(vehicle.group(1)))
    finally:
        rt.close()


def _parser() -> argparse.ArgumentParser:
    parser = role_arg_parser("rrmpc.agents.node", "A controller role (the remote AUV controller or a vehicle controller).")
    parser.add_argument("--role", default=ROLE_CONTROLLER_AUV, help="controller/auv or controller/veh/<i>")
    return parser


if __name__ == "__main__":
    run_role(main, _parser())
