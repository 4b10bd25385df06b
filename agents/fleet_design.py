"""Offline design of the terminal ingredients of chapter 3 for one vehicle (Assumptions 4-6, Theorems 1-2).

`design_vehicle(params, ...)` returns a frozen `VehicleDesign` with

* A, B: the linearisation (3.5) at the origin, by CasADi Jacobians of `vehicle_step`
  (nothing hand-copied);
* K: the DLQR gain of (A, B, Q, R), sign convention u = -K x (the thesis writes u = K x
  with A + B K stable and prints K = [0.80, 1.62], which is the DLQR gain with the minus
  sign; Q = 1.1 I, R = 1 reproduce it);
* P: the discrete Lyapunov equation of Assumption 6,
  (A - B K)^T P (A - B K) - P = -kappa Q*,  Q* = Q + K^T R K,
  with kappa = `lyapunov_margin`. kappa = 1 is the thesis's equation; it makes the linear
  decrease an *equality*, so the cubic drag remainder of the nonlinear f violates the
  decrease bullet in every neighbourhood of the origin (eps = 0). kappa slightly above 1
  (default 1.001) leaves the margin that absorbs it (Chen & Allgoewer's standard device);
  P(kappa) = kappa P(1) exactly, because the equation is linear in P;
* eps: the largest level for which both bullets of Assumption 6 hold for the nonlinear f
  on Omega(eps) = {x^T P x <= eps^2}, and Omega(eps) lies inside the box X:
  bisection on eps with a verified check (dense polar sampling of the ellipse's boundary
  and interior, plus IPOPT maximising the normalised violation from several starts);
* c = the largest ball in X, L_f (Assumption 4) on X x U, rho, the beta interval and the
  Omega* level of Theorem 2, the xi interval (3.21a) and the zeta bound (3.21b) of
  Theorem 1 (and the Remark 7 counterpart for the fused constraint).

Pure numpy + CasADi; no scipy.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np

from rrmpc.models.fleet import NX, VehicleParams, vehicle_step

_IPOPT_QUIET: dict[str, Any] = {
    "ipopt.print_level": 0,
    "print_time": False,
    "ipopt.sb": "yes",
    "ipopt.max_iter": 300,
    "ipopt.tol": 1e-10,
    "ipopt.linear_solver": "mumps",
    "error_on_fail": False,
    "verbose_init": False,
}


# --------------------------------------------------------------------------- linear algebra
def linearise(p: VehicleParams) -> tuple[np.ndarray, np.ndarray]:
    """A = df/dx, B = df/du of the nominal `vehicle_step` at (0, 0), by CasADi AD."""
    x = ca.SX.sym("x", NX)
    u = ca.SX.sym("u")
    f = vehicle_step(x, u, p)
    jac = ca.Function("vehicle_linearisation", [x, u], [ca.jacobian(f, x), ca.jacobian(f, u)])
    A, B = jac(np.zeros(NX), 0.0)
    return np.array(A, dtype=float), np.array(B, dtype=float).reshape(NX, 1)


def dlqr(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray, tol: float = 1e-13,
         max_iter: int = 100000) -> tuple[np.ndarray, np.ndarray]:
    """DLQR by value iteration of the discrete Riccati equation; returns (K, P) with u = -K x.

    P = Q + A^T P A - A^T P B (R + B^T P B)^{-1} B^T P A,  K = (R + B^T P B)^{-1} B^T P A.
    """
    P = np.array(Q, dtype=float)
    for _ in range(max_iter):
        K = np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)
        P_next = Q + A.T @ P @ (A - B @ K)
        P_next = 0.5 * (P_next + P_next.T)
        if np.max(np.abs(P_next - P)) <= tol * max(1.0, np.max(np.abs(P))):
            P = P_next
            break
        P = P_next
    else:  # pragma: no cover - (A, B) stabilisable for every vehicle here
        raise RuntimeError("DLQR Riccati iteration did not converge")
    K = np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)
    return K, P


def dlyap(Ak: np.ndarray, W: np.ndarray) -> np.ndarray:
    """Solve Ak^T P Ak - P = -W (direct Kronecker solve, fine for n = 2)."""
    n = Ak.shape[0]
    M = np.kron(Ak.T, Ak.T) - np.eye(n * n)
    P = np.linalg.solve(M, -np.asarray(W, float).reshape(-1)).reshape(n, n)
    return 0.5 * (P + P.T)


def clyap(Ak: np.ndarray, W: np.ndarray) -> np.ndarray:
    """Solve Ak^T P + P Ak = -W (continuous-time Lyapunov; used only to compare with the thesis's P)."""
    n = Ak.shape[0]
    M = np.kron(np.eye(n), Ak.T) + np.kron(Ak.T, np.eye(n))
    P = np.linalg.solve(M, -np.asarray(W, float).reshape(-1)).reshape(n, n)
    return 0.5 * (P + P.T)


def sqrtm_spd(P: np.ndarray) -> np.ndarray:
    w, V = np.linalg.eigh(P)
    return (V * np.sqrt(w)) @ V.T


def n_a_from(alpha: float, gamma: float) -> int:
    """N_a = ceil(alpha / (1 - gamma)), Remark 3 (Assumption 7: 0 <= gamma < 1)."""
    if not (0.0 <= gamma < 1.0) or alpha < 0:
        raise ValueError(f"need alpha >= 0 and 0 <= gamma < 1, got alpha={alpha}, gamma={gamma}")
    return int(math.ceil(alpha / (1.0 - gamma) - 1e-12))


# --------------------------------------------------------------------------- terminal set checks
@dataclass(frozen=True)
class TerminalCheck:
    """Worst values found on Omega(eps) (each must be <= 0 for the level to be valid)."""

    eps: float
    input_excess: float  # max |K x| - u_max
    decrease_excess: float  # max [V(f(x,-Kx)) - V(x) + ||x||^2_{Q*}] / ||x||^2 (normalised)
    box_excess: float  # max(|s| - s_max, |v| - v_max)
    worst_decrease_x: np.ndarray = field(default_factory=lambda: np.zeros(NX))

    @property
    def ok(self) -> bool:
        return self.input_excess <= 0.0 and self.decrease_excess <= 1e-12 and self.box_excess <= 0.0


class _TerminalChecker:
    """Dense polar sampling + IPOPT multistart for the Assumption 6 bullets on Omega(eps)."""

    def __init__(self, p: VehicleParams, K: np.ndarray, P: np.ndarray, Qs: np.ndarray, n_radii: int = 120, n_angles: int = 720) -> None:
        self.p, self.K, self.P, self.Qs = p, K.reshape(1, NX), P, Qs
        self.Pih = np.linalg.inv(sqrtm_spd(P))  # x = eps r P^{-1/2} [cos th, sin th]
        r = np.linspace(0.0, 1.0, n_radii + 1)[1:]
        r = np.unique(np.concatenate([r, np.geomspace(1e-4, 1.0, 40)]))
        th = np.linspace(0.0, 2.0 * np.pi, n_angles, endpoint=False)
        R, TH = np.meshgrid(r, th, indexing="ij")
        self._unit = (self.Pih @ np.vstack([np.cos(TH).ravel(), np.sin(TH).ravel()])) * R.ravel()  # (2, n)
        # NLP: maximise the normalised decrease violation over (r, th), r in [1e-4, 1]
        z = ca.SX.sym("z", 2)
        e = ca.SX.sym("e")
        x = e * z[0] * ca.mtimes(ca.DM(self.Pih), ca.vertcat(ca.cos(z[1]), ca.sin(z[1])))
        g = self._decrease_expr(x) / ca.dot(x, x)
        self._nlp = ca.nlpsol("terminal_check", "ipopt", {"x": z, "p": e, "f": -g}, _IPOPT_QUIET)
        self._g = ca.Function("terminal_violation", [z, e], [g, x])

    def _decrease_expr(self, x):
        u = -ca.mtimes(ca.DM(self.K), x)
        xn = vehicle_step(x, u, self.p)
        P, Qs = ca.DM(self.P), ca.DM(self.Qs)
        return ca.bilin(P, xn, xn) - ca.bilin(P, x, x) + ca.bilin(Qs, x, x)

    def _decrease_np(self, X: np.ndarray) -> np.ndarray:
        """Normalised violation for columns of X (vectorised vehicle_step)."""
        u = -(self.K @ X).ravel()
        Xn = vehicle_step(X, u, self.p)  # numpy broadcasting over columns
        V = lambda Z: np.einsum("in,ij,jn->n", Z, self.P, Z)  # noqa: E731
        g = V(Xn) - V(X) + np.einsum("in,ij,jn->n", X, self.Qs, X)
        return g / np.einsum("in,in->n", X, X)

    def check(self, eps: float) -> TerminalCheck:
        p = self.p
        X = eps * self._unit
        # bullet 2 (input) and the box: exact maxima on the ellipse, and the samples
        Pinv = np.linalg.inv(self.P)
        u_exact = eps * math.sqrt(float((self.K @ Pinv @ self.K.T)[0, 0]))
        s_exact = eps * math.sqrt(Pinv[0, 0])
        v_exact = eps * math.sqrt(Pinv[1, 1])
        u_samp = float(np.max(np.abs(self.K @ X)))
        input_excess = max(u_exact, u_samp) - p.input_limit
        box_excess = max(max(s_exact, float(np.max(np.abs(X[0])))) - p.position_limit_m,
                         max(v_exact, float(np.max(np.abs(X[1])))) - p.velocity_limit_mps)
        # bullet 1 (decrease): samples, then IPOPT from the worst samples and a fixed fan
        g = self._decrease_np(X)
        order = np.argsort(-g)[:4]
        worst = float(g[order[0]])
        worst_x = X[:, order[0]].copy()
        starts = [(float(np.hypot(*np.linalg.solve(self.Pih, X[:, i])) / eps),
                   float(np.arctan2(*np.linalg.solve(self.Pih, X[:, i])[::-1]))) for i in order]
        starts += [(1.0, th) for th in np.linspace(0.0, 2 * np.pi, 8, endpoint=False)]
        for r0, th0 in starts:
            sol = self._nlp(x0=[min(max(r0, 1e-4), 1.0), th0], p=eps, lbx=[1e-4, -10.0], ubx=[1.0, 20.0])
            zz = np.array(sol["x"], float).ravel()
            gv, xv = self._g(zz, eps)
            gv = float(gv)
            if np.isfinite(gv) and gv > worst:
                worst, worst_x = gv, np.array(xv, float).ravel()
        return TerminalCheck(eps=eps, input_excess=input_excess, decrease_excess=worst, box_excess=box_excess, worst_decrease_x=worst_x)


# --------------------------------------------------------------------------- Lipschitz constant
def lipschitz_constant(p: VehicleParams, n_grid: int = 61) -> float:
    """L_f = max over X x U of the induced 2-norm of df/dx (Assumption 4; X x U is convex).

    Dense grid, then IPOPT from the best grid points; sigma_max of the 2x2 Jacobian in
    closed form, lambda_max(J^T J) = (|J|_F^2 + sqrt(|J|_F^4 - 4 det(J)^2)) / 2.
    """
    x = ca.SX.sym("x", NX)
    u = ca.SX.sym("u")
    J = ca.jacobian(vehicle_step(x, u, p), x)
    fro2 = ca.sumsqr(J)
    det = J[0, 0] * J[1, 1] - J[0, 1] * J[1, 0]
    sig = ca.sqrt(0.5 * (fro2 + ca.sqrt(ca.fmax(fro2**2 - 4 * det**2, 0.0))))
    fsig = ca.Function("jac_sigma_max", [x, u], [sig])
    lim = p.state_limits
    umax = p.input_limit
    grid_s = np.linspace(-lim[0], lim[0], n_grid)
    grid_v = np.linspace(-lim[1], lim[1], n_grid)
    grid_u = np.linspace(-umax, umax, 5)
    best, best_z = -np.inf, np.zeros(3)
    for s in grid_s[:: max(1, n_grid // 6)]:
        for v in grid_v:
            for uu in grid_u:
                val = float(fsig([s, v], uu))
                if val > best:
                    best, best_z = val, np.array([s, v, uu])
    z = ca.vertcat(x, u)
    solver = ca.nlpsol("lipschitz", "ipopt", {"x": z, "f": -sig}, _IPOPT_QUIET)
    lbx = [-lim[0], -lim[1], -umax]
    ubx = [lim[0], lim[1], umax]
    for z0 in (best_z, np.array([0.0, 0.3, 0.0]), np.array([0.0, -0.3, 0.0])):
        sol = solver(x0=z0, lbx=lbx, ubx=ubx)
        val = -float(sol["f"])
        if np.isfinite(val) and val > best:
            best = val
    return float(best)


# --------------------------------------------------------------------------- the design
@dataclass(frozen=True, eq=False)
class VehicleDesign:
    """Terminal ingredients and theorem quantities of one vehicle. u = -K x."""

    params: VehicleParams
    Q: np.ndarray  # (2, 2)
    R: np.ndarray  # (1, 1)
    A: np.ndarray  # (2, 2) linearisation (3.5)
    B: np.ndarray  # (2, 1)
    K: np.ndarray  # (1, 2) DLQR gain, u = -K x
    P: np.ndarray  # (2, 2) terminal penalty, Assumption 6 (with lyapunov_margin)
    Q_star: np.ndarray  # Q + K^T R K
    lyapunov_margin: float  # kappa in (A-BK)^T P (A-BK) - P = -kappa Q*
    eps: float  # terminal level: Omega(eps) = {x^T P x <= eps^2}
    eps_limits: dict  # levels at which each requirement alone binds: "input", "box", "decrease"
    eps_check: TerminalCheck  # the verified check at eps
    c: float  # largest ball in X (c_i)
    lipschitz: float  # L_f on X x U
    rho: float  # sup ||w||
    horizon_steps: int  # N_p used for the theorem quantities
    beta_lower: float  # 2 lambda_max(P)^{3/2} rho / (eps lambda_min(Q*))
    beta_upper: float  # lambda_max(P^1/2) / (lambda_max(P^1/2) + lambda_min(Q*^1/2))
    omega_star_level: float  # (1 + lambda_min(Q*)/lambda_max(P)) beta_lower eps^2
    xi_interval: tuple[float, float]  # (3.21a)
    zeta_lower: float  # (3.21b)
    fused_xi_interval: tuple[float, float]  # Remark 7, lower bound solved for xi (it appears on both sides)

    @property
    def input_limit(self) -> float:
        return self.params.input_limit

    @property
    def beta_interval_empty(self) -> bool:
        return self.beta_lower > self.beta_upper

    @property
    def xi_interval_empty(self) -> bool:
        return self.xi_interval[0] > self.xi_interval[1]

    @property
    def lambda_min_sqrt_P(self) -> float:
        """lambda_min(P^{1/2}), used by the fused constraint (Remark 7)."""
        return float(math.sqrt(np.linalg.eigvalsh(self.P)[0]))

    def feedback(self, x: np.ndarray) -> float:
        """u = -K x clipped to U."""
        u = -float((self.K @ np.asarray(x, float).reshape(NX))[0])
        return float(np.clip(u, -self.input_limit, self.input_limit))

    def V(self, x: np.ndarray) -> float:
        x = np.asarray(x, float).reshape(NX)
        return float(x @ self.P @ x)

    def in_terminal(self, x: np.ndarray) -> bool:
        """(3.12): x^T P x <= eps^2."""
        return self.V(x) <= self.eps**2

    def in_omega_star(self, x: np.ndarray) -> bool:
        """Theorem 2's Omega_i* with beta_i at its lower bound."""
        return self.V(x) <= self.omega_star_level

    def summary(self) -> dict:
        """Plain-float summary for docs / metrics."""
        return {
            "K": self.K.ravel().tolist(),
            "P": self.P.tolist(),
            "lyapunov_margin": self.lyapunov_margin,
            "eps": self.eps,
            "eps_limits": dict(self.eps_limits),
            "c": self.c,
            "lipschitz": self.lipschitz,
            "rho": self.rho,
            "u_max": self.input_limit,
            "beta_lower": self.beta_lower,
            "beta_upper": self.beta_upper,
            "beta_interval_empty": self.beta_interval_empty,
            "omega_star_level": self.omega_star_level,
            "xi_interval": list(self.xi_interval),
            "zeta_lower": self.zeta_lower,
            "fused_xi_interval": list(self.fused_xi_interval),
        }


def _largest_valid_eps(checker: _TerminalChecker, hi: float, rel_tol: float = 1e-4) -> tuple[float, TerminalCheck, float]:
    """Bisection for the largest eps in (0, hi] with checker.check(eps).ok; returns (eps, check, decrease-only limit)."""
    chk = checker.check(hi)
    if chk.ok:
        return hi, chk, math.inf if chk.decrease_excess <= 1e-12 else hi
    lo = 0.0
    lo_chk: TerminalCheck | None = None
    # the decrease bullet is the only non-analytic one; `hi` already meets input and box
    h = hi
    while h - lo > rel_tol * hi:
        mid = 0.5 * (lo + h)
        c = checker.check(mid)
        if c.ok:
            lo, lo_chk = mid, c
        else:
            h = mid
        if h < 1e-6:
            break
    if lo_chk is None:
        lo_chk = checker.check(max(lo, 1e-9))
    return lo, lo_chk, lo


def design_vehicle(
    params: VehicleParams,
    Q: np.ndarray | None = None,
    R: float | np.ndarray = 1.0,
    rho: float = 0.0015,
    K: np.ndarray | None = None,
    lyapunov_margin: float = 1.001,
    horizon_steps: int = 10,
    zeta: float = 0.25,
    xi: float = 0.91,
    eps_override: float | None = None,
) -> VehicleDesign:
    """Design K, P, eps and the theorem quantities for one vehicle (see the module docstring).

    Q defaults to 1.1 I and R to 1 (section 3.5.1). `rho` is sup |w| (the disturbance acts
    on v only, so rho = its amplitude). `K` overrides the DLQR gain (u = -K x).
    `eps_override` skips the search (the level is still checked and `eps_check` reports it).
    zeta/xi are not used by the design itself; they are accepted for symmetry with the
    controller config.
    """
    del zeta, xi
    Q = 1.1 * np.eye(NX) if Q is None else np.asarray(Q, float).reshape(NX, NX)
    Rm = np.asarray(R, float).reshape(1, 1)
    if lyapunov_margin < 1.0:
        raise ValueError("lyapunov_margin must be >= 1 (Assumption 6 needs at least Q*)")
    A, B = linearise(params)
    if K is None:
        K, _ = dlqr(A, B, Q, Rm)
    K = np.asarray(K, float).reshape(1, NX)
    Ak = A - B @ K
    if np.max(np.abs(np.linalg.eigvals(Ak))) >= 1.0:
        raise ValueError(f"A - B K is not Schur stable for K = {K}")
    Qs = Q + K.T @ Rm @ K
    P = dlyap(Ak, lyapunov_margin * Qs)
    checker = _TerminalChecker(params, K, P, Qs)
    Pinv = np.linalg.inv(P)
    eps_input = params.input_limit / math.sqrt(float((K @ Pinv @ K.T)[0, 0]))
    eps_box = min(params.position_limit_m / math.sqrt(Pinv[0, 0]), params.velocity_limit_mps / math.sqrt(Pinv[1, 1]))
    hi = min(eps_input, eps_box) * (1.0 - 1e-9)
    if eps_override is None:
        eps, chk, eps_dec = _largest_valid_eps(checker, hi)
    else:
        eps = float(eps_override)
        chk = checker.check(eps)
        eps_dec = math.nan
    c = float(min(params.position_limit_m, params.velocity_limit_mps))
    L = lipschitz_constant(params)
    N = int(horizon_steps)
    lam_P = np.linalg.eigvalsh(P)
    lam_Qs = np.linalg.eigvalsh(Qs)
    lmaxP, lminQs = float(lam_P[-1]), float(lam_Qs[0])
    sqrt_lmaxP = math.sqrt(lmaxP)
    beta_upper = sqrt_lmaxP / (sqrt_lmaxP + math.sqrt(lminQs))
    beta_lower = 2.0 * lmaxP**1.5 * rho / (eps * lminQs) if eps > 0 else math.inf
    omega_star = (1.0 + lminQs / lmaxP) * beta_lower * eps**2
    xi_lo = beta_upper  # same expression as (3.21a)'s lower bound
    xi_hi = 1.0 - rho * sqrt_lmaxP * L ** (N - 1) / eps if eps > 0 else -math.inf
    zeta_lo = N * rho * L ** (N - 1) / c
    # Remark 7: N lmax(P^1/2) L^{N-1} rho / (xi eps + xi c lmax(P^1/2)) <= xi  <=>  xi^2 >= that numerator / (eps + c lmax(P^1/2))
    fused_lo = math.sqrt(N * sqrt_lmaxP * L ** (N - 1) * rho / (eps + c * sqrt_lmaxP)) if eps > 0 else math.inf
    fused_hi = xi_hi
    return VehicleDesign(
        params=params,
        Q=Q,
        R=Rm,
        A=A,
        B=B,
        K=K,
        P=P,
        Q_star=Qs,
        lyapunov_margin=float(lyapunov_margin),
        eps=float(eps),
        eps_limits={"input": float(eps_input), "box": float(eps_box), "decrease": float(eps_dec)},
        eps_check=chk,
        c=c,
        lipschitz=L,
        rho=float(rho),
        horizon_steps=N,
        beta_lower=float(beta_lower),
        beta_upper=float(beta_upper),
        omega_star_level=float(omega_star),
        xi_interval=(float(xi_lo), float(xi_hi)),
        zeta_lower=float(zeta_lo),
        fused_xi_interval=(float(fused_lo), float(fused_hi)),
    )


__all__ = [
    "TerminalCheck",
    "VehicleDesign",
    "clyap",
    "design_vehicle",
    "dlqr",
    "dlyap",
    "linearise",
    "lipschitz_constant",
    "n_a_from",
    "sqrtm_spd",
]
