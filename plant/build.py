"""Build the plant's pure cores from the typed scenario configs (rrmpc.scenario).

`auv_plant`, `vehicle_params`, `fleet_plant` take the typed sections; the
`*_from_scenario` forms take a `Scenario` (or its resolved tree) for the orchestrator.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from rrmpc.models.auv import AuvParams
from rrmpc.models.fleet import vehicle_params
from rrmpc.plant.actuator_buffer import SOURCE_FRESH, ActuatorBuffer
from rrmpc.plant.auv_plant import AuvPlant, AuvPlantConfig, SineDisturbance, saturate
from rrmpc.scenario import AuvConfig, Composition, FleetConfig, Scenario, as_scenario
from rrmpc.wire.keys import AUV_CA, AUV_SC, vehicle_edge
from rrmpc.wire.messages import (
    AuvActuationRecord,
    AuvCommand,
    AuvMeasurement,
    FleetActuationRecord,
    VehicleCommand,
    VehicleMeasurement,
)

if TYPE_CHECKING:
    from rrmpc.plant.fleet_plant import FleetPlant


def buffer_mode_for(composition: Composition) -> str:
    """The actuator axis: ``buffer`` keeps the sequence (2.24)/(2.25), ``zero`` applies zero
    torque under DoS (2.16).

    Parameters
    ----------
    composition : Composition
        The run's method.

    Returns
    -------
    str
        The `ActuatorBuffer` mode: "sequence" or "none".
    """
    return "none" if composition["actuator"] == "zero" else "sequence"


def auv_plant(auv: AuvConfig, composition: Composition) -> tuple[AuvPlant, ActuatorBuffer]:
    """The AUV of (2.1)-(2.4) and its actuator buffer (2.24)/(2.25) for `composition`."""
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
        mode=buffer_mode_for(composition),  # type: ignore[arg-type]
        exhausted_fallback=auv.buffer_exhausted,  # type: ignore[arg-type]
    )
    return plant, buffer


def auv_plant_from_scenario(scn: Scenario | dict[str, Any]) -> tuple[AuvPlant, ActuatorBuffer]:
    """`auv_plant` of a scenario (or its resolved tree)."""
    scn = as_scenario(scn)
    return auv_plant(scn.auv_config, scn.composition)


def fleet_plant(fleet: FleetConfig, composition: Composition) -> tuple[FleetPlant, list[ActuatorBuffer]]:
    """The vehicles of (3.1) and one actuator buffer per vehicle (its veh/i/ca packets)."""
    from rrmpc.plant.fleet_plant import Disturbance, FleetPlant

    plant = FleetPlant(
        vehicle_params(fleet),
        [list(v.initial_state) for v in fleet.vehicles],
        [Disturbance(v.disturbance.amplitude_mps, v.disturbance.omega_rad_per_step, v.disturbance.phase_rad)
         for v in fleet.vehicles],
    )
    mode = buffer_mode_for(composition)
    buffers = [ActuatorBuffer(n_inputs=1, mode=mode, exhausted_fallback="hold-last")  # type: ignore[arg-type]
               for _ in fleet.vehicles]
    return plant, buffers


def fleet_plant_from_scenario(scn: Scenario | dict[str, Any]) -> tuple[FleetPlant, list[ActuatorBuffer]]:
    """`fleet_plant` of a fleet scenario (or its resolved tree)."""
    scn = as_scenario(scn)
    return fleet_plant(scn.fleet_config, scn.composition)


def actuate_auv(plant: AuvPlant, buffer: ActuatorBuffer, k: int) -> AuvActuationRecord:
    """Step k at the actuator: the buffer's torque (2.24)/(2.25), saturation (2.19), the
    physics to x(k+1): the record the plant reports and the recording stores."""
    F_cmd, source = buffer.command(k)
    F_app, sat = saturate(F_cmd, plant.config.params)
    x_next = plant.step(F_app)
    return AuvActuationRecord(F_commanded=F_cmd, F_applied=F_app, saturated=sat, source=source,
                              fresh=source == SOURCE_FRESH, x_next=x_next, exhausted_total=buffer.exhausted_steps,
                              late_packets=0)


def actuate_fleet(plant: FleetPlant, buffers: list[ActuatorBuffer], k: int) -> FleetActuationRecord:
    """Step k of every vehicle: buffered torques, u = T/(M R), saturation and (3.1) inside
    FleetPlant.step; which vehicles saturated or left X at this step."""
    commands = [buf.command(k) for buf in buffers]
    T_cmd = np.array([float(c[0][0]) for c in commands])
    sat_before, viol_before = plant.input_saturations.copy(), plant.state_violations.copy()
    x_next = plant.step(np.array([T / (p.mass_kg * p.tire_radius_m) for T, p in zip(T_cmd, plant.params)]))
    limits = np.array([p.torque_limit_nm for p in plant.params])
    return FleetActuationRecord(T_commanded=T_cmd, T_applied=np.clip(T_cmd, -limits, limits),
                                saturated=plant.input_saturations > sat_before,
                                state_violation=plant.state_violations > viol_before,
                                source=np.array([int(c[1]) for c in commands]), x_next=x_next, late_packets=0)


class AuvPlantCore:
    """The AUV plant as the plant node drives it: sensor auv/sc, actuator auv/ca (chapter 2).

    Parameters
    ----------
    plant : AuvPlant
        The truth model (2.1)-(2.4) with disturbances.
    buffer : ActuatorBuffer
        The packet transmission buffer of (2.24)/(2.25) (or none, for `standard`).
    """

    command = AuvCommand

    def __init__(self, plant: AuvPlant, buffer: ActuatorBuffer) -> None:
        self.plant, self.buffer = plant, buffer
        self.sample_period_s = plant.config.sample_period_s
        self.actuators = {AUV_CA: buffer}

    def measure(self) -> dict[str, AuvMeasurement]:
        return {AUV_SC: AuvMeasurement(self.plant.measure())}

    def actuate(self, k: int) -> AuvActuationRecord:
        return actuate_auv(self.plant, self.buffer, k)


class FleetPlantCore:
    """The vehicles of (3.1) as the plant node drives them: veh/i/sc and veh/i/ca per vehicle.

    Parameters
    ----------
    plant : FleetPlant
        Every vehicle's truth model with its disturbance.
    buffers : list of ActuatorBuffer
        One actuator buffer per vehicle, in agent order.
    sample_period_s : float
        T_c (s).
    """

    command = VehicleCommand

    def __init__(self, plant: FleetPlant, buffers: list[ActuatorBuffer], sample_period_s: float) -> None:
        self.plant, self.buffers = plant, buffers
        self.sample_period_s = sample_period_s
        self.actuators = {vehicle_edge(i, "ca"): buf for i, buf in enumerate(buffers, start=1)}

    def measure(self) -> dict[str, VehicleMeasurement]:
        x = self.plant.measure()
        return {vehicle_edge(i, "sc"): VehicleMeasurement(x[i - 1]) for i in range(1, self.plant.n_agents + 1)}

    def actuate(self, k: int) -> FleetActuationRecord:
        return actuate_fleet(self.plant, self.buffers, k)
