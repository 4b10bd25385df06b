"""Build the plant's pure cores from a resolved scenario tree (orchestrator.scenario)."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from plant.actuator_buffer import ActuatorBuffer
from plant.auv_model import AuvParams
from plant.auv_plant import AuvPlant, AuvPlantConfig, SineDisturbance

if TYPE_CHECKING:
    from plant.fleet_model import VehicleParams
    from plant.fleet_plant import FleetPlant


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


def vehicle_params_from_scenario(data: dict[str, Any]) -> list["VehicleParams"]:
    """Table 3.1-style parameters of every vehicle, in agent order (1-based ids)."""
    from plant.fleet_model import VehicleParams

    fleet = data["fleet"]
    return [
        VehicleParams(
            mass_kg=v["mass_kg"],
            drag_coeff=v["drag_coeff"],
            tire_radius_m=v["tire_radius_m"],
            torque_limit_nm=v["torque_limit_nm"],
            sample_period_s=fleet["sample_period_s"],
            position_limit_m=fleet["position_limit_m"],
            velocity_limit_mps=fleet["velocity_limit_mps"],
        )
        for v in fleet["vehicles"]
    ]


def fleet_plant_from_scenario(data: dict[str, Any]) -> tuple["FleetPlant", list[ActuatorBuffer]]:
    """The vehicles of (3.1) and one actuator buffer per vehicle (its veh/i/ca packets)."""
    from plant.fleet_plant import Disturbance, FleetPlant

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
