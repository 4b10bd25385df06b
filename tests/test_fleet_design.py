"""Terminal ingredients of chapter 3 (Assumptions 4-6, Theorems 1-2) against the thesis's numbers.

Measured reference values (docs/fleet.md): K = [0.8021, 1.6243] for every vehicle
(thesis: [0.80, 1.62]); P(kappa = 1) = [7.4253 4.5713; 4.5713 7.8858] (thesis prints
[2.23 0.63; 0.63 4.69], which is not even a Lyapunov matrix for Q*); eps = 3.2795 with
kappa = 1.001, limited by the box (thesis: 0.70); L_f = 1.1612 (thesis 1.17/1.17/1.16/1.16).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from rrmpc.agents.fleet_design import design_vehicle, dlqr, dlyap, linearise, lipschitz_constant, n_a_from, sqrtm_spd
from rrmpc.models.fleet import THESIS_VEHICLES, vehicle_step

THESIS_K = np.array([0.80, 1.62])
THESIS_P = np.array([[2.23, 0.63], [0.63, 4.69]])


@pytest.fixture(scope="module")
def designs():
    return [design_vehicle(p) for p in THESIS_VEHICLES]


def test_linearisation_by_ad() -> None:
    for p in THESIS_VEHICLES:
        A, B = linearise(p)
        np.testing.assert_allclose(A, [[1.0, 0.3], [0.0, 1.0]], atol=1e-15)  # drag has zero slope at v = 0
        np.testing.assert_allclose(B, [[0.0], [0.3]], atol=1e-15)


@pytest.mark.parametrize("idx", range(4))
def test_K_reproduces_thesis(designs, idx: int) -> None:
    d = designs[idx]
    np.testing.assert_allclose(d.K.ravel(), THESIS_K, rtol=0.01)
    np.testing.assert_allclose(d.K.ravel(), [0.802109, 1.624335], atol=1e-5)
    assert np.max(np.abs(np.linalg.eigvals(d.A - d.B @ d.K))) < 1.0


def test_dlqr_is_riccati_fixed_point() -> None:
    A, B = linearise(THESIS_VEHICLES[0])
    Q, R = 1.1 * np.eye(2), np.eye(1)
    K, P = dlqr(A, B, Q, R)
    res = Q + A.T @ P @ A - A.T @ P @ B @ np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A) - P
    assert np.max(np.abs(res)) < 1e-10


@pytest.mark.parametrize("idx", range(4))
def test_P_solves_lyapunov(designs, idx: int) -> None:
    d = designs[idx]
    Ak = d.A - d.B @ d.K
    res = Ak.T @ d.P @ Ak - d.P + d.lyapunov_margin * d.Q_star
    assert np.max(np.abs(res)) < 1e-10
    np.testing.assert_allclose(d.P / d.lyapunov_margin, [[7.42530, 4.57128], [4.57128, 7.88583]], atol=1e-4)


def test_printed_P_is_not_a_lyapunov_matrix_for_Qstar() -> None:
    A, B = linearise(THESIS_VEHICLES[0])
    K = THESIS_K.reshape(1, 2)
    Ak = A - B @ K
    Qs = 1.1 * np.eye(2) + K.T @ K
    # Assumption 6 on the linearisation requires Ak^T P Ak - P + Q* <= 0
    assert np.max(np.linalg.eigvalsh(Ak.T @ THESIS_P @ Ak - THESIS_P + Qs)) == pytest.approx(2.346, abs=1e-3)
    assert not np.allclose(dlyap(Ak, Qs), THESIS_P, atol=0.5)


def _sample_ellipse(P: np.ndarray, eps: float, rng: np.random.Generator, n: int = 20000) -> np.ndarray:
    """Uniform-ish samples of {x^T P x <= eps^2} plus its boundary, columns."""
    th = rng.uniform(0.0, 2.0 * np.pi, n)
    r = np.sqrt(rng.uniform(0.0, 1.0, n))
    r[: n // 4] = 1.0  # a quarter on the boundary
    return eps * np.linalg.inv(sqrtm_spd(P)) @ np.vstack([np.cos(th), np.sin(th)]) * r


@pytest.mark.parametrize("idx", range(4))
def test_assumption6_holds_on_omega_eps_nonlinear(designs, idx: int) -> None:
    d, p = designs[idx], THESIS_VEHICLES[idx]
    assert d.eps_check.ok
    X = _sample_ellipse(d.P, d.eps, np.random.default_rng(idx))
    u = -(d.K @ X).ravel()
    assert np.max(np.abs(u)) <= p.input_limit  # bullet 2: K x in U
    Xn = vehicle_step(X, u, p)
    V = lambda Z: np.einsum("in,ij,jn->n", Z, d.P, Z)  # noqa: E731
    dec = V(Xn) - V(X) + np.einsum("in,ij,jn->n", X, d.Q_star, X)
    assert np.max(dec) <= 1e-12  # bullet 1 on the nonlinear f
    assert np.max(np.abs(X[0])) <= 1.5 and np.max(np.abs(X[1])) <= 1.5  # Omega(eps) inside X
    # eps is the largest level: the box binds (the ellipse touches |s| = 1.5)
    assert d.eps == pytest.approx(d.eps_limits["box"], rel=1e-6)
    assert d.eps == pytest.approx(3.2795, abs=2e-4)


def test_exact_lyapunov_P_leaves_no_terminal_level() -> None:
    """kappa = 1 (the thesis's equation): decrease is an equality on the linearisation, the drag remainder
    then violates bullet 1 arbitrarily close to the origin, so no eps > 0 is valid."""
    d = design_vehicle(THESIS_VEHICLES[0], lyapunov_margin=1.0)
    assert d.eps < 1e-5
    p = THESIS_VEHICLES[0]
    # search the worst direction on a tiny circle
    th = np.linspace(0, 2 * np.pi, 3601)
    X = 1e-3 * np.vstack([np.cos(th), np.sin(th)])
    u = -(d.K @ X).ravel()
    Xn = vehicle_step(X, u, p)
    V = lambda Z: np.einsum("in,ij,jn->n", Z, d.P, Z)  # noqa: E731
    dec = V(Xn) - V(X) + np.einsum("in,ij,jn->n", X, d.Q_star, X)
    assert np.max(dec) > 0.0


def test_lipschitz_constant() -> None:
    for p in THESIS_VEHICLES:
        L = lipschitz_constant(p)
        assert L == pytest.approx((0.3 + math.sqrt(0.09 + 4.0)) / 2.0, abs=1e-6)  # sigma_max(A) at v = 0
        rng = np.random.default_rng(7)
        x = rng.uniform(-1.5, 1.5, (2, 4000))
        z = rng.uniform(-1.5, 1.5, (2, 4000))
        u = rng.uniform(-p.input_limit, p.input_limit, 4000)
        ratio = np.linalg.norm(vehicle_step(x, u, p) - vehicle_step(z, u, p), axis=0) / np.linalg.norm(x - z, axis=0)
        assert np.max(ratio) <= L + 1e-12


def test_theorem_quantities(designs) -> None:
    d = designs[0]
    assert d.c == 1.5 and d.rho == 0.0015
    lo, hi = d.xi_interval
    assert lo <= 0.91 <= hi  # the thesis's xi satisfies (3.21a) with our ingredients
    assert d.zeta_lower <= 0.25  # and zeta (3.21b)
    assert not d.beta_interval_empty
    lamP = np.linalg.eigvalsh(d.P)
    lamQ = np.linalg.eigvalsh(d.Q_star)
    beta = 2 * lamP[-1] ** 1.5 * d.rho / (d.eps * lamQ[0])
    assert d.beta_lower == pytest.approx(beta, rel=1e-12)
    assert d.omega_star_level == pytest.approx((1 + lamQ[0] / lamP[-1]) * beta * d.eps**2, rel=1e-12)
    assert d.in_omega_star(np.zeros(2)) and not d.in_omega_star(np.array([1.0, 0.0]))


@pytest.mark.parametrize("alpha, gamma, expected", [(3.0, 0.0, 3), (2.0, 0.5, 4), (2.1, 0.3, 3), (0.0, 0.9, 0)])
def test_n_a_from(alpha: float, gamma: float, expected: int) -> None:
    assert n_a_from(alpha, gamma) == expected


def test_n_a_from_rejects() -> None:
    with pytest.raises(ValueError):
        n_a_from(1.0, 1.0)
