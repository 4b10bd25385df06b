"""Build the controllers' pure cores from the typed scenario configs (rrmpc.scenario).

The builders take the typed sections (`AuvConfig`, `FleetConfig`) and the method; the
`*_from_scenario` forms take a `Scenario` (or its resolved tree) for the orchestrator.
"""

from __future__ import annotations

import hashlib
import os
import pickle
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from rrmpc.agents.auv_controller import AuvController, ControlOutput
from rrmpc.agents.auv_mpc import AuvMpcConfig
from rrmpc.agents.solvers import SolverSettings
from rrmpc.models.auv import AuvParams
from rrmpc.models.reference import CircleReference, Reference, SineReference
from rrmpc.scenario import (
    AuvConfig,
    CircleReferenceConfig,
    Composition,
    FleetConfig,
    ReferenceConfig,
    Scenario,
    SolverConfig,
    as_scenario,
)
from rrmpc.wire.messages import AuvControlRecord, VehicleControlRecord

if TYPE_CHECKING:
    from rrmpc.agents.fleet_design import VehicleDesign
    from rrmpc.agents.vehicle_controller import VehicleController, VehicleOutput


def reference_from_config(ref: ReferenceConfig) -> Reference:
    """The reference path of [auv].reference."""
    if isinstance(ref, CircleReferenceConfig):
        return CircleReference(ref.radius_m, ref.speed_mps)
    return SineReference(ref.speed_mps, ref.amplitude_m, ref.time_constant_s)


def solver_settings(solver: SolverConfig | None) -> SolverSettings:
    """The controllers' `SolverSettings` of a ``[solver]`` table (None: IPOPT, the reference)."""
    if solver is None:
        return SolverSettings()
    return SolverSettings(path=solver.path, scale=solver.scale, qpsol=solver.qpsol,  # type: ignore[arg-type]
                          sqp_max_iter=solver.sqp_max_iter, rti_iterations=solver.rti_iterations,
                          rti_tol_pr=solver.rti_tol_pr, compile_missing=solver.compile_missing)


def auv_mpc_config(auv: AuvConfig, composition: Composition, solver: SolverConfig | None = None) -> AuvMpcConfig:
    """The NLP of a point of the AUV's design space (`rrmpc.scenario.AUV_SPACE`).

    Parameters
    ----------
    auv : AuvConfig
        The typed [auv] section.
    composition : Composition
        ``formulation`` (force | tau) is the error model's input; ``constraint`` robust
        keeps the robustness constraints (2.18c)/(2.18d), untightened sets zeta = 0, xi = 1.
    solver : SolverConfig or None
        The ``[solver]`` table (None: IPOPT).

    Returns
    -------
    AuvMpcConfig
        The controller's configuration.
    """
    mpc = auv.mpc
    return AuvMpcConfig(
        formulation=composition["formulation"],  # type: ignore[arg-type]
        robust=composition["constraint"] == "robust",
        sample_period_s=auv.sample_period_s,
        horizon_steps=mpc.horizon_steps,
        weight_error=mpc.q_diag,
        weight_tau=mpc.r_diag,
        weight_terminal=mpc.p_diag,
        terminal_level_eps=mpc.epsilon,
        terminal_shrink_xi=mpc.xi,
        state_shrink_zeta=mpc.zeta,
        error_bound_m_rad=mpc.c_e,
        solver=solver_settings(solver),
    )


def auv_mpc_config_from_scenario(scn: Scenario | dict[str, Any]) -> AuvMpcConfig:
    """`auv_mpc_config` of an AUV scenario (or its resolved tree)."""
    scn = as_scenario(scn)
    return auv_mpc_config(scn.auv_config, scn.composition, scn.solver)


def auv_controller(auv: AuvConfig, composition: Composition, solver: SolverConfig | None = None) -> AuvController:
    """The AUV controller of chapter 2 for `composition` (see `auv_mpc_config`)."""
    return AuvController(auv_mpc_config(auv, composition, solver), AuvParams(), reference_from_config(auv.reference))


def auv_controller_from_scenario(scn: Scenario | dict[str, Any]) -> AuvController:
    """`auv_controller` of an AUV scenario (or its resolved tree)."""
    scn = as_scenario(scn)
    return auv_controller(scn.auv_config, scn.composition, scn.solver)


def control_record(out: ControlOutput) -> AuvControlRecord:
    """The part of a ControlOutput the orchestrator records."""
    return AuvControlRecord(
        status=out.status,
        hard_infeasible=bool(out.hard_infeasible),
        iterations=int(out.iterations),
        cost=_finite_or_none(out.cost),
        solve_ms=1e3 * float(out.solve_time_s),
        torque_sequence=np.asarray(out.torque_sequence, dtype=float),
        solver_path=out.solver_path,
    )


# ----------------------------------------------------------------------------- fleet (chapter 3)
def fleet_n_a(scn: Scenario | dict[str, Any]) -> int:
    """N_a, the lengthening of (3.9): [fleet].n_a, or sized from the declared attack model
    (`rrmpc.scenario.fleet.fleet_n_a`: Assumption 3's max_duration, Remark 3's
    ceil(alpha/(1 - gamma)) of Assumption 7), never from the drawn schedule; 0 without attacks."""
    from rrmpc.scenario.fleet import fleet_n_a as declared

    scn = as_scenario(scn)
    return declared(scn.fleet_config, scn.attack_plan())


def _fleet_config(fleet: FleetConfig | Scenario | dict[str, Any]) -> FleetConfig:
    return fleet if isinstance(fleet, FleetConfig) else as_scenario(fleet).fleet_config


def fleet_designs(fleet: FleetConfig | Scenario | dict[str, Any]) -> list[VehicleDesign]:
    """Terminal ingredients of every vehicle (see `vehicle_design`), in agent order.

    `fleet` is the typed section, or a Scenario (or its resolved tree)."""
    cfg = _fleet_config(fleet)
    return [vehicle_design_of(cfg, i) for i in range(1, cfg.size + 1)]


_DESIGNS: dict[tuple[Any, ...], VehicleDesign] = {}

#: Environment variable naming a directory of precomputed vehicle designs (`write_designs`):
#: a role process started by the orchestrator reads its design there instead of computing it.
DESIGN_DIR_ENV = "RRMPC_DESIGN_DIR"


def design_key(fleet: FleetConfig | Scenario | dict[str, Any], agent_id: int) -> tuple[Any, ...]:
    """Everything agent i's design depends on: its vehicle, rho, and the [fleet] keys of the design.

    Parameters
    ----------
    fleet : FleetConfig or Scenario or dict
        The typed [fleet] section, or a Scenario (or its resolved tree).
    agent_id : int
        i (1-based).

    Returns
    -------
    tuple
        Floats, ints, None and tuples of them only (its ``repr`` is exact and stable).
    """
    cfg = _fleet_config(fleet)
    v = cfg.vehicles[agent_id - 1]
    return (v.mass_kg, v.drag_coeff, v.tire_radius_m, v.torque_limit_nm, abs(v.disturbance.amplitude_mps),
            cfg.sample_period_s, cfg.position_limit_m, cfg.velocity_limit_mps, tuple(cfg.q_diag), cfg.r,
            None if cfg.gain_k is None else tuple(cfg.gain_k), cfg.epsilon, cfg.horizon_steps)


def design_file(directory: Path, key: tuple[Any, ...]) -> Path:
    """The file of the design of ``key`` in ``directory``: named by the SHA-256 of the key (content-addressed).

    Parameters
    ----------
    directory : Path
        A design directory (`write_designs`).
    key : tuple
        A `design_key`.

    Returns
    -------
    Path
        ``directory/vehicle-design-<sha256>.pickle``.
    """
    digest = hashlib.sha256(repr(("vehicle-design", 1, key)).encode()).hexdigest()
    return directory / f"vehicle-design-{digest}.pickle"


def write_designs(fleet: FleetConfig | Scenario | dict[str, Any], directory: Path) -> int:
    """Compute every distinct vehicle design of the fleet once and write each into ``directory``.

    The designs are pure functions of the scenario, so a role process that reads its design
    here (`vehicle_design_of` with `DESIGN_DIR_ENV` set) gets the very object it would have
    computed, bit for bit. ``directory`` must be private to this user (the files are pickles).

    Parameters
    ----------
    fleet : FleetConfig or Scenario or dict
        The typed [fleet] section, or a Scenario (or its resolved tree).
    directory : Path
        Where the files go (created, mode 0700).

    Returns
    -------
    int
        The number of distinct designs.
    """
    cfg = _fleet_config(fleet)
    directory.mkdir(mode=0o700, parents=True, exist_ok=True)
    keys: dict[tuple[Any, ...], int] = {}
    for i in range(1, cfg.size + 1):
        keys.setdefault(design_key(cfg, i), i)
    for key, i in keys.items():
        path = design_file(directory, key)
        if path.exists():
            continue
        tmp = path.with_suffix(f".{os.getpid()}.tmp")
        tmp.write_bytes(pickle.dumps(vehicle_design_of(cfg, i), protocol=pickle.HIGHEST_PROTOCOL))
        tmp.replace(path)  # atomic: a reader sees the whole file or none
    return len(keys)


def _read_design(key: tuple[Any, ...]) -> VehicleDesign | None:
    """The design of ``key`` from the `DESIGN_DIR_ENV` directory, if it is set, private and holds it."""
    from rrmpc.agents.fleet_design import VehicleDesign

    text = os.environ.get(DESIGN_DIR_ENV)
    if not text:
        return None
    directory = Path(text)
    try:
        st = directory.stat()
        if st.st_uid != os.getuid() or st.st_mode & 0o022:
            return None  # not ours alone: never unpickle what another user could have written
        data = design_file(directory, key).read_bytes()
    except OSError:
        return None
    design = pickle.loads(data)
    return design if isinstance(design, VehicleDesign) else None


def vehicle_design_of(fleet: FleetConfig | Scenario | dict[str, Any], agent_id: int) -> VehicleDesign:
    """`vehicle_design`, computed once per distinct design input and agent in a process.

    The design takes about a second (verified eps search) and depends only on the vehicle's
    parameters, rho, and the [fleet] keys of its design (`design_key`), not on x(0), N_i or
    Q_ji: the recording, metrics, figures and in-process runs of a process (a whole design
    campaign) share them. A role process started by the orchestrator reads it from the
    orchestrator's design directory (`DESIGN_DIR_ENV`, `write_designs`), where each distinct
    design was computed once for the whole run; without it, it computes its own. Designs
    are frozen, hence shareable."""
    cfg = _fleet_config(fleet)
    key = design_key(cfg, agent_id)
    design = _DESIGNS.get(key)
    if design is None:
        design = _read_design(key)
        if design is None:
            design = vehicle_design(cfg, agent_id)
        _DESIGNS[key] = design
    return design


def vehicle_design(fleet: FleetConfig, agent_id: int) -> VehicleDesign:
    """Agent i's terminal ingredients: K (DLQR, or [fleet].gain_k), P (Assumption 6), a
    verified eps (or [fleet].epsilon, still checked), Omega_i* of Theorem 2."""
    from rrmpc.agents.fleet_design import design_vehicle
    from rrmpc.models.fleet import vehicle_params

    v = fleet.vehicles[agent_id - 1]
    K = None if fleet.gain_k is None else np.array([fleet.gain_k], dtype=float)
    eps = None if fleet.epsilon is None else float(fleet.epsilon)
    return design_vehicle(vehicle_params(fleet)[agent_id - 1], Q=np.diag(fleet.q_diag), R=fleet.r,
                          rho=abs(v.disturbance.amplitude_mps), K=K, horizon_steps=fleet.horizon_steps,
                          eps_override=eps)


def vehicle_controller(fleet: FleetConfig, agent_id: int, composition: Composition, n_a: int,
                       design: VehicleDesign | None = None, solver: SolverConfig | None = None) -> VehicleController:
    """Agent i's controller for a point of the fleet's design space (`rrmpc.scenario.FLEET_SPACE`).

    Parameters
    ----------
    fleet : FleetConfig
        The typed [fleet] section.
    agent_id : int
        i (1-based).
    composition : Composition
        The method: constraint, neighbour sequences, dual mode.
    n_a : int
        N_a of (3.9) (used by lengthened sequences only).
    design : VehicleDesign or None
        Agent i's terminal ingredients (computed when None).
    solver : SolverConfig or None
        The ``[solver]`` table (None: IPOPT).

    Returns
    -------
    VehicleController
        The pure controller core.
    """
    from rrmpc.agents.vehicle_controller import VehicleController
    from rrmpc.models.fleet import vehicle_params

    veh = fleet.vehicles[agent_id - 1]
    params = vehicle_params(fleet)[agent_id - 1]
    if design is None:
        design = vehicle_design(fleet, agent_id)
    config = _controller_config(fleet, composition, n_a, solver)
    return VehicleController(agent_id, params, design, config, list(veh.neighbors))


def _controller_config(fleet: FleetConfig, composition: Composition, n_a: int, solver: SolverConfig | None) -> Any:
    """The `VehicleMpcConfig` of the method, the same for every vehicle of the fleet."""
    from rrmpc.agents.vehicle_mpc import config_for_composition

    return config_for_composition(
        composition.as_dict(), n_a, fleet.coupling_weight, method=composition.preset,
        horizon_steps=fleet.horizon_steps, q_diag=fleet.q_diag, r=fleet.r,
        zeta=fleet.zeta, xi=fleet.xi, solver=solver_settings(solver),
    )


def prebuild_vehicle_controllers(scn: Scenario | dict[str, Any]) -> int:
    """Build, in a process that will fork the vehicle controllers of ``scn``, what they all need once.

    Every distinct vehicle design (`vehicle_design_of`) and the NLP of P_i once per distinct
    vehicle, design and neighbour count (`rrmpc.agents.vehicle_mpc.prebuild`: a forked
    controller takes its copy instead of building it). Nothing here changes what a
    controller computes: each piece is the one it would have built.

    Parameters
    ----------
    scn : Scenario or dict
        A fleet scenario (or its resolved tree).

    Returns
    -------
    int
        The number of controller NLPs built.
    """
    from rrmpc.agents.vehicle_controller import neighbour_slots
    from rrmpc.agents.vehicle_mpc import prebuild
    from rrmpc.models.fleet import vehicle_params

    scn = as_scenario(scn)
    fleet = scn.fleet_config
    config = _controller_config(fleet, scn.composition, fleet_n_a(scn), scn.solver)
    params = vehicle_params(fleet)
    built = 0
    for i in range(1, fleet.size + 1):
        design = vehicle_design_of(fleet, i)
        built += prebuild(params[i - 1], design, config, neighbour_slots(config, fleet.vehicles[i - 1].neighbors))
    return built


def vehicle_controller_from_scenario(scn: Scenario | dict[str, Any], agent_id: int,
                                     design: VehicleDesign | None = None) -> VehicleController:
    """`vehicle_controller` of a fleet scenario (or its resolved tree): its composition and N_a."""
    scn = as_scenario(scn)
    return vehicle_controller(scn.fleet_config, agent_id, scn.composition, fleet_n_a(scn), design, scn.solver)


def vehicle_control_record(out: VehicleOutput) -> VehicleControlRecord:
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
        solver_path=out.solver_path,
    )


def _finite_or_none(v: float) -> float | None:
    """Control messages carry only finite numbers; "no cost" (fallbacks, feedback) is None."""
    v = float(v)
    return v if np.isfinite(v) else None


def vehicle_torque_sequence(out: VehicleOutput, params: Any) -> np.ndarray:
    """The torques T = M R u of agent i's input sequence, as sent on veh/i/ca; row 0 is
    exactly the applied torque u_i(k) of the output."""
    from rrmpc.models.fleet import torque_from_input

    torques = np.array([torque_from_input(u, params) for u in out.inputs], dtype=float)
    torques[0] = out.torque
    return torques
