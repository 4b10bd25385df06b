"""The same closed loop as a distributed lockstep run, in one process through the pure cores.

This is the test oracle for determinism: for one scenario and seed, `run_in_process`
must give a `trajectory.npz` bit-identical to `rrmpc run` over Zenoh. The order of
operations per step mirrors the lockstep phases of orchestrator.runner exactly.
"""

from __future__ import annotations

import numpy as np

from agents.build import auv_controller_from_scenario, control_record
from attacker.build import attack_plan_from_scenario
from orchestrator.recording import Recorder
from orchestrator.scenario import Scenario
from plant.actuator_buffer import SOURCE_FRESH
from plant.auv_plant import saturate
from plant.build import auv_plant_from_scenario
from wire.keys import AUV_CA, AUV_SC


def run_in_process(scn: Scenario) -> Recorder:
    plant, buffer = auv_plant_from_scenario(scn.data)
    controller = auv_controller_from_scenario(scn.data)
    plan = attack_plan_from_scenario(scn.data)
    rec = Recorder(scn.steps, plant.measure(), scn.auv["mpc"]["horizon_steps"])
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
        F_cmd, source = buffer.command(k)
        F_app, sat = saturate(F_cmd, plant.config.params)
        x_next = plant.step(F_app)
        rec.add_control(k, None if out is None else control_record(out))
        rec.add_attacks(k, sc_dropped, ca_dropped)
        rec.add_actuation(k, {"F_commanded": F_cmd, "F_applied": F_app, "saturated": sat, "source": source,
                              "fresh": source == SOURCE_FRESH, "x_next": x_next})
    return rec
