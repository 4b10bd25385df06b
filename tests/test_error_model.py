"""Proof of the corrected torque transform (2.14)/(2.23) and of the reference derivatives.

The error model (2.15) says: if F = F(e, tau) is applied to the nominal plant (2.5), the
error state (2.9)-(2.10) evolves as e' = f_e(e, tau). We check it by central finite
differences of the *exact* error of the integrated plant, on random states and inputs.
"""

from __future__ import annotations

import numpy as np
import pytest

from rrmpc.agents.auv_mpc import state_from_error
from rrmpc.agents.error_model import (
    error_dynamics,
    error_state,
    tau_from_torque,
    thesis_torque_from_tau,
    torque_from_tau,
)
from rrmpc.models.auv import AuvParams, auv_xdot
from rrmpc.models.integrate import rk4
from rrmpc.models.reference import CircleReference, SineReference, reference_matrix

P = AuvParams()
SAMPLES = 250
H = 1e-5  # finite-difference step [s]
REFERENCES = {"sine": SineReference(), "circle": CircleReference(radius_m=20.0, speed_mps=2.0)}
TAU_LO = np.array([-39.55, -16.54, -189.71])
TAU_HI = np.array([11.58, 7.90, 310.30])


def _ref(ref, t: float) -> np.ndarray:
    return reference_matrix(ref, np.array([t]))[:, 0]


def _random_case(rng: np.random.Generator, ref):
    t = float(rng.uniform(0.0, 120.0))
    e = rng.uniform([-1.0, -1.0, -0.5, -1.0, -0.5, -0.3], [1.0, 1.0, 0.5, 1.0, 0.5, 0.3])
    tau = rng.uniform(TAU_LO, TAU_HI)
    return t, e, tau


def _fd_error_rate(ref, t: float, e: np.ndarray, F: np.ndarray) -> np.ndarray:
    """d/dt of error_state(x(t), ref(t)) at t, x(t) = state_from_error(e), F held, central FD."""
    x = state_from_error(e, _ref(ref, t))
    f = lambda z, _t: auv_xdot(z, F, P)  # noqa: E731  nominal model (2.5)
    x_plus = rk4(f, x, t, H)
    x_minus = rk4(f, x, t, -H)
    e_plus = error_state(x_plus, _ref(ref, t + H))
    e_minus = error_state(x_minus, _ref(ref, t - H))
    return (e_plus - e_minus) / (2.0 * H)


@pytest.mark.parametrize("name", sorted(REFERENCES))
def test_state_from_error_roundtrip(name: str) -> None:
    rng = np.random.default_rng(11)
    ref = REFERENCES[name]
    for _ in range(SAMPLES):
        t, e, _ = _random_case(rng, ref)
        r = _ref(ref, t)
        np.testing.assert_allclose(error_state(state_from_error(e, r), r), e, atol=1e-12)


@pytest.mark.parametrize("name", sorted(REFERENCES))
def test_corrected_transform_gives_error_model(name: str) -> None:
    """Applying F = torque_from_tau(e, tau) to (2.5) gives e' = f_e(e, tau) (2.15)."""
    rng = np.random.default_rng(2024)
    ref = REFERENCES[name]
    worst = 0.0
    for _ in range(SAMPLES):
        t, e, tau = _random_case(rng, ref)
        r = _ref(ref, t)
        F = torque_from_tau(e, tau, r, P)
        de_fd = _fd_error_rate(ref, t, e, F)
        de_model = error_dynamics(e, tau, r)
        res = np.max(np.abs(de_fd - de_model) / (1.0 + np.abs(de_model)))
        worst = max(worst, float(res))
    assert worst < 1e-6, worst


@pytest.mark.parametrize("name", sorted(REFERENCES))
def test_tau_from_torque_inverts(name: str) -> None:
    rng = np.random.default_rng(7)
    ref = REFERENCES[name]
    for _ in range(SAMPLES):
        t, e, tau = _random_case(rng, ref)
        r = _ref(ref, t)
        F = torque_from_tau(e, tau, r, P)
        np.testing.assert_allclose(tau_from_torque(e, F, r, P), tau, rtol=1e-10, atol=1e-9)
        # and the other way round, for an arbitrary torque inside the bounds
        F2 = rng.uniform(-5500.0, 9000.0, 3)
        np.testing.assert_allclose(torque_from_tau(e, tau_from_torque(e, F2, r, P), r, P), F2, rtol=1e-10, atol=1e-7)


@pytest.mark.parametrize("name", sorted(REFERENCES))
def test_printed_transform_does_not_give_error_model(name: str) -> None:
    """(2.23) as printed: e' differs from f_e(e, tau) by O(10..100) m/s^2 (sign errors).

    Measured on these samples: max |residual| of the velocity rows has median ~270 and
    max ~830 (sine; circle ~270 / ~650) in m/s^2 or rad/s^2, against ~1e-6 for the
    corrected transform; the kinematic rows agree (they do not depend on F).
    """
    rng = np.random.default_rng(99)
    ref = REFERENCES[name]
    residuals = []
    for _ in range(SAMPLES):
        t, e, tau = _random_case(rng, ref)
        r = _ref(ref, t)
        F = thesis_torque_from_tau(e, tau, r, P)
        res = _fd_error_rate(ref, t, e, F) - error_dynamics(e, tau, r)
        np.testing.assert_allclose(res[:3], 0.0, atol=1e-6)  # kinematic rows do not see F
        residuals.append(np.max(np.abs(res[3:])))
    residuals = np.array(residuals)
    assert np.median(residuals) > 5.0, np.median(residuals)
    assert np.all(residuals > 1e-3)


@pytest.mark.parametrize("name", sorted(REFERENCES))
def test_reference_derivatives_match_finite_differences(name: str) -> None:
    """r_r = d psi_r/dt (2.6)/(2.7 corrected), du_r = d u_r/dt, dr_r = d r_r/dt, and (2.8)."""
    ref = REFERENCES[name]
    rng = np.random.default_rng(5)
    t = rng.uniform(0.0, 200.0, SAMPLES)
    h = 1e-5
    R, Rp, Rm = reference_matrix(ref, t), reference_matrix(ref, t + h), reference_matrix(ref, t - h)
    d = (Rp - Rm) / (2.0 * h)
    np.testing.assert_allclose(d[2], R[5], atol=1e-7)  # psi_r' = r_r
    np.testing.assert_allclose(d[3], R[6], atol=1e-7)  # u_r' = du_r
    np.testing.assert_allclose(d[5], R[8], atol=1e-7)  # r_r' = dr_r
    np.testing.assert_allclose(R[4], 0.0)  # v_r = 0
    np.testing.assert_allclose(R[7], 0.0)  # dv_r = 0
    # (2.8) with R(psi_r) (not its transpose): [x_r', y_r'] = R(psi_r) [u_r, v_r]
    c, s = np.cos(R[2]), np.sin(R[2])
    np.testing.assert_allclose(d[0], c * R[3] - s * R[4], atol=1e-6)
    np.testing.assert_allclose(d[1], s * R[3] + c * R[4], atol=1e-6)


def test_printed_r_r_is_not_the_heading_rate() -> None:
    """(2.7) as printed, r_r = -y_r'/(x_r'^2 + y_r'^2), is not d psi_r / dt for the sine reference."""
    ref = SineReference()
    t = np.linspace(0.0, 100.0, 101)
    x, dx, ddx, _, y, dy, ddy, _ = ref.derivatives(t)
    printed = -dy / (dx**2 + dy**2)
    correct = reference_matrix(ref, t)[5]
    assert np.max(np.abs(printed - correct)) > 1e-3
