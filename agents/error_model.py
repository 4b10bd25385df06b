"""Tracking-error model of section 2.2.2: error state (2.9)-(2.10), error dynamics (2.15),
and the torque transform (2.14)/(2.23) with its inverse.

Pure functions, valid for numpy arrays and CasADi symbols alike. `ref` is one column of
`models.reference.reference_matrix`, i.e. the values of REFERENCE_FIELDS at one time:
(x_r, y_r, psi_r, u_r, v_r, r_r, u_r', v_r', r_r').

Errata applied (docs/contracts.md section 6, proved by tests/test_error_model.py):

* (2.9) uses R(psi)^T: x_e = cos(psi) dx + sin(psi) dy, y_e = -sin(psi) dx + cos(psi) dy.
* (2.11) v_e' line swaps u_r' and v_r'; the correct line is the one of (2.13).
* (2.14)/(2.23) have sign errors. The transform must cancel the plant's own terms of (2.4)
  so that u_e' = tau_u, v_e' = tau_v, r_e' = tau_r; derived from (2.4) and (2.11):

    F_u = -M_v v r + X_u u + D_u u|u| + M_u (u_r' c + u_r s r_e - v_r' s + v_r c r_e + tau_u)
    F_v =  M_u u r + Y_v v + D_v v|v| + M_v (u_r' s - u_r c r_e + v_r' c + v_r s r_e + tau_v)
    F_r = -(M_u - M_v) u v + N_r r + D_r r|r| + M_r (r_r' + tau_r)

  with c = cos(psi_e), s = sin(psi_e), and the body velocities recovered from (2.10):
  u = u_e + u_r c - v_r s, v = v_e + u_r s + v_r c, r = r_e + r_r.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from rrmpc.models import ops
from rrmpc.models.auv import AuvParams, body_accelerations

# Row indices into a reference column (models.reference.REFERENCE_FIELDS).
X_R, Y_R, PSI_R, U_R, V_R, R_R, DU_R, DV_R, DR_R = range(9)


def wrap_angle(a: float) -> float:
    """Wrap an angle to (-pi, pi]."""
    return float(np.pi - np.mod(np.pi - a, 2.0 * np.pi))


def error_state(x: Any, ref: Any) -> Any:
    """Error state e = [x_e, y_e, psi_e, u_e, v_e, r_e] of (2.9)-(2.10), with R(psi)^T.

    x_e =  cos(psi)(x_r - x) + sin(psi)(y_r - y)
    y_e = -sin(psi)(x_r - x) + cos(psi)(y_r - y)
    psi_e = psi_r - psi
    u_e = u - u_r cos(psi_e) + v_r sin(psi_e)
    v_e = v - u_r sin(psi_e) - v_r cos(psi_e)
    r_e = r - r_r

    psi_e is not wrapped here; callers with numeric states shift psi by a multiple of
    2 pi first (see `align_heading`).
    """
    m = ops.ops(x)
    dx, dy = ref[X_R] - x[0], ref[Y_R] - x[1]
    psi = x[2]
    psi_e = ref[PSI_R] - psi
    c, s = m.cos(psi_e), m.sin(psi_e)
    return ops.stack(
        [
            m.cos(psi) * dx + m.sin(psi) * dy,
            -m.sin(psi) * dx + m.cos(psi) * dy,
            psi_e,
            x[3] - ref[U_R] * c + ref[V_R] * s,
            x[4] - ref[U_R] * s - ref[V_R] * c,
            x[5] - ref[R_R],
        ],
        x,
    )


def align_heading(x: np.ndarray, psi_r: float) -> np.ndarray:
    """Shift the measured yaw by a multiple of 2 pi so that |psi_r - psi| <= pi."""
    out = np.array(x, dtype=float)
    out[2] = psi_r - wrap_angle(psi_r - out[2])
    return out


def body_velocities(e: Any, ref: Any) -> tuple[Any, Any, Any]:
    """Invert (2.10): u = u_e + u_r cos(psi_e) - v_r sin(psi_e), v = v_e + u_r sin + v_r cos, r = r_e + r_r."""
    m = ops.ops(e)
    c, s = m.cos(e[2]), m.sin(e[2])
    u = e[3] + ref[U_R] * c - ref[V_R] * s
    v = e[4] + ref[U_R] * s + ref[V_R] * c
    r = e[5] + ref[R_R]
    return u, v, r


def error_dynamics(e: Any, tau: Any, ref: Any) -> Any:
    """f_e(e, tau) of (2.15): the kinematic lines of (2.11), then e_v' = tau.

    x_e' = y_e r_r - u_e + y_e r_e,  y_e' = -x_e r_r - v_e - x_e r_e,  psi_e' = -r_e,
    u_e' = tau_u,  v_e' = tau_v,  r_e' = tau_r.
    The kinematic lines are exact (no small-angle approximation is needed).
    """
    r_r = ref[R_R]
    return ops.stack(
        [
            e[1] * r_r - e[3] + e[1] * e[5],
            -e[0] * r_r - e[4] - e[0] * e[5],
            -e[5],
            tau[0],
            tau[1],
            tau[2],
        ],
        e,
    )


def reference_terms(e: Any, ref: Any) -> tuple[Any, Any, Any]:
    """The parts of (2.11) that do not come from the plant: e_v' = v_body' - (these)."""
    m = ops.ops(e)
    c, s, r_e = m.cos(e[2]), m.sin(e[2]), e[5]
    a_u = ref[DU_R] * c + ref[U_R] * s * r_e - ref[DV_R] * s + ref[V_R] * c * r_e
    a_v = ref[DU_R] * s - ref[U_R] * c * r_e + ref[DV_R] * c + ref[V_R] * s * r_e
    a_r = ref[DR_R]
    return a_u, a_v, a_r


def torque_from_tau(e: Any, tau: Any, ref: Any, p: AuvParams) -> Any:
    """F(e, tau): the corrected transform (2.14)/(2.23), see the module docstring."""
    Mu, Mv, Mr = p.inertia_surge_kg, p.inertia_sway_kg, p.inertia_yaw_kgm2
    u, v, r = body_velocities(e, ref)
    a_u, a_v, a_r = reference_terms(e, ref)
    F_u = -Mv * v * r + p.drag_lin_surge_kg_s * u + p.drag_quad_surge_kg_m * u * ops.abs(u) + Mu * (a_u + tau[0])
    F_v = Mu * u * r + p.drag_lin_sway_kg_s * v + p.drag_quad_sway_kg_m * v * ops.abs(v) + Mv * (a_v + tau[1])
    F_r = -(Mu - Mv) * u * v + p.drag_lin_yaw_kgm2_s * r + p.drag_quad_yaw_kgm2 * r * ops.abs(r) + Mr * (a_r + tau[2])
    return ops.stack([F_u, F_v, F_r], e)


def tau_from_torque(e: Any, F: Any, ref: Any, p: AuvParams) -> Any:
    """Inverse of `torque_from_tau`: tau = e_v' implied by applying F to the nominal plant."""
    u, v, r = body_velocities(e, ref)
    du, dv, dr = body_accelerations(u, v, r, F, p)
    a_u, a_v, a_r = reference_terms(e, ref)
    return ops.stack([du - a_u, dv - a_v, dr - a_r], e)


def thesis_torque_from_tau(e: Any, tau: Any, ref: Any, p: AuvParams) -> Any:
    """(2.23) exactly as printed, signs errors included; kept only to measure the erratum."""
    m = ops.ops(e)
    Mu, Mv, Mr = p.inertia_surge_kg, p.inertia_sway_kg, p.inertia_yaw_kgm2
    c, s = m.cos(e[2]), m.sin(e[2])
    u, v, r = body_velocities(e, ref)
    r_e = e[5]
    F_u = (
        Mv * v * r - p.drag_lin_surge_kg_s * u - p.drag_quad_surge_kg_m * u * ops.abs(u)
        + Mu * (-ref[DU_R] * c - ref[U_R] * s * r_e + ref[DV_R] * s - ref[V_R] * c * r_e) + Mu * tau[0]
    )
    F_v = (
        -Mu * u * r - p.drag_lin_sway_kg_s * v - p.drag_quad_sway_kg_m * v * ops.abs(v)
        + Mv * (-ref[DU_R] * s + ref[U_R] * c * r_e - ref[DV_R] * c - ref[V_R] * s * r_e) + Mv * tau[1]
    )
    F_r = (Mu - Mv) * u * v - p.drag_lin_yaw_kgm2_s * r - p.drag_quad_yaw_kgm2 * r * ops.abs(r) - Mr * tau[2]
    return ops.stack([F_u, F_v, F_r], e)


__all__ = [
    "align_heading",
    "body_velocities",
    "error_dynamics",
    "error_state",
    "tau_from_torque",
    "thesis_torque_from_tau",
    "torque_from_tau",
    "wrap_angle",
]
