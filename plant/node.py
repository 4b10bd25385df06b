"""Zenoh adapter of the plant role: `python -m rrmpc.plant.node --run-id RUN [--connect EP]`.

Per step k (DESIGN.md section 3), for the AUV (chapter 2):
  tick(k, "sense")    the sensor publishes x(k) on tx(auv/sc)
  rx(auv/ca)          a torque sequence stamped k arrives (unless jammed): into the buffer
  tick(k, "actuate")  the buffer picks F(k) (2.24)/(2.25), saturates, the physics step to x(k+1)
and for the fleet (chapter 3) the same per vehicle i on veh/i/sc and veh/i/ca, the
vehicles of (3.1) stepping together.
A packet stamped for a step already actuated is late: dropped and counted (a deadline miss).
"""

from __future__ import annotations

import argparse
from typing import Any, Callable

import numpy as np

from rrmpc.scenario import Scenario, scenario_from_text
from rrmpc.plant.actuator_buffer import ActuatorBuffer
from rrmpc.plant.build import actuate_auv, actuate_fleet, auv_plant_from_scenario, fleet_plant_from_scenario
from rrmpc.wire.keys import AUV_CA, AUV_SC, ROLE_PLANT, vehicle_edge
from rrmpc.wire.errors import PacketError
from rrmpc.wire.packets import decode
from rrmpc.wire.runtime import Inbound, RoleRuntime, pid, role_arg_parser, run_role
from rrmpc.wire.session import zenoh_config_from_args


class PlantLoop:
    """The event loop shared by both systems: actuator packets in, clock ticks in."""

    def __init__(self, rt: RoleRuntime, dt: float, buffers: dict[str, ActuatorBuffer], array: str,
                 shape: tuple[int | None, ...]) -> None:
        self.rt, self.dt, self.buffers = rt, dt, buffers
        self.array, self.expected = array, {array: shape}
        self.actuated = -1  # last step actuated
        self.late = 0  # actuator packets that missed their deadline
        for edge in buffers:
            rt.subscribe(rt.keys.rx(edge), "ca")

    def sensor(self, edge: str, k: int, x: np.ndarray) -> None:
        self.rt.send(edge, k, k * self.dt, {"x": x})

    def on_actuator_packet(self, item: Inbound) -> None:
        edge = self.rt.keys.edge_from_rx_key(item.key)  # subscribed per edge: always valid
        try:
            if edge not in self.buffers:
                raise PacketError(f"no actuator listens on {edge}", "edge_mismatch")
            pkt = decode(item.payload, run_id=self.rt.keys.run_id, edge=edge, k_now=self.actuated + 1,
                         max_past_steps=0, max_future_steps=1, expected=self.expected)
        except (PacketError, ValueError) as exc:
            reason = exc.reason if isinstance(exc, PacketError) else str(exc)
            if isinstance(exc, PacketError) and exc.code == "past_step":
                self.late += 1  # arrived after its actuation deadline
            self.rt.drops.drop(edge, reason)
            self.rt.status("drop", edge=edge, reason=reason)
            return
        seq = np.asarray(pkt.arrays[self.array], dtype=float)
        self.buffers[edge].receive(pkt.k, seq.reshape(seq.shape[0], -1))
        self.rt.status("received", edge=edge, k=pkt.k)

    def run(self, sense: Callable[[int], dict[str, bool]], actuate: Callable[[int], dict[str, Any]]) -> None:
        while True:
            item = self.rt.next()
            if item is None:
                continue
            if item.tag == "ca":
                self.on_actuator_packet(item)
                continue
            msg = self.rt.control(item)
            if msg is None:
                continue
            kind, body = msg
            if kind == "stop":
                return
            if kind != "tick":
                continue
            k, phase = int(body["k"]), body["phase"]
            if phase == "sense":
                self.rt.status("phase_done", k=k, phase=phase, sent=sense(k))
            elif phase == "actuate":
                record = actuate(k)
                self.actuated = k
                record["late_packets"] = self.late
                self.rt.status("phase_done", k=k, phase=phase, sent={}, record=record)


def run_auv(rt: RoleRuntime, scn: Scenario) -> None:
    plant, buffer = auv_plant_from_scenario(scn.data)
    loop = PlantLoop(rt, plant.config.sample_period_s, {AUV_CA: buffer}, "F", (None, 3))

    def sense(k: int) -> dict[str, bool]:
        loop.sensor(AUV_SC, k, plant.measure())
        return {AUV_SC: True}

    def actuate(k: int) -> dict[str, Any]:
        return actuate_auv(plant, buffer, k)

    rt.status("ready", pid=pid(), zid=str(rt.session.zid()))
    loop.run(sense, actuate)


def run_fleet(rt: RoleRuntime, scn: Scenario) -> None:
    plant, buffers = fleet_plant_from_scenario(scn.data)
    m = plant.n_agents
    ca = {vehicle_edge(i, "ca"): buffers[i - 1] for i in range(1, m + 1)}
    loop = PlantLoop(rt, scn.data["fleet"]["sample_period_s"], ca, "T", (None,))

    def sense(k: int) -> dict[str, bool]:
        x = plant.measure()
        for i in range(1, m + 1):
            loop.sensor(vehicle_edge(i, "sc"), k, x[i - 1])
        return {vehicle_edge(i, "sc"): True for i in range(1, m + 1)}

    def actuate(k: int) -> dict[str, Any]:
        return actuate_fleet(plant, buffers, k)

    rt.status("ready", pid=pid(), zid=str(rt.session.zid()))
    loop.run(sense, actuate)


def main(args: argparse.Namespace) -> None:
    rt = RoleRuntime(ROLE_PLANT, args.run_id, zenoh_config_from_args(args))
    try:
        info = rt.fetch_scenario()
        scn = scenario_from_text(info["scenario_toml"], "scenario from the orchestrator")
        (run_auv if scn.system == "auv" else run_fleet)(rt, scn)
    finally:
        rt.close()


if __name__ == "__main__":
    run_role(main, role_arg_parser("rrmpc.plant.node", "The plant: physics, actuator buffers, sensors."))
