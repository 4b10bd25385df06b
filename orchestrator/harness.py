"""The same closed loop as a distributed lockstep run, in one process through the pure cores.

This is the test oracle for determinism: for one scenario and seed, `run_in_process`
must give a `trajectory.npz` bit-identical to `rrmpc run` over Zenoh. The order of
operations per step mirrors the lockstep phases of orchestrator.runner exactly.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from rrmpc.agents.build import auv_controller_from_scenario, control_record
from rrmpc.orchestrator.recording import AuvRecorder
from rrmpc.plant.build import actuate_auv, auv_plant_from_scenario
from rrmpc.scenario import Scenario, attack_plan_from_scenario
from rrmpc.wire.keys import AUV_CA, AUV_SC

if TYPE_CHECKING:
    from rrmpc.orchestrator.fleet_recording import FleetRecorder


def run_in_process(scn: Scenario) -> AuvRecorder:
    plant, buffer = auv_plant_from_scenario(scn.data)
    controller = auv_controller_from_scenario(scn.data)
    plan = attack_plan_from_scenario(scn.data)
    rec = AuvRecorder(scn.steps, plant.measure(), scn.auv["mpc"]["horizon_steps"])
    for k in range(scn.steps):
        # sense: x(k) over auv/sc
        sc_dropped = plan.jammed(AUV_SC, k)
        measurement = None if sc_dropped else plant.measure()
        # control: F^a(.|k) over auv/ca
        out = controller.step(k, measurement)
        ca_dropped = out is not None and plan.jammed(AUV_CA, k)
        if out is not None and not ca_dropped:
            buffer.receive(k, np.asarray(out.torque_sequence, dtype=float))
        # actuate: (2.24)/(2.25), saturation, physics
        act = actuate_auv(plant, buffer, k)
        rec.add_control(k, None if out is None else control_record(out))
        rec.add_attacks(k, sc_dropped, ca_dropped)
        rec.add_actuation(k, act)
    return rec


def run_fleet_in_process(scn: Scenario) -> "FleetRecorder":
    """The fleet loop of orchestrator.runner's lockstep phases, through the pure cores.

    Per step: sense (x_i(k) over veh/i/sc), mode (flags (3.12) of every agent),
    control (agent i receives every neighbour sequence generated at k-1 or before, in
    (k_generated, j) order, then solves or switches to (3.13), then sends its torques on
    veh/i/ca and its lengthened states on veh/i->j), actuate (buffers, saturation, (3.1)).
    """
    from rrmpc.agents.build import (
        fleet_designs,
        vehicle_control_record,
        vehicle_controller_from_scenario,
        vehicle_torque_sequence,
    )
    from rrmpc.scenario import edges_of
    from rrmpc.orchestrator.fleet_recording import FleetRecorder
    from rrmpc.plant.build import actuate_fleet, fleet_plant_from_scenario
    from rrmpc.wire.keys import neighbour_edge, vehicle_edge

    vehicles = scn.data["fleet"]["vehicles"]
    m = len(vehicles)
    plant, buffers = fleet_plant_from_scenario(scn.data)
    designs = fleet_designs(scn.data)
    controllers = [vehicle_controller_from_scenario(scn.data, i, designs[i - 1]) for i in range(1, m + 1)]
    listeners = {i: [j for j in range(1, m + 1) if i in vehicles[j - 1]["neighbors"]] for i in range(1, m + 1)}
    plan = attack_plan_from_scenario(scn.data)
    rec = FleetRecorder(scn.steps, plant.measure(), edges_of(scn.data))
    pending: dict[int, list[tuple[int, int, np.ndarray]]] = {i: [] for i in range(1, m + 1)}
    for k in range(scn.steps):
        dropped: set[str] = set()
        x_all = plant.measure()
        xs: dict[int, np.ndarray | None] = {}
        for i in range(1, m + 1):
            edge = vehicle_edge(i, "sc")
            if plan.jammed(edge, k):
                dropped.add(edge)
                xs[i] = None
            else:
                xs[i] = x_all[i - 1].copy()
        flags = [xs[i] is not None and controllers[i - 1].in_terminal(xs[i]) for i in range(1, m + 1)]
        all_in = all(flags)
        for i in range(1, m + 1):
            ctl = controllers[i - 1]
            for kg, j, seq in sorted((p for p in pending[i] if p[0] <= k - 1), key=lambda p: (p[0], p[1])):
                ctl.receive(j, kg, seq)
            pending[i] = [p for p in pending[i] if p[0] > k - 1]
            if xs[i] is None:
                rec.add_control(k, i - 1, None)
                continue
            out = ctl.step(k, xs[i], all_in)
            torques = vehicle_torque_sequence(out, ctl.params)
            ca = vehicle_edge(i, "ca")
            if plan.jammed(ca, k):
                dropped.add(ca)
            else:
                buffers[i - 1].receive(k, torques.reshape(-1, 1))
            for j in listeners[i]:
                edge = neighbour_edge(i, j)
                if plan.jammed(edge, k):
                    dropped.add(edge)
                else:
                    pending[j].append((k, i, np.asarray(out.lengthened_states, dtype=float).copy()))
            rec.add_control(k, i - 1, vehicle_control_record(out))
        act = actuate_fleet(plant, buffers, k)
        rec.add_attacks(k, dropped)
        rec.add_actuation(k, act)
    return rec
