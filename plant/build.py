"""Build the plant's pure cores from the typed scenario configs (rrmpc.scenario).

`auv_plant`, `vehicle_params`, `fleet_plant` take the typed sections; the
`*_from_scenario` forms take a `Scenario` (or its resolved tree) for the orchestrator.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from rrmpc.scenario import AuvConfig, FleetConfig, Scenario, as_scenario

from rrmpc.plant.actuator_buffer import SOURCE_FRESH, ActuatorBuffer
from rrmpc.plant.auv_model import AuvParams
from rrmpc.plant.auv_plant import AuvPlant, AuvPlantConfig, SineDisturbance, saturate

if TYPE_CHECKING:
    from rrmpc.plant.fleet_model import VehicleParams
    from rrmpc.plant.fleet_plant import FleetPlant


def buffer_mode_for(method: str) -> str:
    """`standard` has no buffer (zero torque under DoS, eq. 2.16); every other method has one."""
    return "none" if method == "standard" else "sequence"


def auv_plant(auv: AuvConfig, method: str) -> tuple[AuvPlant, ActuatorBuffer]:
    """The AUV of (2.1)-(2.4) and its actuator buffer (2.24)/(2.25) for `method`."""
    dist = auv.disturbance
    config = AuvPlantConfig(
        params=AuvParams(),
        sample_period_s=auv.sample_period_s,
        substeps=auv.plant_substeps,
        disturbance_x=SineDisturbance(dist.x.amplitude_mps2, dist.x.omega_rad_s, dist.x.phase_rad),
        disturbance_y=SineDisturbance(dist.y.amplitude_mps2, dist.y.omega_rad_s, dist.y.phase_rad),
    )
    plant = AuvPlant(config, np.array(auv.initial_state, dtype=float))
    buffer = ActuatorBuffer(
        n_inputs=3,
        mode=buffer_mode_for(method),  # type: ignore[arg-type]
        exhausted_fallback=auv.buffer_exhausted,  # type: ignore[arg-type]
    )
    return plant, buffer


def auv_plant_from_scenario(scn: Scenario | dict[str, Any]) -> tuple[AuvPlant, ActuatorBuffer]:
    """`auv_plant` of a scenario (or its resolved tree)."""
    scn = as_scenario(scn)
    return auv_plant(scn.auv_config, scn.method)


def vehicle_params(fleet: FleetConfig) -> list["VehicleParams"]:
    """Table 3.1-style parameters of every vehicle, in agent order (1-based ids)."""
    from rrmpc.plant.fleet_model import VehicleParams

    return [
        VehicleParams(
            mass_kg=v.mass_kg,
            drag_coeff=v.drag_coeff,
            tire_radius_m=v.tire_radius_m,
            torque_limit_nm=v.torque_limit_nm,
            sample_period_s=fleet.sample_period_s,
            position_limit_m=fleet.position_limit_m,
            velocity_limit_mps=fleet.velocity_limit_mps,
        )
        for v in fleet.vehicles
    ]


def vehicle_params_from_scenario(scn: Scenario | dict[str, Any]) -> list["VehicleParams"]:
    """`vehicle_params` of a fleet scenario (or its resolved tree)."""
    return vehicle_params(as_scenario(scn).fleet_config)


def fleet_plant(fleet: FleetConfig, method: str) -> tuple["FleetPlant", list[ActuatorBuffer]]:
    """The vehicles of (3.1) and one actuator buffer per vehicle (its veh/i/ca packets)."""
    from rrmpc.plant.fleet_plant import Disturbance, FleetPlant

    plant = FleetPlant(
        vehicle_params(fleet),
        [list(v.initial_state) for v in fleet.vehicles],
        [Disturbance(v.disturbance.amplitude_mps, v.disturbance.omega_rad_per_step, v.disturbance.phase_rad)
         for v in fleet.vehicles],
    )
    mode = buffer_mode_for(method)
    buffers = [ActuatorBuffer(n_inputs=1, mode=mode, exhausted_fallback="hold-last")  # type: ignore[arg-type]
               for _ in fleet.vehicles]
    return plant, buffers


def fleet_plant_from_scenario(scn: Scenario | dict[str, Any]) -> tuple["FleetPlant", list[ActuatorBuffer]]:
    """`fleet_plant` of a fleet scenario (or its resolved tree)."""
    scn = as_scenario(scn)
    return fleet_plant(scn.fleet_config, scn.method)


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
