"""The ``[auv]`` section (chapter 2): schema, typed config and the AUV's attackable edges.

Defaults are the thesis's values (section 2.4).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, ClassVar

from rrmpc.scenario.checks import Spec, choice, integer, number, table, text, validate_table, vector
from rrmpc.scenario.common import SINE_DISTURBANCE
from rrmpc.scenario.methods import Axis, MethodSpace
from rrmpc.scenario.systems import SystemSchema
from rrmpc.wire.errors import ConfigError
from rrmpc.wire.keys import AUV_CA, AUV_SC, ROLE_ATTACKER, ROLE_CONTROLLER_AUV, ROLE_PLANT

__all__ = [
    "AUV_SPACE",
    "AUV_METHODS",
    "FORMULATIONS",
    "AUV_EDGES",
    "MPC_SPEC",
    "AUV_SPEC",
    "SineReferenceConfig",
    "CircleReferenceConfig",
    "ReferenceConfig",
    "AxisDisturbance",
    "AuvDisturbance",
    "AuvMpcSettings",
    "AuvConfig",
    "AUV_SYSTEM",
]

#: The values of [auv].formulation (the error model's input).
FORMULATIONS = ("force", "tau")
#: The design space of the AUV's methods (section 2.3) and its presets.
AUV_SPACE = MethodSpace(
    system="auv",
    section="auv",
    axes=(
        Axis("formulation", {
            "force": "the torque F itself is the zero-order-hold decision, predicted with (2.5) (the redesign)",
            "tau": "the thesis's tau-input error model (2.13), F from tau by the transform (2.14)/(2.23)",
        }, short={"force": "force formulation", "tau": "tau formulation"}),
        Axis("actuator", {
            "buffer": "the packet transmission buffer: F^a(k|t_s) of the newest sequence under DoS (2.24)/(2.25)",
            "zero": "nothing buffered: zero torque under DoS (2.16)",
        }, short={"buffer": "actuator buffer", "zero": "zero torque"}),
        Axis("constraint", {
            "robust": "the robustness constraints: tightened state (2.18c) and terminal (2.18d) constraints",
            "untightened": "the same constraints untightened (zeta = 0, xi = 1)",
        }),
    ),
    presets={
        "proposed": {"formulation": "force", "actuator": "buffer", "constraint": "robust"},
        "proposed-tau": {"formulation": "tau", "actuator": "buffer", "constraint": "robust"},
        "standard": {"formulation": "force", "actuator": "zero", "constraint": "untightened"},
    },
    descriptions={
        "proposed": "robust NMPC with the packet transmission buffer, force formulation",
        "proposed-tau": "the same with the thesis's tau formulation (the faithful one)",
        "standard": "the standard MPC of section 2.4: no robustness constraint, no buffer",
    },
)
#: The values of [scenario].method for the AUV (the presets of `AUV_SPACE`).
AUV_METHODS = AUV_SPACE.names
#: The attackable edges of the AUV loop (sensor->controller, controller->actuator).
AUV_EDGES = (AUV_SC, AUV_CA)


def _reference(key: str, v: Any) -> dict[str, Any]:
    if not isinstance(v, dict):
        raise ConfigError(f"{key}: expected a table, got {type(v).__name__}")
    kind = choice("sine", "circle")(f"{key}.kind", v.get("kind", "sine"))
    if kind == "sine":
        spec = {
            "kind": (text, "sine"),
            "speed_mps": (number(0.0, open_lo=True), 5.0),
            "amplitude_m": (number(0.0), 1.0),
            "time_constant_s": (number(0.0, open_lo=True), 18.0),
        }
    else:
        spec = {
            "kind": (text, "circle"),
            "radius_m": (number(0.0, open_lo=True), 20.0),
            "speed_mps": (number(0.0, open_lo=True), 2.0),
        }
    return validate_table(key, v, spec)


#: The keys of [auv].mpc.
MPC_SPEC: Spec = {
    "horizon_steps": (integer(1, 100), 8),
    "q_diag": (vector(6, 0.0), [20.0, 8.0, 1.0, 1.0, 1.0, 1.0]),
    "r_diag": (vector(3, 0.0), [0.01, 0.01, 0.01]),
    "p_diag": (vector(6, 0.0), [0.5] * 6),
    "epsilon": (number(0.0, open_lo=True), 0.01),
    "xi": (number(0.0, 1.0, open_lo=True), 0.8),
    "zeta": (number(0.0, 1.0), 0.25),
    "c_e": (number(0.0, open_lo=True), 0.5),
}

#: The keys of [auv].
AUV_SPEC: Spec = {
    "initial_state": (vector(6), [-0.1, 0.1, 0.0349, 5.0, 0.9848, 0.0]),
    "reference": (_reference, {"kind": "sine"}),
    "sample_period_s": (number(0.0, open_lo=True), 0.1),
    "plant_substeps": (integer(1, 1000), 20),
    "buffer_exhausted": (choice("hold-last", "zero"), "hold-last"),
    "disturbance": (
        table(
            {
                "x": (table(SINE_DISTURBANCE), {"amplitude": 1.0 / 800.0, "omega": 1.0 / 20.0, "phase": math.pi / 4}),
                "y": (table(SINE_DISTURBANCE), {"amplitude": 1.0 / 1000.0, "omega": 1.0 / 25.0, "phase": math.pi / 2}),
            }
        ),
        {},
    ),
    "mpc": (table(MPC_SPEC), {}),
    **AUV_SPACE.spec(),
}


# ----------------------------------------------------------------------------- typed config
@dataclass(frozen=True)
class SineReferenceConfig:
    """The thesis's sinusoidal path (section 2.4).

    Attributes
    ----------
    speed_mps : float
        Forward speed along x.
    amplitude_m : float
        Amplitude of the lateral sine.
    time_constant_s : float
        Period parameter of the sine (y = amplitude sin(t / time_constant)).
    """

    KIND: ClassVar[str] = "sine"
    speed_mps: float
    amplitude_m: float
    time_constant_s: float


@dataclass(frozen=True)
class CircleReferenceConfig:
    """A circle at constant speed.

    Attributes
    ----------
    radius_m : float
        Radius of the circle.
    speed_mps : float
        Speed along the circle.
    """

    KIND: ClassVar[str] = "circle"
    radius_m: float
    speed_mps: float


ReferenceConfig = SineReferenceConfig | CircleReferenceConfig


@dataclass(frozen=True)
class AxisDisturbance:
    """w(t) = amplitude sin(omega t + phase) on one acceleration (surge or sway).

    Attributes
    ----------
    amplitude_mps2 : float
        Amplitude, m/s^2.
    omega_rad_s : float
        Angular frequency, rad/s (t is time in seconds).
    phase_rad : float
        Phase, rad.
    """

    amplitude_mps2: float
    omega_rad_s: float
    phase_rad: float

    @classmethod
    def from_section(cls, d: dict[str, Any]) -> AxisDisturbance:
        """From a validated {amplitude, omega, phase} table."""
        return cls(d["amplitude"], d["omega"], d["phase"])


@dataclass(frozen=True)
class AuvDisturbance:
    """The disturbance of (2.1) on the x and y accelerations.

    Attributes
    ----------
    x : AxisDisturbance
        On the surge acceleration.
    y : AxisDisturbance
        On the sway acceleration.
    """

    x: AxisDisturbance
    y: AxisDisturbance


@dataclass(frozen=True)
class AuvMpcSettings:
    """The ``[auv].mpc`` table: horizon, weights and the robustness constants of (2.18).

    Attributes
    ----------
    horizon_steps : int
        Prediction horizon N (steps).
    q_diag : tuple of float
        Diagonal of the error weight Q (6 entries).
    r_diag : tuple of float
        Diagonal of the input weight R (3 entries).
    p_diag : tuple of float
        Diagonal of the terminal weight P (6 entries).
    epsilon : float
        Terminal level: the terminal set is {e : e' P e <= epsilon}.
    xi : float
        Terminal shrink factor, in (0, 1].
    zeta : float
        State-constraint shrink per step, in [0, 1].
    c_e : float
        Bound on the error norm of the robustness constraint (2.18c), m and rad.
    """

    horizon_steps: int
    q_diag: tuple[float, ...]
    r_diag: tuple[float, ...]
    p_diag: tuple[float, ...]
    epsilon: float
    xi: float
    zeta: float
    c_e: float

    @classmethod
    def from_section(cls, d: dict[str, Any]) -> AuvMpcSettings:
        """From the validated [auv].mpc table."""
        return cls(d["horizon_steps"], tuple(d["q_diag"]), tuple(d["r_diag"]), tuple(d["p_diag"]),
                   d["epsilon"], d["xi"], d["zeta"], d["c_e"])


@dataclass(frozen=True)
class AuvConfig:
    """The validated ``[auv]`` section.

    Attributes
    ----------
    initial_state : tuple of float
        x(0) = (x_m, y_m, psi_rad, u_mps, v_mps, r_rad_s).
    reference : SineReferenceConfig or CircleReferenceConfig
        The path to track.
    sample_period_s : float
        Sampling period delta.
    plant_substeps : int
        Integration substeps of the plant per sampling period.
    buffer_exhausted : str
        What the actuator applies when its buffered sequence runs out: "hold-last" or "zero".
    disturbance : AuvDisturbance
        The sinusoidal disturbance on the x and y accelerations.
    mpc : AuvMpcSettings
        Horizon, weights and robustness constants.
    """

    initial_state: tuple[float, ...]
    reference: ReferenceConfig
    sample_period_s: float
    plant_substeps: int
    buffer_exhausted: str
    disturbance: AuvDisturbance
    mpc: AuvMpcSettings

    @classmethod
    def from_section(cls, d: dict[str, Any]) -> AuvConfig:
        """From the validated [auv] table."""
        ref = d["reference"]
        reference: ReferenceConfig
        if ref["kind"] == "sine":
            reference = SineReferenceConfig(ref["speed_mps"], ref["amplitude_m"], ref["time_constant_s"])
        else:
            reference = CircleReferenceConfig(ref["radius_m"], ref["speed_mps"])
        dist = d["disturbance"]
        return cls(
            initial_state=tuple(d["initial_state"]),
            reference=reference,
            sample_period_s=d["sample_period_s"],
            plant_substeps=d["plant_substeps"],
            buffer_exhausted=d["buffer_exhausted"],
            disturbance=AuvDisturbance(AxisDisturbance.from_section(dist["x"]), AxisDisturbance.from_section(dist["y"])),
            mpc=AuvMpcSettings.from_section(d["mpc"]),
        )


def _auv_edges(_config: AuvConfig) -> list[str]:
    return list(AUV_EDGES)


def _auv_roles(_config: AuvConfig) -> list[str]:
    return [ROLE_PLANT, ROLE_CONTROLLER_AUV, ROLE_ATTACKER]


#: The AUV of chapter 2 as a scenario system.
AUV_SYSTEM = SystemSchema(name="auv", section="auv", methods=AUV_METHODS, spec=AUV_SPEC,
                          to_config=AuvConfig.from_section, edges=_auv_edges, space=AUV_SPACE,
                          roles=_auv_roles,
                          # SQP with PIQP on generated C (docs/solvers.md): IPOPT's closed loop within the
                          # rule's 1e-4 on every built-in AUV scenario and method, about half the time of
                          # IPOPT on generated C; the soft NLPs, the tau formulation's and the fallback on
                          # IPOPT from generated C. Solved uncompiled, the same, until `rrmpc solvers build`
                          # (make's environment step) has compiled the NLPs. 20 SQP iterations: the built-in
                          # loops' converging solves take at most 15, and a failing one costs 2-3 ms an
                          # iteration before IPOPT takes over (fewer than 50 gives bit for bit the same loop)
                          solver_defaults={"path": "sqp-compiled", "qpsol": "piqp", "sqp_max_iter": 20,
                                           "compile_missing": False})
