"""Build the controller's pure core from a resolved scenario tree (orchestrator.scenario)."""

from __future__ import annotations

from typing import Any

import numpy as np

from agents.auv_controller import AuvController, ControlOutput
from agents.auv_mpc import AuvMpcConfig
from agents.reference import CircleReference, Reference, SineReference
from plant.auv_model import AuvParams


def reference_from_spec(spec: dict[str, Any]) -> Reference:
    if spec["kind"] == "sine":
        return SineReference(spec["speed_mps"], spec["amplitude_m"], spec["time_constant_s"])
    return CircleReference(spec["radius_m"], spec["speed_mps"])


def auv_mpc_config_from_scenario(data: dict[str, Any]) -> AuvMpcConfig:
    """Method -> formulation and constraints (DESIGN.md section 5):

    proposed      robustness constraints (2.18c)/(2.18d), formulation from [auv].formulation
    proposed-tau  the same with the thesis's tau-input error model (the faithful one)
    standard      no robustness constraint (zeta = 0, xi = 1), same formulation as proposed
    """
    auv, method = data["auv"], data["scenario"]["method"]
    mpc = auv["mpc"]
    return AuvMpcConfig(
        formulation="tau" if method == "proposed-tau" else auv["formulation"],
        robust=method != "standard",
        sample_period_s=auv["sample_period_s"],
        horizon_steps=mpc["horizon_steps"],
        weight_error=tuple(mpc["q_diag"]),
        weight_tau=tuple(mpc["r_diag"]),
        weight_terminal=tuple(mpc["p_diag"]),
        terminal_level_eps=mpc["epsilon"],
        terminal_shrink_xi=mpc["xi"],
        state_shrink_zeta=mpc["zeta"],
        error_bound_m_rad=mpc["c_e"],
    )


def auv_controller_from_scenario(data: dict[str, Any]) -> AuvController:
    return AuvController(auv_mpc_config_from_scenario(data), AuvParams(), reference_from_spec(data["auv"]["reference"]))


def control_record(out: ControlOutput) -> dict[str, Any]:
    """The part of a ControlOutput the orchestrator records, in plain msgpack types."""
    return {
        "status": out.status,
        "hard_infeasible": bool(out.hard_infeasible),
        "iterations": int(out.iterations),
        "cost": float(out.cost),
        "solve_ms": 1e3 * float(out.solve_time_s),
        "torque_sequence": np.asarray(out.torque_sequence, dtype=float).tolist(),
    }
