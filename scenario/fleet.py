"""The ``[fleet]`` section (chapter 3): schema, typed configs and the fleet's attackable edges.

Defaults are the thesis's values (section 3.5). The communication graph is resolved at
load time (`rrmpc.scenario.topology`), so a loaded fleet lists every N_i explicitly.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from rrmpc.scenario.checks import (
    REQUIRED,
    Spec,
    auto_or,
    choice,
    integer,
    is_int,
    number,
    table,
    validate_table,
    vector,
)
from rrmpc.scenario.common import SINE_DISTURBANCE
from rrmpc.scenario.methods import Axis, MethodSpace
from rrmpc.scenario.schedules import run_lengths
from rrmpc.scenario.systems import SystemSchema
from rrmpc.scenario.topology import TOPOLOGIES, resolve_topology
from rrmpc.wire.errors import ConfigError, ScheduleError
from rrmpc.wire.keys import (
    ROLE_ATTACKER,
    ROLE_PLANT,
    neighbour_edge,
    parse_neighbour_edge,
    vehicle_controller_role,
    vehicle_edge,
)

__all__ = [
    "FLEET_SPACE",
    "FLEET_METHODS",
    "MAX_VEHICLES",
    "VEHICLE_SPEC",
    "FLEET_SPEC",
    "VehicleDisturbance",
    "VehicleConfig",
    "FleetConfig",
    "fleet_edges",
    "fleet_roles",
    "n_a_edges",
    "fleet_n_a",
    "check_fleet_plan",
    "FLEET_SYSTEM",
]

#: The design space of the fleet's methods (section 3.3) and its presets.
FLEET_SPACE = MethodSpace(
    system="fleet",
    section="fleet",
    axes=(
        Axis("constraint", {
            "robust": "the robustness constraint of P_i (section 3.3.1): ||x_n|| <= (1 - n zeta/N_p) c (n >= 1) "
                      "and ||x_N||_P <= xi eps",
            "fused": "Remark 7: the state and terminal constraints fused, ||x_n||_P <= Xi(xi, n), n = 1..N_p",
            "untightened": "the standard DMPC's: ||x_n|| <= c (n >= 1) and ||x_N||_P <= eps (zeta = 0, xi = 1)",
            "terminal-only": "||x_N||_P <= eps only, no state constraint",
        }),
        Axis("neighbour_sequences", {
            "lengthened": "neighbours broadcast sequences lengthened by N_a (3.9); the buffer (3.10)-(3.11) "
                          "shifts the newest one under DoS",
            "zeros": "all-zero neighbour sequences whenever the packet of k-1 is missing (section 3.5.2)",
        }, short={"zeros": "zero sequences"}),
        Axis("dual_mode", {
            "rechecked": "Algorithm 2: (3.12) checked at every step; u = K x (3.13) while it holds for all agents",
            "latched": "once (3.12) held for all agents, u = K x (3.13) from then on",
            "off": "P_i is solved at every step",
        }, short={"rechecked": "dual mode rechecked", "latched": "dual mode latched", "off": "no dual mode"}),
        Axis("actuator", {
            "buffer": "the actuator applies the buffered torque sequence under DoS on veh/i/ca",
            "zero": "the actuator applies zero torque under DoS on veh/i/ca",
        }, short={"buffer": "actuator buffer", "zero": "zero torque"}),
    ),
    presets={
        "proposed": {"constraint": "robust", "neighbour_sequences": "lengthened", "dual_mode": "rechecked",
                     "actuator": "buffer"},
        "lengthening-only": {"constraint": "robust", "neighbour_sequences": "lengthened", "dual_mode": "off",
                             "actuator": "buffer"},
        "dual-only": {"constraint": "robust", "neighbour_sequences": "zeros", "dual_mode": "rechecked",
                      "actuator": "buffer"},
        "robust-only": {"constraint": "robust", "neighbour_sequences": "zeros", "dual_mode": "off",
                        "actuator": "buffer"},
        "standard": {"constraint": "untightened", "neighbour_sequences": "zeros", "dual_mode": "off",
                     "actuator": "zero"},
        "fused": {"constraint": "fused", "neighbour_sequences": "lengthened", "dual_mode": "rechecked",
                  "actuator": "buffer"},
    },
    descriptions={
        "proposed": "the thesis's method: robustness constraint, lengthened sequences, dual mode (Algorithm 2)",
        "lengthening-only": "proposed without dual mode: isolates the dual mode against proposed",
        "dual-only": "proposed without lengthening: isolates the lengthened sequences against proposed",
        "robust-only": "the robustness constraint alone: zero sequences, no dual mode",
        "standard": "the standard DMPC of section 3.5.2 with its untightened state and terminal constraints",
        "fused": "proposed with Remark 7's fused constraint",
    },
)
#: The values of [scenario].method for the fleet (the presets of `FLEET_SPACE`).
FLEET_METHODS = FLEET_SPACE.names
#: Largest fleet a scenario may declare: the largest measured end to end, one process per vehicle
#: on a 2-core machine (README, Scale: 0.44 s a lockstep step at 128, about 5 ms of CPU per vehicle,
#: one process each).
MAX_VEHICLES = 128


def _neighbors(key: str, v: Any) -> list[int]:
    if not isinstance(v, list) or not all(is_int(j) for j in v):
        raise ConfigError(f"{key}: expected a list of agent ids (integers), got {v!r}")
    if len(set(v)) != len(v):
        raise ConfigError(f"{key}: an agent is listed twice in {v}")
    return list(v)


#: The keys of one [[fleet.vehicles]] table.
VEHICLE_SPEC: Spec = {
    "mass_kg": (number(0.0, open_lo=True), REQUIRED),
    "drag_coeff": (number(0.0), REQUIRED),
    "tire_radius_m": (number(0.0, open_lo=True), REQUIRED),
    "torque_limit_nm": (number(0.0, open_lo=True), REQUIRED),
    "initial_state": (vector(2), REQUIRED),
    "neighbors": (_neighbors, None),
    "disturbance": (table(SINE_DISTURBANCE), {}),
}


def _vehicles(key: str, v: Any) -> list[dict[str, Any]]:
    if not isinstance(v, list) or not v or not all(isinstance(t, dict) for t in v):
        raise ConfigError(f"{key}: expected a non-empty array of tables ([[fleet.vehicles]])")
    if len(v) > MAX_VEHICLES:
        raise ConfigError(f"{key}: at most {MAX_VEHICLES} vehicles, got {len(v)}")
    return [validate_table(f"{key}[{n}]", t, VEHICLE_SPEC) for n, t in enumerate(v, start=1)]


#: The keys of [fleet].
FLEET_SPEC: Spec = {
    "vehicles": (_vehicles, REQUIRED),
    "topology": (choice(*TOPOLOGIES), "explicit"),
    "topology_seed": (integer(0), 0),
    "random_edge_probability": (number(0.0, 1.0), 0.3),
    "coupling_weight": (number(0.0), 0.022),
    "sample_period_s": (number(0.0, open_lo=True), 0.3),
    "horizon_steps": (integer(1, 100), 10),
    "q_diag": (vector(2, 0.0), [1.1, 1.1]),
    "r": (number(0.0), 1.0),
    "zeta": (number(0.0, 1.0), 0.25),
    "xi": (number(0.0, 1.0, open_lo=True), 0.91),
    "epsilon": (auto_or(number(0.0, open_lo=True)), 0.70),
    "gain_k": (auto_or(vector(2)), "auto"),
    "n_a": (auto_or(integer(0, 1000)), "auto"),
    "position_limit_m": (number(0.0, open_lo=True), 1.5),
    "velocity_limit_mps": (number(0.0, open_lo=True), 1.5),
    **FLEET_SPACE.spec(),
}


# ----------------------------------------------------------------------------- typed configs
def _auto(v: Any) -> Any:
    return None if v == "auto" else v


@dataclass(frozen=True)
class VehicleDisturbance:
    """w_i(k) = amplitude sin(omega k + phase), added to the velocity (k is the step index).

    Attributes
    ----------
    amplitude_mps : float
        Amplitude, m/s per step; |amplitude| is the disturbance bound rho_i.
    omega_rad_per_step : float
        Angular frequency, rad per sampling step.
    phase_rad : float
        Phase, rad.
    """

    amplitude_mps: float
    omega_rad_per_step: float
    phase_rad: float


@dataclass(frozen=True)
class VehicleConfig:
    """One validated ``[[fleet.vehicles]]`` table (agent i is the i-th, 1-based).

    Attributes
    ----------
    mass_kg : float
        Mass M_i.
    drag_coeff : float
        Drag coefficient C_i, N s^2 / m^2.
    tire_radius_m : float
        Tire radius R_i.
    torque_limit_nm : float
        |T_i| <= torque_limit_nm.
    initial_state : tuple of float
        x_i(0) = (position_m, velocity_mps).
    neighbors : tuple of int
        N_i: the agents whose sequences agent i receives (1-based, resolved).
    disturbance : VehicleDisturbance
        The disturbance on the velocity.
    """

    mass_kg: float
    drag_coeff: float
    tire_radius_m: float
    torque_limit_nm: float
    initial_state: tuple[float, float]
    neighbors: tuple[int, ...]
    disturbance: VehicleDisturbance

    @classmethod
    def from_section(cls, d: dict[str, Any]) -> VehicleConfig:
        """From a validated, resolved [[fleet.vehicles]] table."""
        dist = d["disturbance"]
        return cls(d["mass_kg"], d["drag_coeff"], d["tire_radius_m"], d["torque_limit_nm"],
                   tuple(d["initial_state"]),
                   tuple(d["neighbors"]),
                   VehicleDisturbance(dist["amplitude"], dist["omega"], dist["phase"]))


@dataclass(frozen=True)
class FleetConfig:
    """The validated, resolved ``[fleet]`` section. None stands for "auto" (design step).

    Attributes
    ----------
    vehicles : tuple of VehicleConfig
        The agents, in id order (agent i is ``vehicles[i - 1]``).
    topology : str
        Always "explicit" once loaded (a generated graph is written into the neighbours).
    topology_seed : int
        Seed the graph was generated with (random topology).
    random_edge_probability : float
        Edge probability the graph was generated with (random topology).
    coupling_weight : float
        lambda_max(Q_ji), the weight of the coupling cost of (3.10).
    sample_period_s : float
        Sampling period T_c.
    horizon_steps : int
        Prediction horizon N_p.
    q_diag : tuple of float
        Diagonal of the state weight Q (2 entries).
    r : float
        Input weight R.
    zeta : float
        State-constraint shrink of (3.11c), in [0, 1].
    xi : float
        Terminal shrink factor of (3.11d), in (0, 1].
    epsilon : float or None
        Terminal level eps; None = the largest verified level (design step).
    gain_k : tuple of float or None
        Terminal gain K (1x2); None = DLQR.
    n_a : int or None
        N_a, the lengthening of (3.9); None = "auto": sized from the declared attack model
        (`fleet_n_a`).
    position_limit_m : float
        |s_i| <= position_limit_m.
    velocity_limit_mps : float
        |v_i| <= velocity_limit_mps.
    """

    vehicles: tuple[VehicleConfig, ...]
    topology: str
    topology_seed: int
    random_edge_probability: float
    coupling_weight: float
    sample_period_s: float
    horizon_steps: int
    q_diag: tuple[float, ...]
    r: float
    zeta: float
    xi: float
    epsilon: float | None
    gain_k: tuple[float, ...] | None
    n_a: int | None
    position_limit_m: float
    velocity_limit_mps: float

    @classmethod
    def from_section(cls, d: dict[str, Any]) -> FleetConfig:
        """From the validated, resolved [fleet] table."""
        gain_k = _auto(d["gain_k"])
        return cls(
            vehicles=tuple(VehicleConfig.from_section(v) for v in d["vehicles"]),
            topology=d["topology"],
            topology_seed=d["topology_seed"],
            random_edge_probability=d["random_edge_probability"],
            coupling_weight=d["coupling_weight"],
            sample_period_s=d["sample_period_s"],
            horizon_steps=d["horizon_steps"],
            q_diag=tuple(d["q_diag"]),
            r=d["r"],
            zeta=d["zeta"],
            xi=d["xi"],
            epsilon=_auto(d["epsilon"]),
            gain_k=None if gain_k is None else tuple(gain_k),
            n_a=_auto(d["n_a"]),
            position_limit_m=d["position_limit_m"],
            velocity_limit_mps=d["velocity_limit_mps"],
        )

    @property
    def size(self) -> int:
        """Number of agents m."""
        return len(self.vehicles)


def fleet_edges(config: FleetConfig) -> list[str]:
    """Per vehicle i: veh/i/sc, veh/i/ca, then veh/j->i for every j in N_i."""
    edges = []
    for i, veh in enumerate(config.vehicles, start=1):
        edges += [vehicle_edge(i, "sc"), vehicle_edge(i, "ca")]
        edges += [neighbour_edge(j, i) for j in veh.neighbors]
    return edges


def fleet_roles(config: FleetConfig) -> list[str]:
    """The role processes of a fleet run: the plant, one controller per vehicle, the attacker proxy."""
    return [ROLE_PLANT, *(vehicle_controller_role(i) for i in range(1, config.size + 1)), ROLE_ATTACKER]


def n_a_edges(config: FleetConfig) -> list[str]:
    """The edges whose losses the lengthened sequences must cover: every neighbour link j->i,
    and every sensor link veh/j/sc (a controller without its measurement sends nothing)."""
    return [e for e in fleet_edges(config) if parse_neighbour_edge(e) or e.endswith("/sc")]


def fleet_n_a(config: FleetConfig, plan: Any) -> int:
    """N_a of (3.9): ``[fleet].n_a``, or with ``"auto"`` sized from the declared attack model only.

    Parameters
    ----------
    config : FleetConfig
        The typed [fleet] section.
    plan : AttackPlan
        The scenario's attack plan; only its rules' declared bounds are read
        (`AttackPlan.declared_n_a` over `n_a_edges`), never the draw, so every seed gives
        the same N_a: ``max_duration`` of Assumption 3, Remark 3's ceil(alpha/(1-gamma)) of
        Assumption 7; 0 without attacks on those edges.

    Returns
    -------
    int
        N_a.

    Raises
    ------
    ConfigError
        With "auto", if a rule on those edges declares no bound.
    """
    if config.n_a is not None:
        return int(config.n_a)
    try:
        return int(plan.declared_n_a(n_a_edges(config)))
    except ScheduleError as exc:
        raise ConfigError(f'fleet.n_a = "auto" sizes N_a from the declared attack model, but {exc}; '
                          "or set [fleet].n_a") from None


def check_fleet_plan(config: FleetConfig, plan: Any) -> None:
    """Refuse a plan the declared model does not cover (the fleet's `SystemSchema.check_plan`).

    With ``n_a = "auto"``, N_a is sized from the declared bounds (`fleet_n_a`); the draw must
    then lose at most N_a consecutive packets on every neighbour link j->i, counting the
    steps jammed on j->i and the steps agent j lost its own measurement (veh/j/sc): several
    rules OR-ed can merge bursts beyond each rule's bound. An explicit n_a is the
    experiment's choice (e.g. attacks beyond the bound N_a was designed for) and is not checked.

    Parameters
    ----------
    config : FleetConfig
        The typed [fleet] section.
    plan : AttackPlan
        The scenario's seeded attack plan.

    Raises
    ------
    ConfigError
        One line naming the edge, the burst and N_a.
    """
    n_a = fleet_n_a(config, plan)
    if config.n_a is not None:
        return
    for e in fleet_edges(config):
        ji = parse_neighbour_edge(e)
        if not ji:
            continue
        lost = plan.attacked(e) | plan.attacked(vehicle_edge(ji[0], "sc"))
        runs = run_lengths(lost)
        if not runs:
            continue
        start, longest = max(runs, key=lambda r: r[1])
        if longest > n_a:
            raise ConfigError(f"the drawn attacks (seed {plan.seed}) lose {longest} consecutive packets on {e} from "
                              f"step {start}, more than N_a = {n_a} sized from the declared bounds (rules OR-ed "
                              "merge bursts): set [fleet].n_a, declare larger bounds or choose another seed")


#: The vehicle fleet of chapter 3 as a scenario system.
FLEET_SYSTEM = SystemSchema(name="fleet", section="fleet", methods=FLEET_METHODS, spec=FLEET_SPEC,
                            to_config=FleetConfig.from_section, edges=fleet_edges, resolve=resolve_topology,
                            space=FLEET_SPACE, check_plan=check_fleet_plan, roles=fleet_roles,
                            # SQP + OSQP (docs/solvers.md): fleet-thesis's metrics as IPOPT's to 1e-4
                            # (tests/test_solver_section.py), its solves 0.38x IPOPT's at p50, p99 equal
                            solver_defaults={"path": "sqp", "qpsol": "osqp"})
