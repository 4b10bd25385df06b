"""The AUV tracking MPC of section 2.3.1 as CasADi/IPOPT NLPs, built once and re-solved.

Two formulations share one interface (`AuvMpc.solve`):

``"tau"`` -- the thesis's own problem (2.17)-(2.18). Decision: the virtual input
tau(k+n|k), n = 0..N-1, held over each sampling period delta. Prediction with the
error model (2.15),

    e' = f_e(e, tau) = [y_e r_r - u_e + y_e r_e, -x_e r_r - v_e - x_e r_e, -r_e, tau],

integrated with RK4 substeps (r_r(t) sampled at the substep times). Input box (2.20):
-39.55 <= tau_u <= 11.58, -16.54 <= tau_v <= 7.90, -189.71 <= tau_r <= 310.30, and --
Remark 1's alternative, on by default -- the torque bounds (2.19) imposed inside the NLP
on F(e_n, tau_n) = torque_from_tau (the corrected (2.14)/(2.23)) at every node. The
sequence sent is F^a(k+n|k) = F(e_n, tau_n, ref_n), n = 0..N-1 (2.21)-(2.23).

``"force"`` -- the fix. Decision: the torque F(k+n|k) itself, zero-order hold over delta
(what the actuator really applies), box (2.19) [-5500, 9000] per axis. Prediction with
the nominal model (2.5) (`auv_xdot` with w = 0) by RK4 substeps; the error at a node is
e_n = error_state(x_n, ref(t_n)) (2.9)-(2.10) and the stage cost uses
tau_n = tau_from_torque(e_n, F_n, ref_n), i.e. the same cost as the thesis. The sequence
sent is the decision itself.

Both: cost (2.17) discretised as a Riemann sum of the integral plus the terminal penalty,

    J = delta * sum_{n=0}^{N-1} (||e_n||_Q^2 + ||tau_n||_R^2) + ||e_N||_P^2,

tightened state constraint (2.18c) for n = 1..N (x-hat(k|k) is measured, not decided),

    |x_e(n)|, |y_e(n)|, |psi_e(n)| <= (1 - n zeta / N) c_e,

and tightened terminal constraint (2.18d) ||e_N||_P^2 <= xi eps^2. With robust=False
(the `standard` baseline of section 2.4.2) zeta = 0 and xi = 1.

Transcription: multiple shooting. The state nodes are decision variables tied by
continuity defects, so (i) the state constraints (2.18c) act on node variables directly,
(ii) the shifted previous predicted trajectory is a natural warm start for the
nonlinear kinematics, and (iii) the Newton steps are better conditioned than when the
whole nonlinear rollout is nested in every constraint (single shooting). N = 8 keeps the
NLP tiny either way (force: 78 variables).

Failures never raise. Fallback chain: (1) the soft NLP -- the same problem with the
state and terminal constraints relaxed by nonnegative slacks under an exact L1 penalty
(always feasible for the force formulation; built once too); (2) the previous sent
sequence shifted by the steps elapsed, last row repeated; (3) zeros if nothing was ever
solved. `MpcSolution.status` reports which one was used.

Early recovery (`AuvMpcConfig.soft_first_after_infeasible`, on by default): after a step
whose hard NLP failed, the soft NLP is solved first. If its optimum needs slack, no feasible
point of the hard NLP exists (the L1 penalty exceeds the constraints' multipliers) and the
hard solve, which would end infeasible, is skipped; otherwise the hard NLP is solved from the
same start as always. The closed loop is therefore unchanged (bit-identical on the built-in
scenarios and the standard baseline's failure regime) while a run of infeasible steps costs
one soft solve each instead of a failing hard solve plus the soft one.

Determinism: IPOPT with MUMPS, fixed options, no timing-based options (no max_cpu_time),
so the same inputs give bit-identical outputs in any process.

Solver path: `AuvMpcConfig.solver` (agents.solvers.SolverSettings), IPOPT by default. The
other paths (compiled IPOPT, SQP with IPOPT fallback) solve the same NLPs; their scaling
is declared here once (STATE_SCALE, TORQUE_SCALE_N, TAU_SCALE). `MpcSolution.solver_path`
says what solved the hard NLP. On the SQP paths the soft NLP, and the tau formulation's hard
NLP unless `AuvMpcConfig.tau_on_sqp`, go to the path's IPOPT equivalent.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any, Literal

import casadi as ca
import numpy as np

from rrmpc.agents.error_model import (
    align_heading,
    body_velocities,
    error_dynamics,
    error_state,
    tau_from_torque,
    torque_from_tau,
)
from rrmpc.agents.ipopt import ipopt_options
from rrmpc.agents.numeric_call import NumericFunction
from rrmpc.agents.solvers import NlpSolver, Scaling, SolverSettings, build_solver
from rrmpc.models.auv import NF, NX, AuvParams, auv_xdot
from rrmpc.models.integrate import rk4, rk4_stages
from rrmpc.models.reference import Reference, reference_matrix

Formulation = Literal["force", "tau"]
Status = Literal["optimal", "soft", "shifted", "zero"]
NREF = 9  # rows of models.reference.reference_matrix


@dataclass(frozen=True)
class AuvMpcConfig:
    """Parameters of section 2.4.1 (defaults are the thesis's) and solver settings."""

    formulation: Formulation = "force"
    robust: bool = True  # True: tightened (2.18c)/(2.18d) with zeta, xi; False: zeta = 0, xi = 1
    sample_period_s: float = 0.1  # delta
    horizon_steps: int = 8  # N, T = N delta
    prediction_substeps: int = 4  # RK4 substeps per delta in the prediction
    weight_error: tuple[float, ...] = (20.0, 8.0, 1.0, 1.0, 1.0, 1.0)  # diag Q
    weight_tau: tuple[float, ...] = (0.01, 0.01, 0.01)  # diag R
    weight_terminal: tuple[float, ...] = (0.5,) * 6  # diag P
    terminal_level_eps: float = 0.01  # epsilon of X_f = {||e||_P^2 <= eps^2}
    terminal_shrink_xi: float = 0.8  # xi of (2.18d)
    state_shrink_zeta: float = 0.25  # zeta of (2.18c)
    error_bound_m_rad: float = 0.5  # c_e: bound on x_e, y_e [m] and psi_e [rad]
    tau_min_mps2_mps2_radps2: tuple[float, float, float] = (-39.55, -16.54, -189.71)  # (2.20)
    tau_max_mps2_mps2_radps2: tuple[float, float, float] = (11.58, 7.90, 310.30)  # (2.20)
    torque_bounds_in_nlp: bool = True  # tau formulation: F(e_n, tau_n) in [F_min, F_max] (Remark 1)
    soft_penalty_state: float = 1.0e4  # L1 weight on state-constraint slacks (soft NLP)
    soft_penalty_terminal: float = 1.0e6  # L1 weight on the terminal-constraint slack (soft NLP)
    max_iter: int = 200  # IPOPT iterations, hard NLP
    soft_max_iter: int = 400  # IPOPT iterations, soft NLP
    # Early recovery: after a step whose hard NLP failed, solve the soft NLP first; when its
    # exact-penalty optimum needs a slack above the tolerance, the hard NLP is not attempted
    # (it would fail: an L1 penalty above the constraints' multipliers leaves slack only where
    # no feasible point exists); otherwise the hard NLP is solved from the same start as always.
    soft_first_after_infeasible: bool = True
    soft_first_slack_tolerance: float = 1.0e-4  # m, rad, and the terminal level's units
    tol: float = 1.0e-8  # IPOPT tol
    output_clip_tolerance_n: float = 1.0e-3  # |F| beyond a bound by at most this is numerical, clipped
    solver: SolverSettings = SolverSettings()  # solver path (agents.solvers); default IPOPT, as above
    # The tau formulation's hard NLP on an SQP path: solved by SQP (True) or, by default, by the
    # path's IPOPT equivalent (SolverSettings.ipopt_equivalent). Its SQP iterates end at
    # Non_Regular_Sensitivities on most steps under DoS (the hard NLP is infeasible there), and
    # where they converge the closed loop leaves IPOPT's (docs/solvers.md).
    tau_on_sqp: bool = False

    def __post_init__(self) -> None:
        if self.formulation not in ("force", "tau"):
            raise ValueError(f"formulation must be 'force' or 'tau', got {self.formulation!r}")
        if self.horizon_steps < 1 or self.prediction_substeps < 1 or self.sample_period_s <= 0:
            raise ValueError("horizon_steps, prediction_substeps and sample_period_s must be positive")
        for name, n in (("weight_error", NX), ("weight_tau", NF), ("weight_terminal", NX)):
            if len(getattr(self, name)) != n:
                raise ValueError(f"{name} must have {n} entries")

    @property
    def zeta(self) -> float:
        """Effective zeta of (2.18c): 0 for the standard baseline."""
        return self.state_shrink_zeta if self.robust else 0.0

    @property
    def xi(self) -> float:
        """Effective xi of (2.18d): 1 for the standard baseline."""
        return self.terminal_shrink_xi if self.robust else 1.0

    def state_bound(self, n: int) -> float:
        """(1 - n zeta / N) c_e, the bound of (2.18c) at node n."""
        return (1.0 - n * self.zeta / self.horizon_steps) * self.error_bound_m_rad

    @property
    def terminal_bound(self) -> float:
        """xi eps^2, the level of (2.18d)."""
        return self.xi * self.terminal_level_eps**2


@dataclass(frozen=True)
class MpcSolution:
    """One solve at step k. Arrays are float64 numpy copies."""

    torque_sequence: np.ndarray  # (N, 3) F^a(k+n|k)
    tau_sequence: np.ndarray  # (N, 3) tau(k+n|k) (force formulation: implied by F via the inverse transform)
    predicted_states: np.ndarray  # (N+1, 6) nominal model (2.5)
    predicted_errors: np.ndarray  # (N+1, 6)
    status: Status
    hard_infeasible: bool  # the hard NLP did not solve (any IPOPT failure), or was skipped: the soft optimum needed slack
    hard_return_status: str
    iterations: int  # IPOPT iterations, hard + soft
    cost: float  # objective of the NLP whose solution is used; nan for shifted/zero
    solve_time_s: float  # wall clock, diagnostic only
    solver_path: str = "ipopt"  # what solved the hard NLP: "ipopt", "ipopt-compiled", "sqp", "sqp->ipopt" (fallback)


# Scaling of the non-default solver paths (agents.solvers), from the physical ranges: the
# states are O(1) in SI units (m, rad, m/s, rad/s); the torques (box (2.19) [-5500, 9000])
# are solved in kN; the virtual inputs tau of (2.20) in tens (|tau| <= 310).
STATE_SCALE = (1.0, 1.0, 1.0, 1.0, 1.0, 1.0)
TORQUE_SCALE_N = 1.0e3
TAU_SCALE = 10.0


def state_from_error(e, ref):
    """Invert (2.9)-(2.10): the nominal state x-hat whose error w.r.t. ref is e (numpy/CasADi).

    psi = psi_r - psi_e,  [x; y] = [x_r; y_r] - R(psi) [x_e; y_e],  (u, v, r) from (2.10).
    """
    m = ca if isinstance(e, (ca.SX, ca.MX, ca.DM)) else np
    psi = ref[2] - e[2]
    c, s = m.cos(psi), m.sin(psi)
    x = ref[0] - (c * e[0] - s * e[1])
    y = ref[1] - (s * e[0] + c * e[1])
    u, v, r = body_velocities(e, ref)
    items = [x, y, psi, u, v, r]
    return ca.vertcat(*items) if m is ca else np.array(items, dtype=float)


def _solver_options(max_iter: int, tol: float) -> dict:
    return ipopt_options(max_iter, tol, **{"ipopt.mu_init": 1e-3})


@dataclass
class _Nlp:
    """One built NLP and its layout (slices into w and g)."""

    solver: NlpSolver
    lbx: np.ndarray
    ubx: np.ndarray
    lbg: np.ndarray
    ubg: np.ndarray
    n_w: int
    n_g: int
    n_slack: int
    # node blocks of g: list of (start, size, count) shifted node-wise on warm start
    g_blocks: list[tuple[int, int, int]] = field(default_factory=list)


class AuvMpc:
    """The MPC of section 2.3.1, built once for (config, params, reference) and solved per step.

    `solve(k, x_measured)` solves at t_k = k delta; the warm start is the previous
    solution shifted by the number of steps since it was computed (primal and duals).
    """

    def __init__(self, config: AuvMpcConfig, params: AuvParams, reference: Reference) -> None:
        self.config = config
        self.params = params
        self.reference = reference
        c = config
        self.N = c.horizon_steps
        self.M = c.prediction_substeps
        self.nu = NF
        self.n_fine = 2 * self.M * self.N + 1  # reference samples at RK4 stage times
        self.n_p = NX + NREF * (self.N + 1) + self.n_fine
        self._f_lo, self._f_hi = params.force_bounds
        self._build()
        self._prev_k: int | None = None
        self._prev_w: np.ndarray | None = None
        self._prev_lam_x: np.ndarray | None = None
        self._prev_lam_g: np.ndarray | None = None
        self._prev_sequence: np.ndarray | None = None
        self._last_hard_infeasible = False  # the previous solve's hard NLP failed (early recovery)

    # ------------------------------------------------------------------ building
    def _param_symbols(self):
        N = self.N
        p = ca.SX.sym("p", self.n_p)
        x0 = p[0:NX]
        ref = ca.reshape(p[NX : NX + NREF * (N + 1)], NREF, N + 1)  # column n = ref(t_k + n delta)
        rr_fine = p[NX + NREF * (N + 1) :]  # r_r at t_k + j h / 2, j = 0..2MN
        return p, x0, ref, rr_fine

    def _step_force(self, x, F):
        """x(t + delta) of (2.5) under F held, by M RK4 substeps."""
        h = self.config.sample_period_s / self.M
        p = self.params

        def f(z, _t):  # autonomous: F is held over the period
            return auv_xdot(z, F, p)

        for i in range(self.M):
            x = rk4(f, x, i * h, h)
        return x

    def _step_error(self, e, tau, rr_fine, n):
        """e(t + delta) of (2.15) under tau held, by M RK4 substeps with r_r(t) sampled."""
        h = self.config.sample_period_s / self.M
        zero = ca.SX.zeros(NREF)

        def f(z, j):
            ref = ca.vertcat(zero[0:5], rr_fine[j], zero[6:9])
            return error_dynamics(z, tau, ref)

        for i in range(self.M):
            j = 2 * (n * self.M + i)
            e = rk4_stages(f, e, h, j, j + 1, j + 2)  # stages at the samples j, j + 1 (twice), j + 2
        return e

    def _build(self) -> None:
        c, N, par = self.config, self.N, self.params
        p, x0, ref, rr_fine = self._param_symbols()
        Z = ca.SX.sym("Z", NX, N + 1)  # force: nominal states x_n; tau: errors e_n
        U = ca.SX.sym("U", NF, N)  # force: F_n; tau: tau_n
        Q, R, P = (ca.diag(ca.DM(list(w))) for w in (c.weight_error, c.weight_tau, c.weight_terminal))

        if c.formulation == "force":
            E = [error_state(Z[:, n], ref[:, n]) for n in range(N + 1)]
            X = [Z[:, n] for n in range(N + 1)]
            taus = [tau_from_torque(E[n], U[:, n], ref[:, n], par) for n in range(N)]
            F = [U[:, n] for n in range(N)]
            init = Z[:, 0] - x0
            defects = [Z[:, n + 1] - self._step_force(Z[:, n], U[:, n]) for n in range(N)]
        else:
            E = [Z[:, n] for n in range(N + 1)]
            X = [state_from_error(E[n], ref[:, n]) for n in range(N + 1)]
            taus = [U[:, n] for n in range(N)]
            F = [torque_from_tau(E[n], U[:, n], ref[:, n], par) for n in range(N)]
            init = Z[:, 0] - error_state(x0, ref[:, 0])
            defects = [Z[:, n + 1] - self._step_error(Z[:, n], U[:, n], rr_fine, n) for n in range(N)]

        stage = sum(ca.bilin(Q, E[n], E[n]) + ca.bilin(R, taus[n], taus[n]) for n in range(N))
        J = c.sample_period_s * stage + ca.bilin(P, E[N], E[N])
        terminal = ca.bilin(P, E[N], E[N])
        eta = [E[n][0:3] for n in range(1, N + 1)]  # (2.18c) on nodes 1..N
        bounds = [c.state_bound(n) for n in range(1, N + 1)]

        # outputs, evaluated numerically after a solve
        w_hard = ca.vertcat(ca.vec(Z), ca.vec(U))
        self._post = NumericFunction(ca.Function(
            "post",
            [w_hard, p],
            [ca.horzcat(*F).T, ca.horzcat(*taus).T, ca.horzcat(*X).T, ca.horzcat(*E).T, J],
        ), keep_stats=False)

        # decision bounds
        inf = np.inf
        lbz, ubz = np.full(NX * (N + 1), -inf), np.full(NX * (N + 1), inf)
        if c.formulation == "force":
            lbu, ubu = np.tile(self._f_lo, N), np.tile(self._f_hi, N)
        else:
            lbu = np.tile(np.array(c.tau_min_mps2_mps2_radps2, float), N)
            ubu = np.tile(np.array(c.tau_max_mps2_mps2_radps2, float), N)
        with_torque = c.formulation == "tau" and c.torque_bounds_in_nlp

        def assemble(soft: bool) -> _Nlp:
            g: list[Any] = []
            lbg, ubg, blocks = [], [], []

            def add(expr, lo, hi):
                start = sum(int(x.numel()) for x in g)
                g.append(expr)
                lbg.extend(np.broadcast_to(lo, (expr.numel(),)).tolist())
                ubg.extend(np.broadcast_to(hi, (expr.numel(),)).tolist())
                return start

            add(init, 0.0, 0.0)
            s0 = add(ca.vertcat(*defects), 0.0, 0.0)
            blocks.append((s0, NX, N))
            obj = J
            w = w_hard
            lbw, ubw = np.concatenate([lbz, lbu]), np.concatenate([ubz, ubu])
            n_slack = 0
            if not soft:
                s0 = add(ca.vertcat(*eta), np.repeat(-np.array(bounds), 3), np.repeat(np.array(bounds), 3))
                blocks.append((s0, 3, N))
            else:
                S = ca.SX.sym("S", 3, N)
                sT = ca.SX.sym("sT")
                n_slack = 3 * N + 1
                w = ca.vertcat(w, ca.vec(S), sT)
                lbw = np.concatenate([lbw, np.zeros(n_slack)])
                ubw = np.concatenate([ubw, np.full(n_slack, inf)])
                lo = np.repeat(-np.array(bounds), 3)
                hi = np.repeat(np.array(bounds), 3)
                s0 = add(ca.vertcat(*eta) - ca.vec(S), -inf, hi)
                blocks.append((s0, 3, N))
                s0 = add(ca.vertcat(*eta) + ca.vec(S), lo, inf)
                blocks.append((s0, 3, N))
                obj = obj + c.soft_penalty_state * ca.sum1(ca.vec(S)) + c.soft_penalty_terminal * sT
            if with_torque:
                s0 = add(ca.vertcat(*F), np.tile(self._f_lo, N), np.tile(self._f_hi, N))
                blocks.append((s0, NF, N))
            if soft:
                add(terminal - sT, -inf, c.terminal_bound)
            else:
                add(terminal, -inf, c.terminal_bound)
            gg = ca.vertcat(*g)
            nlp = {"x": w, "p": p, "f": obj, "g": gg}
            opts = _solver_options(c.soft_max_iter if soft else c.max_iter, c.tol)
            n_z, n_u = NX * (N + 1), NF * N
            u_scale = TORQUE_SCALE_N if c.formulation == "force" else TAU_SCALE
            x_scale = np.concatenate([np.tile(STATE_SCALE, N + 1), np.full(n_u, u_scale),
                                      np.ones(int(w.numel()) - n_z - n_u)])
            g_scale = np.ones(int(gg.numel()))
            if with_torque:  # the F(e_n, tau_n) rows are newtons
                g_scale[blocks[-1][0] : blocks[-1][0] + NF * N] = TORQUE_SCALE_N
            on_ipopt = soft or (c.formulation == "tau" and not c.tau_on_sqp)
            settings = c.solver.ipopt_equivalent() if on_ipopt else c.solver
            solver = build_solver("auv_mpc_soft" if soft else "auv_mpc", nlp, opts, settings, Scaling(x_scale, g_scale))
            return _Nlp(
                solver=solver,
                lbx=lbw,
                ubx=ubw,
                lbg=np.array(lbg, float),
                ubg=np.array(ubg, float),
                n_w=int(w.numel()),
                n_g=int(gg.numel()),
                n_slack=n_slack,
                g_blocks=blocks,
            )

        self._hard = assemble(soft=False)
        self._soft = assemble(soft=True)
        self._n_w_hard = int(w_hard.numel())

        # nominal rollout of a torque sequence (shifted/zero fallbacks): x_0 .. x_N
        xs = ca.SX.sym("xs", NX)
        Fs = ca.SX.sym("Fs", NF, N)
        traj = [xs]
        for n in range(N):
            traj.append(self._step_force(traj[-1], Fs[:, n]))
        self._rollout = NumericFunction(ca.Function("rollout", [xs, Fs], [ca.horzcat(*traj).T]), keep_stats=False)
        # one period of (2.5) under a held torque: the warm start's new last nodes (force formulation)
        F1 = ca.SX.sym("F1", NF)
        self._node_step = NumericFunction(ca.Function("node_step", [xs, F1], [self._step_force(xs, F1)]),
                                          keep_stats=False)

    # ------------------------------------------------------------------ numerics
    def parameters(self, k: int, x_measured: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The NLP parameter vector at step k and the heading-aligned measured state.

        p = [x(k) with psi aligned to psi_r(t_k) (align_heading);
             reference_matrix at t_k + n delta, n = 0..N, column-major (9 (N+1));
             r_r at the RK4 stage times t_k + j h/2, j = 0..2 M N].
        """
        c = self.config
        t_k = k * c.sample_period_s
        t_nodes = t_k + c.sample_period_s * np.arange(self.N + 1)
        ref_nodes = reference_matrix(self.reference, t_nodes)
        h = c.sample_period_s / self.M
        t_fine = t_k + 0.5 * h * np.arange(self.n_fine)
        rr_fine = reference_matrix(self.reference, t_fine)[5]
        x = align_heading(np.asarray(x_measured, float), float(ref_nodes[2, 0]))
        p = np.concatenate([x, ref_nodes.reshape(-1, order="F"), rr_fine])
        return p, x

    def _initial_guess(self, p: np.ndarray, x0: np.ndarray) -> np.ndarray:
        """Cold start: reference trajectory with its feed-forward torque (force), or e = 0 (tau)."""
        N, par = self.N, self.params
        ref = p[NX : NX + NREF * (N + 1)].reshape(NREF, N + 1, order="F")
        if self.config.formulation == "force":
            Z = np.column_stack([state_from_error(np.zeros(NX), ref[:, n]) for n in range(N + 1)])
            Z[:, 0] = x0
            U = np.column_stack(
                [np.clip(torque_from_tau(np.zeros(NX), np.zeros(NF), ref[:, n], par), self._f_lo, self._f_hi) for n in range(N)]
            )
        else:
            Z = np.zeros((NX, N + 1))
            Z[:, 0] = error_state(x0, ref[:, 0])
            U = np.zeros((NF, N))
        return np.concatenate([Z.reshape(-1, order="F"), U.reshape(-1, order="F")])

    def _shift_w(self, w: np.ndarray, d: int) -> np.ndarray:
        """Shift the hard-layout primal by d nodes, repeating the last node/input."""
        N = self.N
        Z = w[: NX * (N + 1)].reshape(NX, N + 1, order="F")
        U = w[NX * (N + 1) : self._n_w_hard].reshape(NF, N, order="F")
        iz = np.minimum(np.arange(N + 1) + d, N)
        iu = np.minimum(np.arange(N) + d, N - 1)
        return np.concatenate([Z[:, iz].reshape(-1, order="F"), U[:, iu].reshape(-1, order="F")])

    def _extend(self, w: np.ndarray, d: int) -> np.ndarray:
        """The shifted, pinned primal `w` with its last d state nodes predicted, not repeated (force).

        After a shift by d the last d nodes repeat x_N, so the last continuity defects of
        (2.5) and the terminal cost start off by d periods of motion (0.5 in the position
        defect at 2.5 m/s). Each of those nodes is instead the model's step from the node
        before under the repeated last torque: the defects start at zero and the warm start
        is the shifted plan continued. On the recorded AUV instances the SQP default takes
        7.7 iterations on average instead of 8.7, to the same optimum. The tau formulation's
        error nodes keep the repeat (their step needs the reference between the samples).
        """
        if d < 1:
            return w
        N = self.N
        Z = w[: NX * (N + 1)].reshape(NX, N + 1, order="F")
        U = w[NX * (N + 1) : self._n_w_hard].reshape(NF, N, order="F")
        for n in range(max(N + 1 - d, 1), N + 1):
            Z[:, n] = np.asarray(self._node_step(Z[:, n - 1], U[:, n - 1]), float).reshape(-1)
        w[: NX * (N + 1)] = Z.reshape(-1, order="F")
        return w

    def _shift_lam_g(self, lam: np.ndarray, nlp: _Nlp, d: int) -> np.ndarray:
        out = lam.copy()
        for start, size, count in nlp.g_blocks:
            blk = lam[start : start + size * count].reshape(size, count, order="F")
            idx = np.minimum(np.arange(count) + d, count - 1)
            out[start : start + size * count] = blk[:, idx].reshape(-1, order="F")
        return out

    def _run(self, nlp: _Nlp, p: np.ndarray, w0: np.ndarray, lam_x0, lam_g0):
        """Call IPOPT; never raises. Returns (ok, return_status, iters, w, lam_x, lam_g, f)."""
        args = dict(x0=w0, p=p, lbx=nlp.lbx, ubx=nlp.ubx, lbg=nlp.lbg, ubg=nlp.ubg)
        if lam_x0 is not None:
            args["lam_x0"] = lam_x0
        if lam_g0 is not None:
            args["lam_g0"] = lam_g0
        try:
            sol = nlp.solver(**args)
            st = nlp.solver.stats()
        except Exception as exc:  # noqa: BLE001 -- a failed solve must never crash the controller
            return False, f"exception: {exc}", 0, None, None, None, math.nan
        status = str(st.get("return_status", "unknown"))
        iters = int(st.get("iter_count", 0))
        w = np.array(sol["x"], dtype=float).ravel()
        ok = bool(st.get("success", False)) and status in ("Solve_Succeeded", "Solved_To_Acceptable_Level")
        ok = ok and bool(np.all(np.isfinite(w)))
        return (
            ok,
            status,
            iters,
            w,
            np.array(sol["lam_x"], dtype=float).ravel(),
            np.array(sol["lam_g"], dtype=float).ravel(),
            float(sol["f"]),
        )

    def _clip_numerical(self, seq: np.ndarray) -> np.ndarray:
        """Remove IPOPT's bound relaxation (~1e-8 relative): only excesses <= tolerance are clipped."""
        tol = self.config.output_clip_tolerance_n
        out = seq.copy()
        lo, hi = self._f_lo, self._f_hi
        near_hi = (out > hi) & (out <= hi + tol)
        near_lo = (out < lo) & (out >= lo - tol)
        out[near_hi] = np.broadcast_to(hi, out.shape)[near_hi]
        out[near_lo] = np.broadcast_to(lo, out.shape)[near_lo]
        return out

    def reset(self) -> None:
        """Forget the warm start and the previous sequence."""
        self._prev_k = self._prev_w = self._prev_lam_x = self._prev_lam_g = self._prev_sequence = None
        self._last_hard_infeasible = False

    def _max_slack(self, w_soft: np.ndarray) -> float:
        """The largest slack of a soft-NLP primal (state and terminal slacks, their own units)."""
        return float(np.max(w_soft[self._n_w_hard :], initial=0.0))

    def warm_start(self, k: int, x_measured: np.ndarray):
        """The hard NLP's inputs at step k: ``(p, x0, d, w0, lam_x0, lam_g0)``.

        The parameter vector and the aligned state (`parameters`), the steps elapsed since the
        previous solve, and the initial guess: the previous primal and duals shifted by ``d``
        (cold: `_initial_guess`, no duals), with the pinned initial node (force) at x0 and the
        nodes the shift left without a prediction continued by the model (`_extend`).
        """
        p, x0 = self.parameters(k, x_measured)
        d = 0 if self._prev_k is None else max(int(k) - self._prev_k, 0)
        if self._prev_w is None:
            w0 = self._initial_guess(p, x0)
            lam_x0 = lam_g0 = None
        else:
            w0 = self._shift_w(self._prev_w, d)
            lam_x0 = self._shift_w(self._prev_lam_x, d) if self._prev_lam_x is not None else None
            lam_g0 = self._shift_lam_g(self._prev_lam_g, self._hard, d) if self._prev_lam_g is not None else None
        # the init node is pinned by an equality; start it exactly there
        if self.config.formulation == "force":
            w0[:NX] = x0
            if self._prev_w is not None:
                w0 = self._extend(w0, d)
        return p, x0, d, w0, lam_x0, lam_g0

    def solve(self, k: int, x_measured: np.ndarray) -> MpcSolution:
        """Solve the MPC at step k (t_k = k delta) from the measured state x(k); never raises on solver failure."""
        x_measured = np.asarray(x_measured, dtype=float)
        if x_measured.shape != (NX,):
            raise ValueError(f"x_measured must have shape ({NX},), got {x_measured.shape}")
        t0 = time.perf_counter()
        p, x0, d, w0, lam_x0, lam_g0 = self.warm_start(k, x_measured)

        # (1) soft NLP, warm-started from the same shifted primal (slacks at 0), duals cold
        ws0 = np.concatenate([w0, np.zeros(self._soft.n_slack)])
        soft_first = None
        if self.config.soft_first_after_infeasible and self._last_hard_infeasible:
            soft_first = self._run(self._soft, p, ws0, None, None)
        needs_slack = (soft_first is not None and soft_first[0]
                       and self._max_slack(soft_first[3]) > self.config.soft_first_slack_tolerance)
        if needs_slack:
            # the exact-penalty optimum needs slack: the hard NLP has no feasible point here
            # (its solve, from the same start, would end infeasible), so it is not attempted
            hard: tuple[Any, ...] = (False, "not attempted: the soft optimum needs slack", 0, None, None, None, math.nan)
            solver_path = str(self._soft.solver.stats().get("solver_path", self.config.solver.path))
        else:
            hard = self._run(self._hard, p, w0, lam_x0, lam_g0)
            solver_path = str(self._hard.solver.stats().get("solver_path", self.config.solver.path))
        ok, status_str, iters, w, lam_x, lam_g, f = hard
        hard_infeasible = not ok
        self._last_hard_infeasible = hard_infeasible
        status: Status
        if ok:
            status = "optimal"
            self._prev_w, self._prev_lam_x, self._prev_lam_g = w, lam_x, lam_g
        else:
            ok_s, _, it_s, ws, _, _, fs = soft_first or self._run(self._soft, p, ws0, None, None)
            iters += it_s
            if ok_s:
                status, w, f = "soft", ws[: self._n_w_hard], fs
                # warm start next hard solve from the soft primal; duals cold
                self._prev_w, self._prev_lam_x, self._prev_lam_g = w, None, None
            else:
                status = "shifted" if self._prev_sequence is not None else "zero"

        if status in ("optimal", "soft"):
            F, taus, X, E, _ = self._post(w, p)
            F, taus = np.array(F, float), np.array(taus, float)
            X, E = np.array(X, float), np.array(E, float)
            F = self._clip_numerical(F)
            cost = float(f)
        else:
            if status == "shifted":
                prev = self._prev_sequence
                assert prev is not None  # "shifted" is chosen only when a previous sequence exists
                idx = np.minimum(np.arange(self.N) + d, self.N - 1)
                F = prev[idx].copy()
            else:
                F = np.zeros((self.N, NF))
            X, E, taus = self._evaluate_sequence(p, x0, F)
            cost = math.nan
            if self._prev_w is not None:  # keep the warm start aligned with time
                self._prev_w = self._shift_w(self._prev_w, d)
                self._prev_lam_x = self._prev_lam_g = None
        self._prev_k = int(k)
        self._prev_sequence = F.copy()
        return MpcSolution(
            torque_sequence=F,
            tau_sequence=taus,
            predicted_states=X,
            predicted_errors=E,
            status=status,
            hard_infeasible=hard_infeasible,
            hard_return_status=status_str,
            iterations=iters,
            cost=cost,
            solve_time_s=time.perf_counter() - t0,
            solver_path=solver_path,
        )

    def _evaluate_sequence(self, p: np.ndarray, x0: np.ndarray, F: np.ndarray):
        """Nominal rollout (2.5) of a torque sequence and its errors / implied tau."""
        N, par = self.N, self.params
        ref = p[NX : NX + NREF * (N + 1)].reshape(NREF, N + 1, order="F")
        X = np.array(self._rollout(x0, F.T), float)
        E = np.vstack([error_state(X[n], ref[:, n]) for n in range(N + 1)])
        taus = np.vstack([tau_from_torque(E[n], F[n], ref[:, n], par) for n in range(N)])
        return X, E, taus


__all__ = ["AuvMpc", "AuvMpcConfig", "Formulation", "MpcSolution", "Status", "state_from_error"]
