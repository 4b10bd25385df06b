"""Problem P_i of section 3.3.1 (one vehicle of the fleet) as a CasADi/IPOPT NLP, built once and re-solved.

Decision: u(k_n|k), n = 0..N_p-1 (single shooting: the nominal prediction (3.3),
x_{n+1} = vehicle_step(x_n, u_n) with w = 0, is rolled out symbolically; two states and
ten inputs keep the NLP tiny and the drag nonlinearity is mild). Parameters:
x_i(k), the assumed neighbour sequences x_j^a(k_n|k), n = 0..N_p-1, stacked in
`max_neighbours` slots of (N_p, 2), and one coupling weight per slot (Q_ji = w_j I; an
unused slot has weight 0), so one NLP serves any neighbour set.

Cost (3.3.1):
    J = sum_{n=0}^{N_p-1} ||x_n||^2_Q + ||u_n||^2_R + sum_j ||x_n - x_j^a(n)||^2_{Q_ji} + ||x_N||^2_P.

Input bound |u_n| <= u_max as variable bounds. Constraint kinds (`constraint`, the values of
the fleet's ``constraint`` axis, `rrmpc.scenario.fleet.FLEET_SPACE`), in squared forms that
IPOPT likes:

* ``"robust"`` (section 3.3.1) -- tightened state constraint ||x_n||^2 <= ((1 - n zeta/N_p) c)^2
  for n = 1..N_p-1 (not n = 0: x(k|k) is measured, and x_3(0), x_4(0) of section 3.5.1 have
  ||x|| > c = 1.5, docs/contracts.md section 6) and tightened terminal x_N^T P x_N <= (xi eps)^2;
* ``"fused"`` (Remark 7) -- x_n^T P x_n <= Xi(xi, n)^2,
  Xi = (1 - n/N_p) c xi lambda_min(P^{1/2}) + (n/N_p) xi eps, n = 1..N_p;
* ``"untightened"`` (the standard DMPC of section 3.5.2) -- the same state and terminal
  constraints as ``"robust"`` without the tightening (zeta = 0, xi = 1): ||x_n|| <= c for
  n = 1..N_p-1 and x_N^T P x_N <= eps^2;
* ``"terminal-only"`` -- x_N^T P x_N <= eps^2 only, no state constraint.

Failures never raise. Fallback chain: (1) the soft NLP (the same constraints relaxed by
nonnegative slacks under an exact L1 penalty; always feasible), (2) the previous input
sequence shifted by the steps elapsed, its tail filled with u = -K x of the nominal
rollout, (3) u = -K x clipped to U. `MpcResult.status` says which one was used; a failed
hard NLP is `hard_infeasible`.

Warm start: the shifted previous solution (tail: -K x on the nominal rollout from the new
x(k)). Determinism: IPOPT with MUMPS and fixed options, no timing-based options.

Solver path: `VehicleMpcConfig.solver` (agents.solvers.SolverSettings), IPOPT by default;
the non-default paths solve u in units of u_max. `MpcResult.solver_path` says what solved
the hard NLP.
"""

from __future__ import annotations

import ctypes
import hashlib
import math
import pickle
import time
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Literal

import casadi as ca
import numpy as np

from rrmpc.agents.fleet_design import VehicleDesign
from rrmpc.agents.ipopt import ipopt_options
from rrmpc.agents.numeric_call import NumericFunction
from rrmpc.agents.solvers import NlpSolver, Scaling, SolverSettings, build_solver
from rrmpc.models.fleet import NX, VehicleParams, vehicle_step
from rrmpc.scenario.fleet import FLEET_METHODS, FLEET_SPACE

Constraint = Literal["robust", "fused", "untightened", "terminal-only"]
NeighbourPolicy = Literal["lengthened", "zeros"]
DualMode = Literal["rechecked", "latched", "off"]
MpcStatus = Literal["optimal", "soft", "shifted", "feedback_fallback"]
METHODS = FLEET_METHODS
CONSTRAINTS: tuple[str, ...] = tuple(FLEET_SPACE.axis("constraint").values)
NEIGHBOUR_POLICIES: tuple[str, ...] = tuple(FLEET_SPACE.axis("neighbour_sequences").values)
DUAL_MODES: tuple[str, ...] = tuple(FLEET_SPACE.axis("dual_mode").values)


@dataclass(frozen=True)
class VehicleMpcConfig:
    """Controller configuration of one vehicle (defaults: section 3.5.1 and the `proposed` method)."""

    horizon_steps: int = 10  # N_p
    q_diag: tuple[float, float] = (1.1, 1.1)  # Q_i
    r: float = 1.0  # R_i
    zeta: float = 0.25  # zeta_i of the tightened state constraint
    xi: float = 0.91  # xi_i of the tightened terminal constraint
    constraint: Constraint = "robust"
    dual_mode: DualMode = "rechecked"  # (3.12)-(3.13): Algorithm 2 re-checks (3.12) at every step
    neighbour_policy: NeighbourPolicy = "lengthened"  # (3.10)-(3.11) vs zeros under DoS
    n_a: int = 0  # N_a: lengthening steps of (3.9)
    coupling: float | Mapping[int, float] = 0.022  # Q_ji = w I; a float applies to every neighbour
    max_neighbours: int | None = None  # NLP slots; None: len(neighbours) (at least 1)
    soft_penalty: float = 1.0e4  # L1 weight on every slack of the soft NLP
    soft_first_after_infeasible: bool = True  # early recovery: after a failed hard NLP, the soft NLP first
    soft_first_slack_tolerance: float = 1.0e-4  # slack (squared-norm units) that marks the hard NLP infeasible
    max_iter: int = 200  # IPOPT iterations, hard NLP
    soft_max_iter: int = 400
    tol: float = 1.0e-8
    method: str = ""  # label only (config_for_method fills it)
    solver: SolverSettings = SolverSettings()  # solver path (agents.solvers); default IPOPT, as above

    def __post_init__(self) -> None:
        if self.horizon_steps < 1:
            raise ValueError("horizon_steps must be >= 1")
        if self.constraint not in CONSTRAINTS:
            raise ValueError(f"constraint must be one of {', '.join(CONSTRAINTS)}, got {self.constraint!r}")
        if self.neighbour_policy not in NEIGHBOUR_POLICIES:
            raise ValueError(f"neighbour_policy must be one of {', '.join(NEIGHBOUR_POLICIES)}, "
                             f"got {self.neighbour_policy!r}")
        if self.dual_mode not in DUAL_MODES:
            raise ValueError(f"dual_mode must be one of {', '.join(DUAL_MODES)}, got {self.dual_mode!r}")
        if int(self.n_a) != self.n_a or self.n_a < 0:
            raise ValueError(f"n_a must be a nonnegative integer, got {self.n_a!r}")
        if len(self.q_diag) != NX or min(self.q_diag) <= 0 or self.r < 0:
            raise ValueError("q_diag must be 2 positive numbers and r >= 0")
        if not (0.0 <= self.zeta < 1.0) or not (0.0 < self.xi <= 1.0):
            raise ValueError("need 0 <= zeta < 1 and 0 < xi <= 1")

    def coupling_weight(self, j: int) -> float:
        if isinstance(self.coupling, Mapping):
            return float(self.coupling.get(j, 0.0))
        return float(self.coupling)

    @property
    def Q(self) -> np.ndarray:
        return np.diag(np.array(self.q_diag, float))


def config_for_composition(composition: Mapping[str, str], n_a: int, coupling: float | Mapping[int, float] = 0.022,
                           method: str = "", **overrides: Any) -> VehicleMpcConfig:
    """The controller configuration of a point of the fleet's design space (`FLEET_SPACE`).

    Parameters
    ----------
    composition : mapping of str to str
        ``{axis: value}``: ``constraint`` (robust (3.3.1) | fused (Remark 7) | untightened |
        terminal-only), ``neighbour_sequences`` (lengthened (3.9)-(3.11) | zeros),
        ``dual_mode`` (rechecked (Algorithm 2) | latched | off); other axes (the actuator)
        are not the controller's and are ignored.
    n_a : int
        N_a of (3.9); the sequences are lengthened only with ``lengthened`` (else N_a = 0).
    coupling : float or mapping of int to float
        Q_ji = w I (one w for every neighbour, or per neighbour j).
    method : str
        A label only (the preset's name).
    **overrides : Any
        Other `VehicleMpcConfig` fields (horizon, weights, zeta, xi, ...).

    Returns
    -------
    VehicleMpcConfig
        The configuration.
    """
    lengthened = composition["neighbour_sequences"] == "lengthened"
    kw: dict[str, Any] = dict(constraint=composition["constraint"], neighbour_policy=composition["neighbour_sequences"],
                              dual_mode=composition["dual_mode"], n_a=int(n_a) if lengthened else 0,
                              coupling=coupling, method=method)
    kw.update(overrides)
    return VehicleMpcConfig(**kw)


def config_for_method(method: str, n_a: int, coupling: float | Mapping[int, float] = 0.022,
                      **overrides: Any) -> VehicleMpcConfig:
    """`config_for_composition` of the preset `method` (the presets of `FLEET_SPACE`, e.g.
    proposed = robust constraint, lengthened sequences, dual mode re-checked; standard =
    untightened constraints, zero sequences, no dual mode)."""
    if method not in FLEET_SPACE.presets:
        raise ValueError(f"unknown fleet method {method!r}; expected one of {', '.join(METHODS)}")
    return config_for_composition(FLEET_SPACE.presets[method], n_a, coupling, method=method, **overrides)


@dataclass(frozen=True)
class MpcResult:
    """One solve of P_i. Arrays are float64 numpy copies."""

    inputs: np.ndarray  # (N_p,) u(k_n|k), inside U
    predicted_states: np.ndarray  # (N_p+1, 2) nominal (3.3) from x(k)
    status: MpcStatus
    hard_infeasible: bool
    hard_return_status: str
    iterations: int  # IPOPT iterations, hard + soft
    cost: float  # objective of the NLP used (nan for shifted / feedback fallback)
    solve_time_s: float  # wall clock, diagnostic only
    solver_path: str = "ipopt"  # what solved the hard NLP: "ipopt", "ipopt-compiled", "sqp", "sqp->ipopt" (fallback)


def _solver_options(max_iter: int, tol: float) -> dict:
    return ipopt_options(max_iter, tol, **{"ipopt.mu_strategy": "monotone"})


@dataclass
class _Nlp:
    solver: NlpSolver
    lbx: np.ndarray
    ubx: np.ndarray
    lbg: np.ndarray
    ubg: np.ndarray
    n_slack: int


#: NLPs built ahead of their use (`prebuild`), by `nlp_key`: each is taken by the first
#: `VehicleMpc` of its inputs, once, so no two controllers of a process share one.
_PREBUILT: dict[bytes, tuple[Any, ...]] = {}


def nlp_key(params: VehicleParams, design: VehicleDesign, config: VehicleMpcConfig, n_slots: int) -> bytes | None:
    """The digest of everything P_i's NLP is built from (None: the inputs do not pickle).

    Parameters
    ----------
    params : VehicleParams
        The vehicle.
    design : VehicleDesign
        Its terminal ingredients.
    config : VehicleMpcConfig
        The method's configuration.
    n_slots : int
        Neighbour sequence slots.

    Returns
    -------
    bytes or None
        SHA-256 of the pickled inputs (bit-exact for floats and arrays).
    """
    try:
        return hashlib.sha256(pickle.dumps((params, design, config, max(1, int(n_slots))), protocol=5)).digest()
    except (pickle.PicklingError, TypeError, AttributeError):
        return None


def prebuild(params: VehicleParams, design: VehicleDesign, config: VehicleMpcConfig, n_slots: int) -> bool:
    """Build P_i's NLP now, for the first `VehicleMpc` of these inputs in this process (or a fork of it).

    A process that forks the vehicle controllers (the run's zygote) builds each distinct NLP
    once; each forked controller then takes its own copy instead of building it. The NLP is
    the very one `VehicleMpc` builds from the same inputs (`nlp_key`).

    Parameters
    ----------
    params : VehicleParams
        The vehicle.
    design : VehicleDesign
        Its terminal ingredients.
    config : VehicleMpcConfig
        The method's configuration.
    n_slots : int
        Neighbour sequence slots.

    Returns
    -------
    bool
        Whether it was built (False: already there, or inputs that do not pickle).
    """
    key = nlp_key(params, design, config, n_slots)
    if key is None or key in _PREBUILT:
        return False
    mpc = VehicleMpc(params, design, config, n_slots)
    _PREBUILT[key] = (mpc._rollout, mpc._cost, mpc._hard, mpc._soft)
    return True


def release_prebuilt() -> int:
    """Drop the prebuilt NLPs this process did not take, and give their memory back.

    A role forked from the zygote inherits every NLP the zygote built for the run (one per
    distinct vehicle) and takes at most its own; the others' pages stay in its resident set
    as long as they are mapped. So once the role has built its node: drop them (their
    references go with the table: no collection, which would write to, and so copy, every
    object the role shares with the zygote) and have glibc return the freed heap pages to the
    system (``malloc_trim``; elsewhere nothing more).

    Returns
    -------
    int
        How many NLPs were dropped.
    """
    dropped = len(_PREBUILT)
    _PREBUILT.clear()
    try:
        ctypes.CDLL(None).malloc_trim(0)
    except (OSError, AttributeError):  # not glibc
        pass
    return dropped


@dataclass(frozen=True)
class _Primed:
    """A solve done ahead (`VehicleMpc.prime`): its step, parameter vector, result and the warm start after it."""

    k: int
    p: np.ndarray
    result: MpcResult
    after: tuple[int | None, np.ndarray | None, bool]


class VehicleMpc:
    """P_i for one vehicle, built once for (params, design, config, n_slots)."""

    def __init__(self, params: VehicleParams, design: VehicleDesign, config: VehicleMpcConfig, n_slots: int = 1) -> None:
        self.params, self.design, self.config = params, design, config
        self.N = int(config.horizon_steps)
        self.n_slots = max(1, int(n_slots))
        self.u_max = params.input_limit
        self.n_p = NX + self.n_slots * self.N * NX + self.n_slots
        key = nlp_key(params, design, config, self.n_slots) if _PREBUILT else None
        built = _PREBUILT.pop(key, None) if key is not None else None
        if built is None:
            self._build()
        else:
            self._rollout, self._cost, self._hard, self._soft = built
        self._prev_k: int | None = None
        self._prev_u: np.ndarray | None = None
        self._last_hard_infeasible = False  # the previous solve's hard NLP failed (early recovery)
        self._primed: _Primed | None = None  # a solve done ahead for the first call (`prime`)

    # ------------------------------------------------------------------ bounds of the constraint kinds
    def state_bounds(self) -> list[tuple[int, str, float]]:
        """[(n, kind, bound)]: kind "ball" (||x_n|| <= bound) or "P" (||x_n||_P <= bound)."""
        c, d, N = self.config, self.design, self.N
        out: list[tuple[int, str, float]] = []
        if c.constraint in ("robust", "untightened"):
            zeta, xi = (c.zeta, c.xi) if c.constraint == "robust" else (0.0, 1.0)
            for n in range(1, N):
                out.append((n, "ball", (1.0 - n * zeta / N) * d.c))
            out.append((N, "P", xi * d.eps))
        elif c.constraint == "fused":
            lam = d.lambda_min_sqrt_P
            for n in range(1, N + 1):
                out.append((n, "P", (1.0 - n / N) * d.c * c.xi * lam + (n / N) * c.xi * d.eps))
        else:
            out.append((N, "P", d.eps))
        return out

    # ------------------------------------------------------------------ building
    def _build(self) -> None:
        N, S, d, cfg = self.N, self.n_slots, self.design, self.config
        p = ca.SX.sym("p", self.n_p)
        x0 = p[0:NX]
        nb = p[NX : NX + S * N * NX]
        wts = p[NX + S * N * NX :]
        U = ca.SX.sym("u", N)
        Q, P = ca.DM(cfg.Q), ca.DM(d.P)
        X = [x0]
        for n in range(N):
            X.append(vehicle_step(X[-1], U[n], self.params))
        obj: Any = 0
        for n in range(N):
            obj = obj + ca.bilin(Q, X[n], X[n]) + cfg.r * U[n] ** 2
            for s in range(S):
                base = (s * N + n) * NX
                diff = X[n] - nb[base : base + NX]
                obj = obj + wts[s] * ca.dot(diff, diff)
        obj = obj + ca.bilin(P, X[N], X[N])
        cons = []
        bounds = []
        for n, kind, b in self.state_bounds():
            cons.append(ca.dot(X[n], X[n]) if kind == "ball" else ca.bilin(P, X[n], X[n]))
            bounds.append(b * b)
        gexpr = ca.vertcat(*cons)
        bnd = np.array(bounds, float)
        self._rollout = NumericFunction(ca.Function("vehicle_rollout", [x0, U], [ca.horzcat(*X).T]), keep_stats=False)
        self._cost = NumericFunction(ca.Function("vehicle_cost", [U, p], [obj]), keep_stats=False)

        def assemble(soft: bool) -> _Nlp:
            m = int(gexpr.numel())
            if soft:
                sl = ca.SX.sym("slack", m)
                w = ca.vertcat(U, sl)
                f = obj + cfg.soft_penalty * ca.sum1(sl)
                g = gexpr - sl
                lbx = np.concatenate([np.full(N, -self.u_max), np.zeros(m)])
                ubx = np.concatenate([np.full(N, self.u_max), np.full(m, np.inf)])
            else:
                w, f, g = U, obj, gexpr
                lbx, ubx = np.full(N, -self.u_max), np.full(N, self.u_max)
            opts = _solver_options(cfg.soft_max_iter if soft else cfg.max_iter, cfg.tol)
            # scaling of the non-default solver paths: u in units of u_max (states, slacks O(1))
            scale = Scaling(np.concatenate([np.full(N, self.u_max), np.ones(m if soft else 0)]), np.ones(m))
            settings = cfg.solver.ipopt_equivalent() if soft else cfg.solver
            solver = build_solver("vehicle_mpc_soft" if soft else "vehicle_mpc", {"x": w, "p": p, "f": f, "g": g}, opts,
                                  settings, scale)
            return _Nlp(solver, lbx, ubx, np.full(m, -np.inf), bnd.copy(), m if soft else 0)

        self._hard = assemble(False)
        self._soft = assemble(True)

    # ------------------------------------------------------------------ numerics
    def parameters(self, x: np.ndarray, neighbour_seqs: list[np.ndarray], weights: list[float]) -> np.ndarray:
        """p = [x(k); slot sequences (N, 2) row-major, zero-padded; slot weights]."""
        if len(neighbour_seqs) != len(weights) or len(weights) > self.n_slots:
            raise ValueError(f"need <= {self.n_slots} neighbour sequences with one weight each")
        seqs = np.zeros((self.n_slots, self.N, NX))
        wts = np.zeros(self.n_slots)
        for s, (seq, wt) in enumerate(zip(neighbour_seqs, weights)):
            seq = np.asarray(seq, float)
            if seq.shape != (self.N, NX):
                raise ValueError(f"neighbour sequence must have shape ({self.N}, {NX}), got {seq.shape}")
            seqs[s], wts[s] = seq, float(wt)
        return np.concatenate([np.asarray(x, float).reshape(NX), seqs.reshape(-1), wts])

    def rollout(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        return np.array(self._rollout(np.asarray(x, float), np.asarray(u, float)), float)

    def feedback_extension(self, x_last: np.ndarray, steps: int) -> tuple[np.ndarray, np.ndarray]:
        """(inputs (steps,), states (steps, 2)) of u = -K x clipped from x_last, nominal model."""
        us, xs = np.zeros(steps), np.zeros((steps, NX))
        x = np.asarray(x_last, float).copy()
        for n in range(steps):
            us[n] = self.design.feedback(x)
            x = vehicle_step(x, us[n], self.params)
            xs[n] = x
        return us, xs

    def _guess(self, k: int, x: np.ndarray) -> tuple[np.ndarray, int]:
        if self._prev_u is None or self._prev_k is None:
            u, _ = self.feedback_extension(x, self.N)  # cold start: the LQR rollout
            return u, 0
        d = max(int(k) - self._prev_k, 0)
        keep = self._prev_u[d:] if d < self.N else np.zeros(0)
        X = self.rollout(x, np.concatenate([keep, np.zeros(self.N - keep.size)]))
        tail, _ = self.feedback_extension(X[keep.size], self.N - keep.size)
        return np.concatenate([keep, tail]), d

    def _run(self, nlp: _Nlp, p: np.ndarray, w0: np.ndarray):
        try:
            sol = nlp.solver(x0=w0, p=p, lbx=nlp.lbx, ubx=nlp.ubx, lbg=nlp.lbg, ubg=nlp.ubg)
            st = nlp.solver.stats()
        except Exception as exc:  # noqa: BLE001 -- a failed solve must never crash the controller
            return False, f"exception: {exc}", 0, None, math.nan
        status = str(st.get("return_status", "unknown"))
        w = np.array(sol["x"], float).ravel()
        ok = bool(st.get("success", False)) and status in ("Solve_Succeeded", "Solved_To_Acceptable_Level")
        ok = ok and bool(np.all(np.isfinite(w)))
        return ok, status, int(st.get("iter_count", 0)), w, float(sol["f"])

    def _max_slack(self, w_soft: np.ndarray) -> float:
        """The largest slack of a soft-NLP primal (0 without slacks)."""
        return float(np.max(w_soft[self.N :], initial=0.0))

    def prime(self, k: int, x: np.ndarray, neighbour_seqs: list[np.ndarray], weights: list[float]) -> float:
        """Solve P_i ahead, from a fresh warm start, for the next `solve` call to return; the seconds it took.

        A realtime controller calls it before it reports ready, with the inputs of its step 0
        (x_i(0) of the scenario, the zero sequences of Remark 5 for neighbours not heard
        from yet): at step 0 every controller of a fleet would otherwise solve at once, from a
        cold start and on a process's first touch of its solver's memory, on the same cores
        against the same deadline. The next `solve` returns this result, and leaves the warm
        start as this solve left it, only if it is called with the same k and bit for bit the
        same parameters (state, sequences, weights) from a fresh warm start, that is exactly
        when it would have computed the same: the solver is deterministic, and whatever state
        it keeps between calls is then that of one solve, as in a run without it. Any other
        first call solves, and the primed result is dropped.

        Parameters
        ----------
        k : int
            The step the result is for.
        x, neighbour_seqs, weights
            As for `solve`.

        Returns
        -------
        float
            The solve's wall time, seconds.
        """
        t0 = time.perf_counter()
        self.reset()
        x = np.asarray(x, float).reshape(NX)
        result = self.solve(k, x, neighbour_seqs, weights)
        after = (self._prev_k, self._prev_u, self._last_hard_infeasible)
        self.reset()
        self._primed = _Primed(int(k), self.parameters(x, neighbour_seqs, weights), result, after)
        return time.perf_counter() - t0

    def reset(self) -> None:
        self._prev_k = self._prev_u = None
        self._last_hard_infeasible = False
        self._primed = None

    def solve(self, k: int, x: np.ndarray, neighbour_seqs: list[np.ndarray], weights: list[float]) -> MpcResult:
        """Solve P_i at step k from x(k) with the assumed neighbour sequences; never raises on solver failure."""
        t0 = time.perf_counter()
        x = np.asarray(x, float).reshape(NX)
        p = self.parameters(x, neighbour_seqs, weights)
        primed, self._primed = self._primed, None
        if primed is not None and primed.k == int(k) and self._prev_k is None and np.array_equal(primed.p, p):
            self._prev_k, self._prev_u, self._last_hard_infeasible = primed.after
            return primed.result
        u0, _ = self._guess(k, x)
        ws0 = np.concatenate([u0, np.zeros(self._soft.n_slack)])
        soft_first = None
        if self.config.soft_first_after_infeasible and self._last_hard_infeasible:
            soft_first = self._run(self._soft, p, ws0)
        if soft_first is not None and soft_first[0] and self._max_slack(soft_first[3]) > self.config.soft_first_slack_tolerance:
            # the exact-penalty optimum needs slack: the hard NLP has no feasible point here
            # (its solve, from the same start, would end infeasible), so it is not attempted
            ok, st, iters, w, f = False, "not attempted: the soft optimum needs slack", 0, None, math.nan
            solver_path = str(self._soft.solver.stats().get("solver_path", self.config.solver.path))
        else:
            ok, st, iters, w, f = self._run(self._hard, p, u0)
            solver_path = str(self._hard.solver.stats().get("solver_path", self.config.solver.path))
        hard_infeasible = not ok
        self._last_hard_infeasible = hard_infeasible
        status: MpcStatus = "optimal"
        if not ok:
            ok_s, _, it_s, ws, fs = soft_first or self._run(self._soft, p, ws0)
            iters += it_s
            if ok_s:
                assert ws is not None  # a successful solve has its primal
                status, w, f = "soft", ws[: self.N], fs
            elif self._prev_u is not None:
                status, w, f = "shifted", u0, math.nan
            else:
                status, f = "feedback_fallback", math.nan
                w, _ = self.feedback_extension(x, self.N)
        assert w is not None  # every branch above ends with a primal
        u = np.clip(np.asarray(w[: self.N], float), -self.u_max, self.u_max)  # IPOPT's bound relaxation is ~1e-8
        X = self.rollout(x, u)
        if np.isfinite(f):
            f = float(self._cost(u, p))
        self._prev_k, self._prev_u = int(k), u.copy()
        return MpcResult(
            inputs=u,
            predicted_states=X,
            status=status,
            hard_infeasible=hard_infeasible,
            hard_return_status=st,
            iterations=iters,
            cost=float(f),
            solve_time_s=time.perf_counter() - t0,
            solver_path=solver_path,
        )


__all__ = [
    "CONSTRAINTS",
    "Constraint",
    "DUAL_MODES",
    "DualMode",
    "METHODS",
    "NEIGHBOUR_POLICIES",
    "MpcResult",
    "MpcStatus",
    "NeighbourPolicy",
    "VehicleMpc",
    "VehicleMpcConfig",
    "config_for_composition",
    "config_for_method",
]
