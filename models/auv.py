"""AUV model of chapter 2: kinematics (2.1), dynamics (2.2)-(2.4), nominal model (2.5).

This module is pure and transport-free. The same functions are evaluated by the
plant (truth, with disturbances, on numpy floats) and by the controller (nominal
prediction, on CasADi symbols): every operation below is valid for both.

State and input (Saab SeaEye Falcon, 3 DOF, local level plane):

=====  ======  ========  =====================================
index  symbol  unit      meaning
=====  ======  ========  =====================================
0      x       m         north position (earth frame)
1      y       m         east position (earth frame)
2      psi     rad       yaw
3      u       m/s       surge velocity (body frame)
4      v       m/s       sway velocity (body frame)
5      r       rad/s     yaw rate (body frame)
=====  ======  ========  =====================================

Input F = [F_u, F_v, F_r] in N, N, N m (the thesis's "integral torque"),
bounded by [-5500, 9000] each (section 2.4.1).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from rrmpc.models import ops
from rrmpc.models.integrate import rk4

STATE_NAMES = ("x", "y", "psi", "u", "v", "r")
STATE_UNITS = ("m", "m", "rad", "m/s", "m/s", "rad/s")
INPUT_NAMES = ("F_u", "F_v", "F_r")
NX = 6
NF = 3


@dataclass(frozen=True)
class AuvParams:
    """Table 2.1 (Saab SeaEye Falcon) and the torque bounds of section 2.4.1."""

    inertia_surge_kg: float = 283.6  # M_u' = m - X_u'
    inertia_sway_kg: float = 593.2  # M_v' = m - Y_v'
    inertia_yaw_kgm2: float = 29.0  # M_r' = I_z - N_r'
    drag_lin_surge_kg_s: float = 26.9  # X_u
    drag_lin_sway_kg_s: float = 35.8  # Y_v
    drag_lin_yaw_kgm2_s: float = 3.5  # N_r
    drag_quad_surge_kg_m: float = 241.3  # D_u
    drag_quad_sway_kg_m: float = 503.8  # D_v
    drag_quad_yaw_kgm2: float = 76.9  # D_r
    force_min_n: float = -5500.0  # F_min (each axis)
    force_max_n: float = 9000.0  # F_max (each axis)

    @property
    def force_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        lo = np.full(NF, self.force_min_n)
        hi = np.full(NF, self.force_max_n)
        return lo, hi


def body_accelerations(u: Any, v: Any, r: Any, F: Any, p: AuvParams) -> tuple[Any, Any, Any]:
    """Body-frame accelerations of (2.4a)-(2.4c) without disturbance.

    u' = ( M_v v r - X_u u - D_u u|u| + F_u ) / M_u
    v' = (-M_u u r - Y_v v - D_v v|v| + F_v ) / M_v
    r' = ((M_u - M_v) u v - N_r r - D_r r|r| + F_r) / M_r
    """
    Mu, Mv, Mr = p.inertia_surge_kg, p.inertia_sway_kg, p.inertia_yaw_kgm2
    du = (Mv * v * r - p.drag_lin_surge_kg_s * u - p.drag_quad_surge_kg_m * u * ops.abs(u) + F[0]) / Mu
    dv = (-Mu * u * r - p.drag_lin_sway_kg_s * v - p.drag_quad_sway_kg_m * v * ops.abs(v) + F[1]) / Mv
    dr = ((Mu - Mv) * u * v - p.drag_lin_yaw_kgm2_s * r - p.drag_quad_yaw_kgm2 * r * ops.abs(r) + F[2]) / Mr
    return du, dv, dr


def auv_xdot(x: Any, F: Any, p: AuvParams, w: Any = (0.0, 0.0)) -> Any:
    """Right-hand side of (2.1)+(2.4), i.e. the nominal model (2.5) when w = 0.

    x' = u cos(psi) - v sin(psi),  y' = u sin(psi) + v cos(psi),  psi' = r,
    [u', v', r'] from (2.4) plus the additive disturbances [w_x, w_y, 0]
    (Assumption 2: w_psi = 0).
    """
    m = ops.ops(x)
    psi, u, v, r = x[2], x[3], x[4], x[5]
    du, dv, dr = body_accelerations(u, v, r, F, p)
    return ops.stack(
        [
            u * m.cos(psi) - v * m.sin(psi),
            u * m.sin(psi) + v * m.cos(psi),
            r,
            du + w[0],
            dv + w[1],
            dr,
        ],
        x,
    )


def integrate_zoh(
    x: Any,
    F: Any,
    t0: float,
    period_s: float,
    substeps: int,
    p: AuvParams,
    disturbance: Callable[[float], Any] | None = None,
) -> Any:
    """Integrate (2.1)-(2.4) over one sampling period with F held (zero-order hold).

    `disturbance(t)` returns (w_x, w_y) at continuous time t; None means the nominal
    model (2.5).
    """
    h = period_s / substeps

    def f(z: Any, t: float) -> Any:
        w = disturbance(t) if disturbance is not None else (0.0, 0.0)
        return auv_xdot(z, F, p, w)

    for i in range(substeps):
        x = rk4(f, x, t0 + i * h, h)
    return x
