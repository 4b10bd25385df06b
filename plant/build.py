"""Build the plant's pure cores from a resolved scenario tree (orchestrator.scenario)."""

from __future__ import annotations

from typing import Any

import numpy as np

from plant.actuator_buffer import ActuatorBuffer
from plant.auv_model import AuvParams
from plant.auv_plant import AuvPlant, AuvPlantConfig, SineDisturbance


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
