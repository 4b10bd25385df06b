"""Build the controller's pure core from a resolved scenario tree (orchestrator.scenario)."""

from __future__ import annotations

import functools
import json
from typing import TYPE_CHECKING, Any

import numpy as np

from rrmpc.agents.auv_controller import AuvController, ControlOutput
from rrmpc.agents.auv_mpc import AuvMpcConfig
from rrmpc.models.auv import AuvParams
from rrmpc.models.reference import CircleReference, Reference, SineReference
from rrmpc.wire.messages import AuvControlRecord, VehicleControlRecord

if TYPE_CHECKING:
    from rrmpc.agents.fleet_design import VehicleDesign
    from rrmpc.agents.vehicle_controller import VehicleController, VehicleOutput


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


def control_record(out: ControlOutput) -> AuvControlRecord:
    """The part of a ControlOutput the orchestrator records."""
    return AuvControlRecord(
        status=out.status,
        hard_infeasible=bool(out.hard_infeasible),
        iterations=int(out.iterations),
        cost=_finite_or_none(out.cost),
        solve_ms=1e3 * float(out.solve_time_s),
        torque_sequence=np.asarray(out.torque_sequence, dtype=float),
    )


# ----------------------------------------------------------------------------- fleet (chapter 3)
def fleet_n_a(data: dict[str, Any]) -> int:
    """N_a, the lengthening of (3.9): [fleet].n_a, or from the attack rules (Remark 3):
    ceil(alpha/(1 - gamma)) of frequency-duration rules, else the longest burst scheduled
    (the larger of the two when rules mix); 0 without attacks."""
    n_a = data["fleet"]["n_a"]
    if n_a != "auto":
        return int(n_a)
    from rrmpc.scenario import attack_plan_from_scenario

    plan = attack_plan_from_scenario(data)
    return int(max(plan.n_a or 0, plan.longest_burst))


def fleet_designs(data: dict[str, Any]) -> list["VehicleDesign"]:
    """Terminal ingredients of every vehicle (see `vehicle_design`), in agent order."""
    return [vehicle_design_of(data, i) for i in range(1, len(data["fleet"]["vehicles"]) + 1)]


#: The keys of [fleet] and of a vehicle's table that its design depends on (not, e.g., x(0),
#: N_i or Q_ji), so runs that differ only in those share one design.
_FLEET_DESIGN_KEYS = ("sample_period_s", "position_limit_m", "velocity_limit_mps", "q_diag", "r", "gain_k", "epsilon",
                      "horizon_steps")
_VEHICLE_DESIGN_KEYS = ("mass_kg", "drag_coeff", "tire_radius_m", "torque_limit_nm")


def vehicle_design_of(data: dict[str, Any], agent_id: int) -> "VehicleDesign":
    """`vehicle_design`, computed once per distinct design input and agent in a process.

    The design takes about a second (verified eps search); a vehicle controller process
    computes only its own, and the recording, metrics, figures and in-process runs of a
    process share them. Designs are frozen, hence shareable."""
    fleet = data["fleet"]
    veh = fleet["vehicles"][agent_id - 1]
    key = {"fleet": {k: fleet[k] for k in _FLEET_DESIGN_KEYS},
           "vehicle": {**{k: veh[k] for k in _VEHICLE_DESIGN_KEYS}, "rho": abs(veh["disturbance"]["amplitude"])}}
    return _vehicle_design_cached(json.dumps(key, sort_keys=True))


@functools.lru_cache(maxsize=1024)
def _vehicle_design_cached(key_json: str) -> "VehicleDesign":
    key = json.loads(key_json)
    vehicle = {**key["vehicle"], "disturbance": {"amplitude": key["vehicle"]["rho"]}}
    return vehicle_design({"fleet": {**key["fleet"], "vehicles": [vehicle]}}, 1)


def vehicle_design(data: dict[str, Any], agent_id: int) -> "VehicleDesign":
    """Agent i's terminal ingredients: K (DLQR, or [fleet].gain_k), P (Assumption 6), a
    verified eps (or [fleet].epsilon, still checked), Omega_i* of Theorem 2."""
    from rrmpc.agents.fleet_design import design_vehicle
    from rrmpc.models.fleet import vehicle_params_from_scenario

    fleet = data["fleet"]
    v = fleet["vehicles"][agent_id - 1]
    K = None if fleet["gain_k"] == "auto" else np.array([fleet["gain_k"]], dtype=float)
    eps = None if fleet["epsilon"] == "auto" else float(fleet["epsilon"])
    return design_vehicle(vehicle_params_from_scenario(data)[agent_id - 1], Q=np.diag(fleet["q_diag"]), R=fleet["r"],
                          rho=abs(v["disturbance"]["amplitude"]), K=K, horizon_steps=fleet["horizon_steps"],
                          eps_override=eps)


def vehicle_controller_from_scenario(data: dict[str, Any], agent_id: int,
                                     design: "VehicleDesign | None" = None) -> "VehicleController":
    """Agent i's controller for the scenario's method (DESIGN.md section 5)."""
    from rrmpc.agents.vehicle_controller import VehicleController
    from rrmpc.agents.vehicle_mpc import config_for_method
    from rrmpc.models.fleet import vehicle_params_from_scenario

    fleet = data["fleet"]
    veh = fleet["vehicles"][agent_id - 1]
    params = vehicle_params_from_scenario(data)[agent_id - 1]
    if design is None:
        design = vehicle_design(data, agent_id)
    config = config_for_method(
        data["scenario"]["method"], fleet_n_a(data), fleet["coupling_weight"],
        horizon_steps=fleet["horizon_steps"], q_diag=tuple(fleet["q_diag"]), r=fleet["r"],
        zeta=fleet["zeta"], xi=fleet["xi"],
    )
    return VehicleController(agent_id, params, design, config, veh["neighbors"])


def vehicle_control_record(out: "VehicleOutput") -> VehicleControlRecord:
    """The part of a VehicleOutput the orchestrator records."""
    return VehicleControlRecord(
        u0=float(out.u0),
        torque=float(out.torque),
        mode=out.mode,
        status=str(out.status),
        hard_infeasible=bool(out.hard_infeasible),
        iterations=int(out.iterations),
        cost=_finite_or_none(out.cost),
        solve_ms=1e3 * float(out.solve_time_s),
        buffer_exhausted=int(out.buffer_exhausted),
        in_terminal=bool(out.in_terminal),
    )


def _finite_or_none(v: float) -> float | None:
    """Control messages carry only finite numbers; "no cost" (fallbacks, feedback) is None."""
    v = float(v)
    return v if np.isfinite(v) else None


def vehicle_torque_sequence(out: "VehicleOutput", params: Any) -> np.ndarray:
    """The torques T = M R u of agent i's input sequence, as sent on veh/i/ca; row 0 is
    exactly the applied torque u_i(k) of the output."""
    from rrmpc.models.fleet import torque_from_input

    torques = np.array([torque_from_input(u, params) for u in out.inputs], dtype=float)
    torques[0] = out.torque
    return torques
