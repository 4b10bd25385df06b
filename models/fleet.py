"""Vehicle model of chapter 3 (section 3.5.1): longitudinal dynamics of one ground vehicle, eq. (3.1).

This module is pure and transport-free. The same `vehicle_step` is evaluated by the plant
(truth, with the disturbance w, on numpy floats) and by the controllers (nominal prediction
(3.3), w = 0, on CasADi symbols): every operation below is valid for both.

State and input of vehicle i:

=====  ======  ======  ==================================================
index  symbol  unit    meaning
=====  ======  ======  ==================================================
0      s       m       position (regulated to 0; box |s| <= 1.5)
1      v       m/s     velocity (box |v| <= 1.5)
=====  ======  ======  ==================================================

Input u = T / (M R) in m/s^2 (the thesis's normalised input), where T is the integrated
driving/braking torque in N m, bounded by |T| <= torque_limit_nm, hence
|u| <= u_max = torque_limit / (M R).

Erratum (docs/contracts.md section 6): the printed drag F(v) = C v^2 pushes a reversing vehicle
backwards; drag must oppose motion, F(v) = C v |v|.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from rrmpc.models import ops
from rrmpc.scenario import FleetConfig, Scenario, as_scenario

STATE_NAMES = ("s", "v")
STATE_UNITS = ("m", "m/s")
NX = 2
NU = 1


@dataclass(frozen=True)
class VehicleParams:
    """One vehicle of Table 3.1 with the torque limit and the boxes of section 3.5.1."""

    mass_kg: float  # M_i
    drag_coeff: float  # C_i [N s^2 / m^2]
    tire_radius_m: float  # R_i
    torque_limit_nm: float  # |T_i| <= torque_limit_nm
    sample_period_s: float = 0.3  # T_c
    position_limit_m: float = 1.5  # |s| <= 1.5
    velocity_limit_mps: float = 1.5  # |v| <= 1.5

    def __post_init__(self) -> None:
        for name in ("mass_kg", "tire_radius_m", "torque_limit_nm", "sample_period_s", "position_limit_m", "velocity_limit_mps"):
            val = getattr(self, name)
            if not (isinstance(val, (int, float)) and np.isfinite(val) and val > 0):
                raise ValueError(f"VehicleParams.{name} must be a positive finite number, got {val!r}")
        if not (np.isfinite(self.drag_coeff) and self.drag_coeff >= 0):
            raise ValueError(f"VehicleParams.drag_coeff must be >= 0, got {self.drag_coeff!r}")

    @property
    def input_limit(self) -> float:
        """u_max = torque_limit / (M R) [m/s^2]."""
        return self.torque_limit_nm / (self.mass_kg * self.tire_radius_m)

    @property
    def state_limits(self) -> np.ndarray:
        """(|s|max, |v|max) of the box X_i."""
        return np.array([self.position_limit_m, self.velocity_limit_mps])


# Table 3.1 (M, C, R) with the torque limits of section 3.5.1 (1300/2000/2500/2300).
THESIS_VEHICLES: tuple[VehicleParams, ...] = (
    VehicleParams(mass_kg=1000.0, drag_coeff=0.99, tire_radius_m=0.30, torque_limit_nm=1300.0),
    VehicleParams(mass_kg=1200.0, drag_coeff=1.1, tire_radius_m=0.38, torque_limit_nm=2000.0),
    VehicleParams(mass_kg=1500.0, drag_coeff=1.3, tire_radius_m=0.39, torque_limit_nm=2500.0),
    VehicleParams(mass_kg=1400.0, drag_coeff=1.2, tire_radius_m=0.37, torque_limit_nm=2300.0),
)


def vehicle_step(x: Any, u: Any, p: VehicleParams, w: Any = 0.0) -> Any:
    """One sampling period of (3.1) with the model of section 3.5.1:

        s+ = s + T_c v
        v+ = v + T_c (u - (C/M) v |v|) + w,     u = T / (M R)

    `x` is (2,) numpy or a 2x1 CasADi column; `u`, `w` scalars (numpy/float or CasADi).
    w = 0 gives the nominal model (3.3).
    """
    s, v = x[0], x[1]
    T = p.sample_period_s
    c = p.drag_coeff / p.mass_kg
    absv = ops.abs(v)
    s_next = s + T * v
    v_next = v + T * (u - c * v * absv) + w
    if ops.is_casadi(x) or ops.is_casadi(u) or ops.is_casadi(w):
        return ca.vertcat(s_next, v_next)
    return np.array([s_next, v_next], dtype=float)


def vehicle_params(fleet: FleetConfig) -> list[VehicleParams]:
    """Table 3.1-style parameters of every vehicle, in agent order (1-based ids).

    Parameters
    ----------
    fleet : FleetConfig
        The typed ``[fleet]`` section.

    Returns
    -------
    list of VehicleParams
        One entry per vehicle.
    """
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


def vehicle_params_from_scenario(scn: Scenario | dict[str, Any]) -> list[VehicleParams]:
    """`vehicle_params` of a fleet scenario (or its resolved tree)."""
    return vehicle_params(as_scenario(scn).fleet_config)


def torque_from_input(u: Any, p: VehicleParams) -> Any:
    """T = M R u [N m]."""
    return p.mass_kg * p.tire_radius_m * u


def input_from_torque(T: Any, p: VehicleParams) -> Any:
    """u = T / (M R) [m/s^2]."""
    return T / (p.mass_kg * p.tire_radius_m)


__all__ = [
    "NU",
    "NX",
    "STATE_NAMES",
    "STATE_UNITS",
    "THESIS_VEHICLES",
    "VehicleParams",
    "input_from_torque",
    "torque_from_input",
    "vehicle_params_from_scenario",
    "vehicle_step",
]
