"""Region of attraction of the first hard problem P_i (Assumption 8), per vehicle and constraint type.

X_N = {x_0 in X : P_i is feasible from x(k) = x_0}. Feasibility of P_i does not depend on
its cost, so neither on the neighbour sequences (they enter the cost only; Remark 5 sets
them to zero at k = 0 anyway). It is decided by a *phase-1* NLP, built once per
(vehicle, constraint type) with x_0 as its parameter:

    min_{u, tau}  tau     s.t.  g_m(x_0, u) / b_m^2 - 1 <= tau,  |u_n| <= u_max,

where g_m(x_0, u) are the squared state norms of the nominal rollout (3.3) and b_m the
bounds of the robustness constraint. The phase-1 NLP is always feasible, so IPOPT
converges from any x_0; P_i is feasible iff the optimum is <= 0 (accepted: <= `FEASIBLE_TOL`,
re-evaluated on the returned inputs). This is more robust than reading feasibility off a failed hard
solve (IPOPT's "infeasible problem detected" is a local verdict and can also be a
non-convergence). `hard_feasible` re-solves the hard NLP itself for cross-checks.

Constraint types (`kind`), n = prediction step, N = N_p:

* ``"shrinking"`` -- (1.6d), read in discrete time: s - t = n T_c and T = N T_c, so
  ||x_n||_P <= (T alpha / (s - t)) eps becomes ||x_n||_P <= (N alpha / n) eps for
  n = 1..N (n = 0 is unconstrained: the bound is infinite, and x(k|k) is measured). At
  n = N it is the tightened terminal constraint ||x_N||_P <= alpha eps; earlier the bound
  grows as N/n. (1.6) has no other state constraint; none is added. We use alpha = xi,
  so all three types share the same tightened terminal level and differ only on the path.
* ``"proposed"`` -- section 3.3.1, exactly the controller's: ||x_n|| <= (1 - n zeta/N) c
  for n = 1..N-1 and ||x_N||_P <= xi eps (agents.vehicle_mpc).
* ``"fused"`` -- Remark 7, exactly the controller's: ||x_n||_P <= Xi(xi, n), n = 1..N.
* ``"untightened"`` -- the standard DMPC's: ||x_n|| <= c for n = 1..N-1 and ||x_N||_P <= eps
  (not plotted; used by the campaign for the ``untightened`` constraint);
* ``"terminal"`` -- ||x_N||_P <= eps only (the ``terminal-only`` constraint; not plotted).

`region_kind` maps a value of the fleet's ``constraint`` axis to its region kind. The bounds
of every kind but "shrinking" come from `VehicleMpc.state_bounds`, the controller's own
code, so the region is the controller's region.
"""

from __future__ import annotations

import hashlib
import pickle
from dataclasses import dataclass
from types import SimpleNamespace
from typing import Literal

import casadi as ca
import numpy as np

from rrmpc.agents.fleet_design import VehicleDesign
from rrmpc.agents.ipopt import ipopt_options
from rrmpc.agents.vehicle_mpc import VehicleMpc, VehicleMpcConfig
from rrmpc.models.fleet import NX, VehicleParams, vehicle_step

RegionKind = Literal["shrinking", "proposed", "fused", "untightened", "terminal"]
KINDS: tuple[RegionKind, ...] = ("shrinking", "proposed", "fused")
#: The controller's constraint (the fleet's ``constraint`` axis) of each region kind but "shrinking".
_CONSTRAINT_OF_KIND = {"proposed": "robust", "fused": "fused", "untightened": "untightened",
                       "terminal": "terminal-only"}
KIND_LABELS = {
    "shrinking": "(1.6d) shrinking terminal",
    "proposed": "3.3.1 state + terminal (proposed)",
    "fused": "Remark 7 fused",
}
FEASIBLE_TOL = 1e-7  # largest relative violation of a squared bound accepted as feasible


def region_kind(constraint: str) -> RegionKind:
    """The region kind of a value of the fleet's ``constraint`` axis.

    Parameters
    ----------
    constraint : str
        robust, fused, untightened or terminal-only.

    Returns
    -------
    RegionKind
        "proposed", "fused", "untightened" or "terminal".
    """
    for kind, c in _CONSTRAINT_OF_KIND.items():
        if c == constraint:
            return kind  # type: ignore[return-value]
    raise ValueError(f"unknown constraint {constraint!r}")


def constraint_bounds(kind: RegionKind, design: VehicleDesign, horizon_steps: int, zeta: float, xi: float,
                      alpha: float | None = None) -> list[tuple[int, str, float]]:
    """[(n, "ball" | "P", bound)] of the robustness constraint `kind` (see the module docstring)."""
    N = int(horizon_steps)
    if kind == "shrinking":
        a = xi if alpha is None else float(alpha)
        return [(n, "P", N * a * design.eps / n) for n in range(1, N + 1)]
    if kind not in _CONSTRAINT_OF_KIND:
        raise ValueError(f"kind must be one of shrinking, {', '.join(_CONSTRAINT_OF_KIND)}, got {kind!r}")
    cfg = VehicleMpcConfig(horizon_steps=N, zeta=zeta, xi=xi, constraint=_CONSTRAINT_OF_KIND[kind])  # type: ignore[arg-type]
    return VehicleMpc.state_bounds(SimpleNamespace(config=cfg, design=design, N=N))  # type: ignore[arg-type]


@dataclass(frozen=True)
class RegionGrid:
    """Feasibility of P_i on an (s, v) grid: feasible[a, b] at (s_grid[a], v_grid[b])."""

    kind: RegionKind
    s_grid: np.ndarray
    v_grid: np.ndarray
    feasible: np.ndarray  # bool (n_s, n_v)

    @property
    def fraction(self) -> float:
        return float(self.feasible.mean())

    def area(self, box_area: float) -> float:
        """Area estimate [m * m/s]: the feasible fraction of the grid times the area of X."""
        return self.fraction * box_area


_FEASIBILITY: dict[bytes, FirstProblemFeasibility] = {}


def first_problem_feasibility(params: VehicleParams, design: VehicleDesign, kind: RegionKind, horizon_steps: int,
                              zeta: float, xi: float) -> FirstProblemFeasibility:
    """`FirstProblemFeasibility` of these inputs, built once per process (x_0 is its parameter).

    The run's theory checks ask it once per agent (`rrmpc.agents.theory.run_findings`); agents
    of the same design share it.

    Parameters
    ----------
    params : VehicleParams
        The vehicle.
    design : VehicleDesign
        Its terminal ingredients.
    kind : RegionKind
        The constraint type of P_i.
    horizon_steps : int
        N_p.
    zeta, xi : float
        The tightening.

    Returns
    -------
    FirstProblemFeasibility
        The phase-1 NLP (each call of `FirstProblemFeasibility.violation` solves it afresh).
    """
    key = hashlib.sha256(pickle.dumps((params, design, kind, int(horizon_steps), float(zeta), float(xi)),
                                      protocol=5)).digest()
    found = _FEASIBILITY.get(key)
    if found is None:
        found = _FEASIBILITY[key] = FirstProblemFeasibility(params, design, kind, horizon_steps, zeta, xi)
    return found


class FirstProblemFeasibility:
    """Phase-1 NLP of P_i for one vehicle and one constraint type, built once, x_0 as parameter."""

    def __init__(self, params: VehicleParams, design: VehicleDesign, kind: RegionKind, horizon_steps: int = 10,
                 zeta: float = 0.25, xi: float = 0.91, alpha: float | None = None) -> None:
        self.params, self.design, self.kind = params, design, kind
        self.N = N = int(horizon_steps)
        self.bounds = constraint_bounds(kind, design, N, zeta, xi, alpha)
        x0 = ca.SX.sym("x0", NX)
        U = ca.SX.sym("u", N)
        X = [x0]
        for n in range(N):
            X.append(vehicle_step(X[-1], U[n], params))
        P = ca.DM(design.P)
        g = ca.vertcat(*[(ca.dot(X[n], X[n]) if k == "ball" else ca.bilin(P, X[n], X[n])) for n, k, _ in self.bounds])
        self.b2 = np.array([b * b for _, _, b in self.bounds], float)
        m = len(self.bounds)
        tau = ca.SX.sym("tau")
        scale = 1.0 / np.maximum(self.b2, 1e-12)  # relative violations
        # min tau s.t. g_m / b_m^2 - 1 <= tau: the largest relative violation, minimised
        opts = ipopt_options(150, 1e-9, **{"ipopt.mu_strategy": "adaptive"})
        self._phase1 = ca.nlpsol(f"roa_phase1_{kind}", "ipopt",
                                 {"x": ca.vertcat(U, tau), "p": x0, "f": tau, "g": ca.DM(scale) * g - tau}, opts)
        self._scale = scale
        self._lbx = np.concatenate([np.full(N, -params.input_limit), [-1.0]])
        self._ubx = np.concatenate([np.full(N, params.input_limit), [np.inf]])
        self._ubg = np.ones(m)
        self._g = ca.Function("roa_g", [x0, U], [g])
        # the hard problem itself (cost of P_i with zero neighbour sequences), for cross-checks
        Q = ca.DM(np.diag([1.1, 1.1]))
        obj = sum(ca.bilin(Q, X[n], X[n]) + U[n] ** 2 for n in range(N)) + ca.bilin(P, X[N], X[N])
        self._hard = ca.nlpsol(f"roa_hard_{kind}", "ipopt", {"x": U, "p": x0, "f": obj, "g": g},
                               ipopt_options(200, 1e-8, **{"ipopt.mu_strategy": "monotone"}))

    def _guess(self, x0: np.ndarray) -> np.ndarray:
        u = np.zeros(self.N)
        x = np.asarray(x0, float).copy()
        for n in range(self.N):
            u[n] = self.design.feedback(x)
            x = vehicle_step(x, u[n], self.params)
        return u

    def violation(self, x0: np.ndarray) -> float:
        """Phase-1 result: the smallest achievable largest relative violation of the robustness
        constraint, max_m (g_m / b_m^2 - 1), floored at 0 (0 = P_i feasible). The clipped LQR
        rollout is tried first: when it already satisfies every bound no NLP is needed."""
        x0 = np.asarray(x0, float).reshape(NX)
        u0 = self._guess(x0)
        g0 = self._scale * np.array(self._g(x0, u0), float).ravel() - 1.0
        if float(np.max(g0)) <= 0.0:
            return 0.0
        sol = self._phase1(x0=np.concatenate([u0, [float(np.max(g0))]]), p=x0, lbx=self._lbx, ubx=self._ubx,
                           lbg=-np.inf, ubg=self._ubg)
        w = np.array(sol["x"], float).ravel()
        u = np.clip(w[: self.N], -self.params.input_limit, self.params.input_limit)
        # judge the returned inputs themselves, not IPOPT's auxiliary variable
        g = self._scale * np.array(self._g(x0, u), float).ravel() - 1.0
        return float(max(np.max(g), 0.0))

    def feasible(self, x0: np.ndarray) -> bool:
        v = self.violation(x0)
        return bool(np.isfinite(v) and v <= FEASIBLE_TOL)

    def hard_feasible(self, x0: np.ndarray) -> bool:
        """IPOPT success on the hard NLP (the definition the controller uses)."""
        x0 = np.asarray(x0, float).reshape(NX)
        self._hard(x0=self._guess(x0), p=x0, lbx=-self.params.input_limit, ubx=self.params.input_limit,
                         lbg=-np.inf, ubg=self.b2)
        st = self._hard.stats()
        return bool(st.get("success", False)) and st.get("return_status") in ("Solve_Succeeded",
                                                                              "Solved_To_Acceptable_Level")

    def grid(self, n_s: int = 41, n_v: int = 41) -> RegionGrid:
        """Feasibility on a symmetric grid over X. f(-x, -u) = -f(x, u) (the drag v|v| is odd)
        and every bound is symmetric, so X_N = -X_N: only half of the grid is solved."""
        lim = self.params.state_limits
        s_grid = np.linspace(-lim[0], lim[0], n_s)
        v_grid = np.linspace(-lim[1], lim[1], n_v)
        feas = np.zeros((n_s, n_v), dtype=bool)
        done = np.zeros((n_s, n_v), dtype=bool)
        for a in range(n_s):
            for b in range(n_v):
                if done[a, b]:
                    continue
                feas[a, b] = feas[n_s - 1 - a, n_v - 1 - b] = self.feasible(np.array([s_grid[a], v_grid[b]]))
                done[a, b] = done[n_s - 1 - a, n_v - 1 - b] = True
        return RegionGrid(self.kind, s_grid, v_grid, feas)


def box_area(params: VehicleParams) -> float:
    """Area of X = [-s_max, s_max] x [-v_max, v_max] in m * m/s."""
    return 4.0 * params.position_limit_m * params.velocity_limit_mps


def sample_in_region(region: RegionGrid, rng: np.random.Generator, checker: FirstProblemFeasibility | None = None,
                     tries: int = 50) -> np.ndarray:
    """A random initial state in the region: a feasible grid cell, jittered inside it, and
    (with `checker`) re-verified; falls back to the cell's grid point."""
    cells = np.argwhere(region.feasible)
    if cells.size == 0:
        raise ValueError(f"the {region.kind} region is empty")
    ds = (region.s_grid[1] - region.s_grid[0]) if region.s_grid.size > 1 else 0.0
    dv = (region.v_grid[1] - region.v_grid[0]) if region.v_grid.size > 1 else 0.0
    for _ in range(tries):
        a, b = cells[rng.integers(len(cells))]
        x = np.array([region.s_grid[a] + rng.uniform(-0.5, 0.5) * ds, region.v_grid[b] + rng.uniform(-0.5, 0.5) * dv])
        lim = np.array([region.s_grid[-1], region.v_grid[-1]])
        x = np.round(np.clip(x, -lim, lim), 4)  # jitter of a boundary cell stays inside X
        if checker is None or checker.feasible(x):
            return x
    a, b = cells[rng.integers(len(cells))]
    return np.array([region.s_grid[a], region.v_grid[b]])


__all__ = ["FEASIBLE_TOL", "KINDS", "KIND_LABELS", "FirstProblemFeasibility", "RegionGrid", "RegionKind", "box_area",
           "constraint_bounds", "sample_in_region"]
