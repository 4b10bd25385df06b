"""Build the plant's pure cores from a resolved scenario tree (orchestrator.scenario)."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from rrmpc.models.auv import AuvParams
from rrmpc.models.fleet import vehicle_params_from_scenario
from rrmpc.plant.actuator_buffer import SOURCE_FRESH, ActuatorBuffer
from rrmpc.plant.auv_plant import AuvPlant, AuvPlantConfig, SineDisturbance, saturate

if TYPE_CHECKING:
    from rrmpc.plant.fleet_plant import FleetPlant


def buffer_mode_for(method: str) -> str:
    """`standard` has no buffer (zero torque under DoS, eq. 2.16); every other method has one."""
    return "none" if method == "standard" else "sequence"


def auv_plant_from_scenario(data: dict[str, Any]) -> tuple[AuvPlant, ActuatorBuffer]:
    auv = data["auv"]
    dist = auv["disturbance"]
    config = AuvPlantConfig(
        params=AuvParams(),
        sample_period_s=auv["sample_period_s"],
        substeps=auv["plant_substeps"],
        disturbance_x=SineDisturbance(**dist["x"]),
        disturbance_y=SineDisturbance(**dist["y"]),
    )
    plant = AuvPlant(config, np.array(auv["initial_state"], dtype=float))
    buffer = ActuatorBuffer(
        n_inputs=3,
        mode=buffer_mode_for(data["scenario"]["method"]),  # type: ignore[arg-type]
        exhausted_fallback=auv["buffer_exhausted"],
    )
    return plant, buffer


def fleet_plant_from_scenario(data: dict[str, Any]) -> tuple["FleetPlant", list[ActuatorBuffer]]:
    """The vehicles of (3.1) and one actuator buffer per vehicle (its veh/i/ca packets)."""
    from rrmpc.plant.fleet_plant import Disturbance, FleetPlant

    vehicles = data["fleet"]["vehicles"]
    plant = FleetPlant(
        vehicle_params_from_scenario(data),
        [v["initial_state"] for v in vehicles],
        [Disturbance(v["disturbance"]["amplitude"], v["disturbance"]["omega"], v["disturbance"]["phase"])
         for v in vehicles],
    )
    mode = buffer_mode_for(data["scenario"]["method"])
    buffers = [ActuatorBuffer(n_inputs=1, mode=mode, exhausted_fallback="hold-last")  # type: ignore[arg-type]
               for _ in vehicles]
    return plant, buffers


def actuate_auv(plant: AuvPlant, buffer: ActuatorBuffer, k: int) -> dict[str, Any]:
    """Step k at the actuator: the buffer's torque (2.24)/(2.25), saturation (2.19), the
    physics to x(k+1). The record (plain types) is what the plant reports and the
    recording stores; the in-process harness calls the same function."""
    F_cmd, source = buffer.command(k)
    F_app, sat = saturate(F_cmd, plant.config.params)
    x_next = plant.step(F_app)
    return {"F_commanded": F_cmd.tolist(), "F_applied": F_app.tolist(), "saturated": sat, "source": source,
            "fresh": source == SOURCE_FRESH, "x_next": x_next.tolist(), "exhausted_total": buffer.exhausted_steps}


def actuate_fleet(plant: "FleetPlant", buffers: list[ActuatorBuffer], k: int) -> dict[str, Any]:
    """Step k of every vehicle: buffered torques, u = T/(M R), saturation and (3.1) inside
    FleetPlant.step; which vehicles saturated or left X at this step."""
    commands = [buf.command(k) for buf in buffers]
    T_cmd = np.array([float(c[0][0]) for c in commands])
    sat_before, viol_before = plant.input_saturations.copy(), plant.state_violations.copy()
    x_next = plant.step(np.array([T / (p.mass_kg * p.tire_radius_m) for T, p in zip(T_cmd, plant.params)]))
    limits = np.array([p.torque_limit_nm for p in plant.params])
    return {"T_commanded": T_cmd.tolist(), "T_applied": np.clip(T_cmd, -limits, limits).tolist(),
            "saturated": [bool(s) for s in plant.input_saturations > sat_before],
            "state_violation": [bool(v) for v in plant.state_violations > viol_before],
            "source": [int(c[1]) for c in commands], "x_next": x_next.tolist()}
