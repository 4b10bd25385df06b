"""A peer benchmark: the AUV NMPC of `rrmpc.agents.auv_mpc` built with do-mpc, timed against AuvMpc.

do-mpc (``pip install 'rrmpc[bench]'``) is optional: it is imported inside the functions
only, so this module imports without it; `dompc_available` says whether it can be used.

The do-mpc problem is the one `AuvMpc` solves with the default `AuvMpcConfig()` (force
formulation, N = 8, robust), transcribed by do-mpc itself:

* model: a do-mpc *discrete-time* model, state x (6), input F (3), time-varying parameter
  ref (the 9 rows of `reference_matrix`). Its right-hand side is the project's own
  prediction step, `prediction_substeps` RK4 steps (`rrmpc.models.integrate.rk4`) of the
  nominal model (2.5) (`rrmpc.models.auv.auv_xdot`) with F held, the same expression
  `AuvMpc` uses;
* transcription: do-mpc's multiple shooting for discrete models, decision vector
  [x_0 .. x_N, F_0 .. F_{N-1}] in the same order as AuvMpc's;
* cost: lterm = delta (||e||_Q^2 + ||tau||_R^2) with e = error_state(x, ref) and
  tau = tau_from_torque(e, F, ref), mterm = ||e_N||_P^2, no input-change penalty;
* input bounds: `AuvParams.force_bounds`;
* constraints (2.18c) on the nodes 1..N with the per-node bounds (1 - n zeta / N) c_e and
  (2.18d) ||e_N||_P^2 <= xi eps^2 on node N. do-mpc's `set_nl_cons` can express neither
  (its constraints act on nodes 0..N-1 with one bound for all nodes), so they are added
  through do-mpc's own low-level hook (`prepare_nlp`, append to `nlp_cons`, `create_nlp`)
  on the node variables, in AuvMpc's order;
* parameters: ``tvp_fun`` returns the reference at t_k + n delta, n = 0..N (the RK4 stage
  samples of r_r that AuvMpc's parameter vector also carries are used by the tau
  formulation only, not by this one); x0 is the measured state with its heading aligned
  like AuvMpc aligns it (`align_heading`);
* IPOPT options: the project's (`AuvMpc`'s hard-NLP options) or do-mpc's defaults (only
  the output silenced, `supress_ipopt_output`).

Differences from AuvMpc (measured by `benchmark_dompc`, see ``max_abs_dF_first_N``):

* the continuity rows are do-mpc's ``x_next(x_n, F_n) - x_{n+1}``, AuvMpc's the negation
  (the warm-start multipliers of those rows are negated accordingly);
* do-mpc sums ``delta * stage_n`` where AuvMpc computes ``delta * sum(stage_n)`` (rounding);
* no fallback chain: do-mpc returns whatever IPOPT returns, AuvMpc falls back to its soft
  NLP, then to the shifted sequence; instances where either hard NLP fails are counted,
  not compared;
* AuvMpc clips output excesses of at most 1e-3 N beyond the torque box (IPOPT's bound
  relaxation); do-mpc's first torque is taken as returned.

Measured on 100 recorded instances (`record_auv_instances(100)`), project options: every
instance solved by both, the same IPOPT iteration count on every one, first torques equal
to 6e-11 N (rounding). With do-mpc's default IPOPT options: up to 0.014 N (IPOPT's default
mu_init 0.1 and no warm-start point; the duals do-mpc passes are then not used by IPOPT).

The warm start is the one AuvMpc would use: the recorded memory shifted by the steps
elapsed (primal and duals), written into do-mpc's ``opt_x_num``, ``lam_x_num`` and
``lam_g_num``.

do-mpc 5.1.2 quirks met here (worked around or avoided):

* ``compile_nlp`` generates and compiles the C code, then fails with a NameError
  (``nlpsol`` is not imported in its module); loading the library by hand works
  (``mpc.S = casadi.nlpsol(name, "ipopt", "nlp.so", mpc.settings.nlpsol_opts)``);
* ``create_nlp`` means to default to ``expand=False`` and MUMPS but builds the dict with
  ``{...}.update(...)`` (None), so only the user's ``nlpsol_opts`` reach ``nlpsol``;
* without ``set_rterm`` setup warns and sleeps 2 s; without an initial guess the first
  ``make_step`` warns and sleeps 5 s (here both are set);
* setup calls numpy on CasADi DMs (CasADi 3.8 prints a FutureWarning, silenced here);
  importing do_mpc warns about its optional features (silenced here);
* ``make_step`` appends to its history with ``np.append`` (a copy per call, growing): the
  history is reset before each timed call so its cost stays constant.
"""

from __future__ import annotations

import time
import warnings
from collections.abc import Callable, Sequence
from dataclasses import replace
from typing import Any, Literal

import casadi as ca
import numpy as np

from rrmpc.agents.auv_mpc import AuvMpc, AuvMpcConfig, _solver_options
from rrmpc.agents.error_model import error_state, tau_from_torque
from rrmpc.agents.solvers import SolverSettings
from rrmpc.models.auv import NF, NX, AuvParams, auv_xdot
from rrmpc.models.integrate import rk4
from rrmpc.models.reference import Reference, SineReference, reference_matrix
from rrmpc.orchestrator.solver_bench import Instance, _restore

NREF = 9  # rows of reference_matrix
Options = Literal["project", "default"]
MISSING = "do-mpc is not installed: pip install 'rrmpc[bench]'"


def _import_do_mpc() -> Any:
    """do_mpc, imported without the warnings it prints about its optional features."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        import do_mpc  # type: ignore[import-not-found,unused-ignore]
    return do_mpc


def dompc_available() -> str | None:
    """Whether do-mpc can be used here.

    Returns
    -------
    str or None
        None if do-mpc imports, else a one-line reason with the install command.
    """
    try:
        _import_do_mpc()
    except ImportError:
        return MISSING
    return None


def prediction_step(x: Any, F: Any, config: AuvMpcConfig, params: AuvParams) -> Any:
    """x(t + delta) of the nominal model (2.5) under F held: `prediction_substeps` RK4 steps.

    The same operations, in the same order, as AuvMpc's prediction in the force formulation.

    Parameters
    ----------
    x : Any
        State at the start of the period (CasADi column or numpy array).
    F : Any
        Torque held over the period.
    config : AuvMpcConfig
        Supplies delta and the number of substeps.
    params : AuvParams
        The AUV's parameters.

    Returns
    -------
    Any
        The predicted state one sampling period later.
    """
    h = config.sample_period_s / config.prediction_substeps

    def f(z: Any, _t: float) -> Any:
        return auv_xdot(z, F, params)

    for i in range(config.prediction_substeps):
        x = rk4(f, x, i * h, h)
    return x


class DompcAuvMpc:
    """do-mpc's MPC of the AUV problem AuvMpc solves, with AuvMpc's warm start per instance.

    Parameters
    ----------
    options : {"project", "default"}
        IPOPT options: AuvMpc's (hard NLP) or do-mpc's defaults with the output silenced.
    config : AuvMpcConfig, optional
        The problem; the default `AuvMpcConfig()` (force formulation) if None.
    params : AuvParams, optional
        The AUV; `AuvParams()` if None.
    reference : Reference, optional
        The reference; `SineReference()` if None (the recorded instances' reference).
    """

    def __init__(self, options: Options = "project", config: AuvMpcConfig | None = None,
                 params: AuvParams | None = None, reference: Reference | None = None) -> None:
        do_mpc = _import_do_mpc()
        self.config = c = config or AuvMpcConfig()
        if c.formulation != "force":
            raise ValueError("the do-mpc peer transcribes the force formulation only")
        self.params = par = params or AuvParams()
        self.reference = reference or SineReference()
        self.options = options
        self.N = N = c.horizon_steps
        # AuvMpc of the same problem: its parameter vector and warm-start shift are reused
        self.helper = AuvMpc(c, par, self.reference)

        model = do_mpc.model.Model("discrete", "SX")
        x = model.set_variable("_x", "x", shape=(NX, 1))
        F = model.set_variable("_u", "F", shape=(NF, 1))
        model.set_variable("_tvp", "ref", shape=(NREF, 1))
        model.set_rhs("x", prediction_step(x, F, c, par))
        model.setup()

        mpc = do_mpc.controller.MPC(model)
        if options == "project":
            nlpsol_opts = _solver_options(c.max_iter, c.tol)
        elif options == "default":
            nlpsol_opts = {}
        else:
            raise ValueError(f"options must be 'project' or 'default', got {options!r}")
        mpc.set_param(n_horizon=N, t_step=c.sample_period_s, n_robust=0, state_discretization="discrete",
                      store_full_solution=False, store_lagr_multiplier=False, store_solver_stats=[],
                      nlpsol_opts=nlpsol_opts)
        if options == "default":
            mpc.settings.supress_ipopt_output()
        Q, R, P = (ca.diag(ca.DM(list(w))) for w in (c.weight_error, c.weight_tau, c.weight_terminal))
        e = error_state(model.x["x"], model.tvp["ref"])
        tau = tau_from_torque(e, model.u["F"], model.tvp["ref"], par)
        lterm = c.sample_period_s * (ca.bilin(Q, e, e) + ca.bilin(R, tau, tau))
        mterm = ca.bilin(P, e, e)
        mpc.set_objective(lterm=lterm, mterm=mterm)
        mpc.set_rterm(rterm=ca.DM(0.0))  # no input-change penalty (set, so do-mpc does not warn and sleep)
        f_lo, f_hi = par.force_bounds
        mpc.bounds["lower", "_u", "F"] = f_lo
        mpc.bounds["upper", "_u", "F"] = f_hi

        template = mpc.get_tvp_template()
        delta = c.sample_period_s

        def tvp_fun(t_now: Any) -> Any:
            t_k = float(np.asarray(t_now).ravel()[0])
            nodes = reference_matrix(self.reference, t_k + delta * np.arange(N + 1))
            for n in range(N + 1):
                template["_tvp", n, "ref"] = nodes[:, n]
            return template

        mpc.set_tvp_fun(tvp_fun)

        # (2.18c) on nodes 1..N with per-node bounds, then (2.18d): do-mpc's low-level hook
        with warnings.catch_warnings():  # do-mpc's bound check calls numpy on a CasADi DM (CasADi 3.8 warns)
            warnings.filterwarnings("ignore", category=FutureWarning, message=r"\s*casadi: a numpy function")
            mpc.prepare_nlp()
        opt_x, opt_p = mpc.opt_x, mpc.opt_p
        E = [error_state(opt_x["_x", n, 0, -1], opt_p["_tvp", n, "ref"]) for n in range(N + 1)]
        bounds = np.repeat([c.state_bound(n) for n in range(1, N + 1)], 3)
        mpc.nlp_cons.append(ca.vertcat(*[E[n][0:3] for n in range(1, N + 1)]))
        mpc.nlp_cons_lb.append(-bounds)
        mpc.nlp_cons_ub.append(bounds)
        mpc.nlp_cons.append(ca.bilin(P, E[N], E[N]))
        mpc.nlp_cons_lb.append(np.array([-np.inf]))
        mpc.nlp_cons_ub.append(np.array([c.terminal_bound]))
        mpc.create_nlp()
        self.mpc = mpc
        n_w = int(mpc.opt_x.shape[0])
        n_g = int(mpc.nlp_cons.shape[0])
        if n_w != self.helper._n_w_hard or n_g != self.helper._hard.n_g:
            raise RuntimeError(f"do-mpc's NLP has {n_w} variables and {n_g} constraints, AuvMpc's "
                               f"{self.helper._n_w_hard} and {self.helper._hard.n_g}")
        # continuity rows (after the 6 initial-condition rows): do-mpc's sign is AuvMpc's negated
        self._g_sign = np.ones(n_g)
        self._g_sign[NX : NX + NX * N] = -1.0

    def prepare(self, inst: Instance) -> tuple[int, np.ndarray]:
        """Write the instance's warm start and time into do-mpc (what AuvMpc.solve would start from).

        Parameters
        ----------
        inst : Instance
            A recorded AuvMpc.solve call (`rrmpc.orchestrator.solver_bench.record_auv_instances`).

        Returns
        -------
        tuple of (int, numpy.ndarray)
            k and the heading-aligned measured state to pass to `step`.
        """
        k, x_measured = inst.args
        h = self.helper
        _restore(h, inst)
        _, x0, _, w0, lam_x0, lam_g0 = h.warm_start(int(k), np.asarray(x_measured, float))
        mpc = self.mpc
        mpc.opt_x_num.master = ca.DM(w0)
        if lam_x0 is not None and lam_g0 is not None:
            mpc.lam_x_num = ca.DM(lam_x0)
            mpc.lam_g_num = ca.DM(self._g_sign * lam_g0)
            mpc.flags["initial_run"] = True  # do-mpc passes lam_x0, lam_g0 only after a first run
        else:
            mpc.flags["initial_run"] = False
        mpc.flags["set_initial_guess"] = True
        mpc.reset_history()  # constant bookkeeping cost per call (do-mpc appends to its history)
        mpc._t0 = np.array([int(k) * self.config.sample_period_s])
        return int(k), x0

    def step(self, x0: np.ndarray) -> tuple[np.ndarray, bool, str]:
        """do-mpc's `make_step` from the prepared warm start.

        Parameters
        ----------
        x0 : numpy.ndarray
            The heading-aligned measured state returned by `prepare`.

        Returns
        -------
        tuple of (numpy.ndarray, bool, str)
            The first torque F(k|k) [N], whether IPOPT succeeded, IPOPT's return status.
        """
        u0 = self.mpc.make_step(x0)
        st = self.mpc.solver_stats
        status = str(st.get("return_status", "unknown"))
        ok = bool(st.get("success", False)) and status in ("Solve_Succeeded", "Solved_To_Acceptable_Level")
        return np.asarray(u0, float).ravel(), ok, status

    def solve_instance(self, inst: Instance) -> tuple[np.ndarray, bool, str]:
        """`prepare` then `step`: do-mpc's first torque for one recorded instance.

        Parameters
        ----------
        inst : Instance
            A recorded AuvMpc.solve call.

        Returns
        -------
        tuple of (numpy.ndarray, bool, str)
            As `step`.
        """
        _, x0 = self.prepare(inst)
        return self.step(x0)


def _stats(ms: Sequence[float]) -> dict[str, float]:
    a = np.asarray(ms, float)
    return {"p50_ms": float(np.percentile(a, 50)), "p99_ms": float(np.percentile(a, 99)), "max_ms": float(a.max())}


def benchmark_dompc(instances: Sequence[Instance], repeats: int = 3,
                    default_path: SolverSettings | None = None) -> dict[str, Any]:
    """Time do-mpc and AuvMpc (IPOPT, and its default path) on the same recorded AUV instances, interleaved.

    Every instance is solved by do-mpc with the project's IPOPT options, by do-mpc with its
    default IPOPT options, by AuvMpc on IPOPT (do-mpc's solver: the like-for-like figure)
    and, with ``default_path``, by AuvMpc on that path, one after the other, `repeats` times
    after an untimed pass. Timing is the wall time (`time.perf_counter`) of the solve call only:
    ``make_step`` for do-mpc (the warm start is written before), ``AuvMpc.solve`` for the
    project (its memory restored before).

    Parameters
    ----------
    instances : sequence of Instance
        From `rrmpc.orchestrator.solver_bench.record_auv_instances` (force formulation, N = 8).
    repeats : int, optional
        Timed passes over the instances.
    default_path : SolverSettings or None, optional
        The AUV scenarios' default solver path, timed beside (None: not timed).

    Returns
    -------
    dict
        ``"dompc"``, ``"rrmpc_ipopt"``: {"p50_ms", "p99_ms", "max_ms"}; ``"ratio_p50"``,
        ``"ratio_p99"``: do-mpc / AuvMpc; ``"max_abs_dF_first_N"``: max over the instances
        both solved to optimality of |F_dompc(k|k) - F_AuvMpc(k|k)| [N]; ``"options"``:
        "project"; ``"compared"``, ``"not_compared"``: instance counts; ``"same_iterations"``:
        compared instances where both took the same IPOPT iterations; ``"dompc_failed"``:
        instances where do-mpc's IPOPT failed; and ``"default_options"``: the same keys for
        do-mpc with its default IPOPT options (against the same AuvMpc timings). With
        ``default_path``: ``"rrmpc_default"`` (its path and the same three figures) and
        ``"ratio_p50_default"``, ``"ratio_p99_default"``: do-mpc (project options) / AuvMpc
        on that path.

    Raises
    ------
    RuntimeError
        If do-mpc is not installed.
    """
    reason = dompc_available()
    if reason is not None:
        raise RuntimeError(reason)
    if not instances:
        raise ValueError("no instances")
    peers = {name: DompcAuvMpc(name) for name in ("project", "default")}
    c, par, ref = peers["project"].config, peers["project"].params, peers["project"].reference
    project = AuvMpc(c, par, ref)

    def run_project(mpc: AuvMpc) -> Callable[[Instance], tuple[float, Any]]:
        def run(inst: Instance) -> tuple[float, Any]:
            _restore(mpc, inst)
            t0 = time.perf_counter()
            sol = mpc.solve(*inst.args)
            return 1e3 * (time.perf_counter() - t0), sol
        return run

    def run_peer(peer: DompcAuvMpc) -> Callable[[Instance], tuple[float, Any]]:
        def run(inst: Instance) -> tuple[float, Any]:
            _, x0 = peer.prepare(inst)
            t0 = time.perf_counter()
            out = peer.step(x0)
            ms = 1e3 * (time.perf_counter() - t0)
            return ms, (*out, int(peer.mpc.solver_stats.get("iter_count", -1)))
        return run

    runners: dict[str, Callable[[Instance], tuple[float, Any]]] = {
        "project": run_peer(peers["project"]), "default": run_peer(peers["default"]), "rrmpc": run_project(project)}
    if default_path is not None:
        runners["rrmpc-default"] = run_project(AuvMpc(replace(c, solver=default_path), par, ref))
    first = {name: [run(inst)[1] for inst in instances] for name, run in runners.items()}  # untimed pass
    times: dict[str, list[float]] = {name: [] for name in runners}
    for _ in range(repeats):
        for inst in instances:
            for name, run in runners.items():
                times[name].append(run(inst)[0])

    base = _stats(times["rrmpc"])
    sols = first["rrmpc"]

    def entry(name: str) -> dict[str, Any]:
        s = _stats(times[name])
        pairs = [(F, it, sol) for (F, ok, _, it), sol in zip(first[name], sols) if ok and sol.status == "optimal"]
        devs = [float(np.max(np.abs(F - sol.torque_sequence[0]))) for F, _, sol in pairs]
        return {"dompc": s, "rrmpc_ipopt": base, "ratio_p50": s["p50_ms"] / base["p50_ms"],
                "ratio_p99": s["p99_ms"] / base["p99_ms"],
                "max_abs_dF_first_N": max(devs) if devs else float("nan"), "options": name,
                "compared": len(devs), "not_compared": len(instances) - len(devs),
                "same_iterations": sum(it == sol.iterations for _, it, sol in pairs),
                "dompc_failed": sum(not ok for _, ok, _, _ in first[name])}

    report = entry("project")
    report["default_options"] = entry("default")
    if default_path is not None:
        d = _stats(times["rrmpc-default"])
        report["rrmpc_default"] = {"path": default_path.path, **d}
        report["ratio_p50_default"] = report["dompc"]["p50_ms"] / d["p50_ms"]
        report["ratio_p99_default"] = report["dompc"]["p99_ms"] / d["p99_ms"]
    return report


__all__ = ["MISSING", "DompcAuvMpc", "benchmark_dompc", "dompc_available", "prediction_step"]
