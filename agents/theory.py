"""The conditions of chapter 3's theorems, computed and checked for a fleet scenario.

`check_conditions(scenario_data)` is the one place that decides whether a scenario is
covered by the theory; `rrmpc design` prints it and every vehicle controller logs a
WARNING per violated condition at start-up (agents.node). `design_report` adds every
quantity of the design beside the thesis's printed value.

Condition ids (stable; `source` says whether the thesis states it or we derived it):

  asm6.input             Assumption 6, 2nd bullet: K x in U on Omega(eps)        thesis
  asm6.decrease          Assumption 6, 1st bullet: V(f(x,-Kx)) - V(x) <= -|x|^2_Q* thesis
  asm6.omega_in_X        Omega(eps) inside X                                      thesis
  asm8.x0_feasible       Assumption 8: P_i feasible from x_i(0) (phase-1 NLP)     thesis
  thm1.xi_interval (3.21a)   scenario xi inside (3.21a)                           thesis
  thm1.zeta_bound (3.21b)    scenario zeta >= (3.21b)                             thesis
  thm1.xi_r2_exact       (R2) of the proof with V's squared decrease:              derived
                         xi >= sqrt(1 - lambda_min(P^-1 Q*)) (the thesis's lower
                         bound in (3.21a) drops the square and is not sufficient)
  thm1.terminal_in_ball  (R3) at n = N_p-1 for the candidate's last state:         derived
                         Omega(eps) inside the ball (1 - (N_p-1) zeta/N_p) c
  thm2.beta_interval     Theorem 2: the beta interval is not empty               thesis
  thm2.coupling (3.24)   sum_j lambda_max(Q_ji) c_j(k_S) < eps^2 lambda_min(Q) - B  thesis
                         for every k_S = 0..N_a
  thm2.coupling_3.27     the same with (3.27)'s right side                         derived
                         eps^2 lambda_min(Q)/lambda_max(P) - B, which the proof uses
  thm2.omega_star_in_terminal  Omega* inside Omega(eps)                            derived
  rem7.xi_interval       Remark 7's xi interval (fused constraint)                thesis
  rem7.coupling          (3.24) with Remark 7's c_j (fused constraint)            thesis

`applies` marks the conditions of the scenario's method, by its ``constraint`` axis: thm1.*
for "robust" (proposed, robust-only, ...), rem7.* for "fused" (its replacements of
(3.21a)-(3.21b) and c_j), neither for "untightened" or "terminal-only" (the standard DMPC:
the theorems do not cover it).

(3.24) as printed divides by c_j and sums c_j over j inside; we read c_j per neighbour j
(the summand for j), so the condition is the T3 bound of the proof:
sum_j lambda_max(Q_ji) c_j < eps_i^2 lambda_min(Q_i) - B_i. With one neighbour (the
thesis's graph) both readings coincide. Remark 7's c_j is taken as printed with the
factor lambda_max(Q_ji^{1/2}) of its last term dropped, as (3.24)'s c_j factors it out.

k_S = k - k_s_ji is 1 without attack and d + 1 after d lost packets; the issue asks for
k_S = 0..N_a and that is what is evaluated (the worst k_S decides).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from rrmpc.agents.fleet_design import VehicleDesign, clyap
from rrmpc.scenario import Scenario, as_scenario

# Section 3.5.1's printed values (None: the thesis prints none).
THESIS: dict[str, Any] = {
    "K": [0.80, 1.62],
    "P": [[2.23, 0.63], [0.63, 4.69]],
    "eps": 0.70,
    "L_f": [1.17, 1.17, 1.16, 1.16],
    "zeta": 0.25,
    "xi": 0.91,
    "Q_ji": 0.022,
    "N_p": 10,
}

#: The constraints the theorems cover (Theorem 1 for robust, Remark 7 for fused).
COVERED_CONSTRAINTS = ("robust", "fused")


@dataclass(frozen=True)
class Condition:
    """One checked condition of one agent."""

    id: str
    agent: int
    ok: bool
    detail: str
    source: str = "thesis"  # "thesis" | "derived"
    applies: bool = True  # belongs to the scenario's method

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


# --------------------------------------------------------------------------- pure formulas
def _lam(M: np.ndarray) -> tuple[float, float]:
    w = np.linalg.eigvalsh(np.asarray(M, float))
    return float(w[0]), float(w[-1])


def bound_B(L: float, rho: float, Q: np.ndarray, zeta: float, c: float, N: int) -> float:
    """B_i of Theorem 2: sum_{n=1}^{N-1} (L^{n-1} rho lmax(Q^1/2) + 2 (1 - n zeta/N) c) L^{n-1} rho lmax(Q^1/2)."""
    q = math.sqrt(_lam(Q)[1])
    return float(sum((L ** (n - 1) * rho * q + 2 * (1 - n * zeta / N) * c) * (L ** (n - 1) * rho * q) for n in range(1, N)))


def bound_c_j(k_S: int, N: int, L_i: float, rho: float, c_i: float, zeta_i: float, xi_i: float, eps_i: float,
              lmin_sqrtP_i: float, c_j: float, zeta_j: float, xi_j: float, eps_j: float, lmin_sqrtP_j: float) -> float:
    """c_j of Theorem 2 for one neighbour j at k_S (the summand of (3.24)'s c_j for j)."""
    total = 0.0
    for n in range(0, max(N - k_S, 0)):
        total += ((c_i + c_j - (n + 1) / N * (zeta_j * c_j + zeta_i * c_i) - k_S / N * zeta_j * c_j) + L_i ** n * rho) ** 2
    for n in range(max(N - k_S, 0), N):
        total += (xi_j * eps_j / lmin_sqrtP_j + (1 - (n + 1) / N * zeta_i) * c_i + L_i ** n * rho) ** 2
    total += (eps_j / lmin_sqrtP_j + xi_i * eps_i / lmin_sqrtP_i) ** 2
    return float(total)


def fused_Xi(n: int, N: int, c: float, xi: float, eps: float, lmin_sqrtP: float) -> float:
    """Remark 7: Xi(xi, n) = (1 - n/N) c xi lambda_min(P^1/2) + (n/N) xi eps."""
    return (1 - n / N) * c * xi * lmin_sqrtP + n / N * xi * eps


def bound_c_j_fused(N: int, L_i: float, rho: float, xi_i: float, eps_i: float, c_i: float, lmin_sqrtP_i: float,
                    xi_j: float, eps_j: float, c_j: float, lmin_sqrtP_j: float) -> float:
    """Remark 7's c_j for one neighbour j."""
    total = sum((fused_Xi(n + 1, N, c_i, xi_i, eps_i, lmin_sqrtP_i) + fused_Xi(n + 1, N, c_j, xi_j, eps_j, lmin_sqrtP_j)
                 + L_i ** n * rho) ** 2 for n in range(N))
    total += (eps_j / lmin_sqrtP_j + xi_i * eps_i / lmin_sqrtP_i) ** 2
    return float(total)


def theorem_quantities(P: np.ndarray, Q: np.ndarray, Q_star: np.ndarray, eps: float, L: float, rho: float, c: float,
                       N: int) -> dict[str, Any]:
    """The single-agent bounds of Theorems 1-2 and Remark 7 from (P, Q, Q*, eps, L_f, rho, c, N_p)."""
    lminP, lmaxP = _lam(P)
    lminQs, _ = _lam(Q_star)
    sq = math.sqrt(lmaxP)
    xi_lo = sq / (sq + math.sqrt(lminQs))
    xi_hi = 1.0 - rho * sq * L ** (N - 1) / eps
    beta_lo = 2.0 * lmaxP ** 1.5 * rho / (eps * lminQs)
    gen = np.linalg.eigvals(np.linalg.solve(P, Q_star)).real  # lambda(P^-1 Q*)
    return {
        "lambda_P": [lminP, lmaxP],
        "lambda_min_Q_star": lminQs,
        "xi_interval": [xi_lo, xi_hi],
        "xi_lower_r2_exact": math.sqrt(max(1.0 - float(np.min(gen)), 0.0)),
        "zeta_lower": N * rho * L ** (N - 1) / c,
        "beta_interval": [beta_lo, xi_lo],
        "omega_star_level": (1.0 + lminQs / lmaxP) * beta_lo * eps ** 2,
        "fused_xi_interval": [math.sqrt(N * sq * L ** (N - 1) * rho / (eps + c * sq)), xi_hi],
        "terminal_radius": eps / math.sqrt(lminP),  # max ||x|| on Omega(eps)
    }


def lyapunov_13(A_c: np.ndarray, B_c: np.ndarray, K: np.ndarray, Q_star: np.ndarray, kappa: float) -> np.ndarray:
    """P of (1.3): (A_c - B_c K + kappa I)^T P + P (A_c - B_c K + kappa I) = -Q* (u = -K x)."""
    Ak = A_c - B_c @ K.reshape(1, -1) + kappa * np.eye(A_c.shape[0])
    return clyap(Ak, Q_star)


def p13_comparison(design: VehicleDesign, n_kappa: int = 400) -> dict[str, Any]:
    """(1.3) with the continuous-time linearisation: vehicle_step is the explicit Euler step
    x+ = x + T_c f_c(x, u), so A_c = (A - I)/T_c, B_c = B/T_c exactly (still from the CasADi
    Jacobians). kappa in (0, -max Re lambda(A_c - B_c K)); returned: P at the middle of that
    interval, and the kappa whose P is closest (Frobenius) to the printed P."""
    T = design.params.sample_period_s
    A_c = (design.A - np.eye(2)) / T
    B_c = design.B / T
    spec = float(np.max(np.linalg.eigvals(A_c - B_c @ design.K).real))
    kmax = -spec
    printed = np.array(THESIS["P"])
    kappas = np.linspace(0.0, kmax, n_kappa + 2)[1:-1]
    dists = [float(np.linalg.norm(lyapunov_13(A_c, B_c, design.K, design.Q_star, k) - printed)) for k in kappas]
    best = int(np.argmin(dists))
    mid = 0.5 * kmax
    return {
        "A_c": A_c.tolist(), "B_c": B_c.ravel().tolist(), "kappa_interval": [0.0, kmax],
        "kappa_mid": mid, "P_at_kappa_mid": lyapunov_13(A_c, B_c, design.K, design.Q_star, mid).tolist(),
        "kappa_best_fit": float(kappas[best]),
        "P_best_fit": lyapunov_13(A_c, B_c, design.K, design.Q_star, float(kappas[best])).tolist(),
        "best_fit_frobenius_distance": dists[best],
    }


# --------------------------------------------------------------------------- scenario-level
def _fmt(v: float) -> str:
    return f"{v:.4g}"


def _agent_inputs(scn: Scenario) -> dict[str, Any]:
    from rrmpc.agents.build import fleet_n_a

    fleet = scn.fleet_config
    return {"N": int(fleet.horizon_steps), "zeta": float(fleet.zeta), "xi": float(fleet.xi),
            "w": float(fleet.coupling_weight), "Q": np.diag(fleet.q_diag), "n_a": fleet_n_a(scn),
            "method": scn.method, "constraint": scn.composition["constraint"]}


def coupling_bounds(scn: Scenario | dict[str, Any], designs: dict[int, VehicleDesign], i: int) -> dict[str, Any]:
    """B_i, c_j(k_S) per neighbour j and k_S = 0..N_a, (3.24) and its (3.27) form, Remark 7's c_j.

    `scn` is a fleet Scenario (or its resolved tree)."""
    scn = as_scenario(scn)
    s = _agent_inputs(scn)
    N, zeta, xi, w = s["N"], s["zeta"], s["xi"], s["w"]
    di = designs[i]
    nbrs = list(scn.fleet_config.vehicles[i - 1].neighbors)
    lmin_i = di.lambda_min_sqrt_P
    B = bound_B(di.lipschitz, di.rho, s["Q"], zeta, di.c, N)
    cj: dict[int, list[float]] = {}
    cj_fused: dict[int, float] = {}
    for j in nbrs:
        dj = designs[j]
        cj[j] = [bound_c_j(k, N, di.lipschitz, di.rho, di.c, zeta, xi, di.eps, lmin_i, dj.c, zeta, xi, dj.eps,
                           dj.lambda_min_sqrt_P) for k in range(0, s["n_a"] + 1)]
        cj_fused[j] = bound_c_j_fused(N, di.lipschitz, di.rho, xi, di.eps, di.c, lmin_i, xi, dj.eps, dj.c,
                                      dj.lambda_min_sqrt_P)
    lmin_Q = _lam(s["Q"])[0]
    lmaxP = _lam(di.P)[1]
    rhs = di.eps ** 2 * lmin_Q - B
    rhs_327 = di.eps ** 2 * lmin_Q / lmaxP - B
    worst = max((sum(w * cj[j][k] for j in nbrs) for k in range(s["n_a"] + 1)), default=0.0)
    sum_c = max((sum(cj[j][k] for j in nbrs) for k in range(s["n_a"] + 1)), default=0.0)
    fused_lhs = sum(w * cj_fused[j] for j in nbrs)
    return {
        "neighbours": nbrs, "B": B, "c_j": {str(j): v for j, v in cj.items()}, "k_S": list(range(s["n_a"] + 1)),
        "c_j_fused": {str(j): v for j, v in cj_fused.items()},
        "sum_lambda_max_Q_ji": w * len(nbrs),
        "lhs_worst": worst, "rhs_3_24": rhs, "rhs_3_27": rhs_327, "lhs_fused": fused_lhs,
        "max_uniform_Q_ji_3_24": (rhs / sum_c) if sum_c > 0 else math.inf,
        "max_uniform_Q_ji_3_27": (rhs_327 / sum_c) if sum_c > 0 else math.inf,
    }


def check_conditions(scenario: Scenario | dict[str, Any], designs: dict[int, VehicleDesign] | None = None,
                     agents: Sequence[int] | None = None, initial_feasibility: bool = True) -> list[Condition]:
    """Every condition of module docstring for the given agents (default all) of a fleet scenario.

    `scenario` is a Scenario (or its resolved tree). `designs` maps agent id -> VehicleDesign
    (from agents.build.vehicle_design_of when missing: computed once per process, or read from
    the run's design directory; a neighbour's design is needed for thm2/rem7).
    """
    from rrmpc.agents.build import vehicle_design_of

    scn = as_scenario(scenario)
    if scn.system != "fleet":
        raise ValueError("the conditions of chapter 3 apply to fleet scenarios")
    fleet = scn.fleet_config
    vehicles = fleet.vehicles
    agents = list(range(1, len(vehicles) + 1)) if agents is None else list(agents)
    designs = dict(designs or {})
    for i in agents:
        for j in [i, *vehicles[i - 1].neighbors]:
            if j not in designs:
                designs[j] = vehicle_design_of(fleet, j)
    s = _agent_inputs(scn)
    constraint, N, zeta, xi = s["constraint"], s["N"], s["zeta"], s["xi"]
    thm1, rem7 = constraint == "robust", constraint == "fused"
    covered = constraint in COVERED_CONSTRAINTS
    out: list[Condition] = []
    for i in agents:
        d = designs[i]
        chk = d.eps_check
        q = theorem_quantities(d.P, d.Q, d.Q_star, d.eps, d.lipschitz, d.rho, d.c, N)
        add = lambda cid, ok, detail, source="thesis", applies=True, i=i: out.append(  # noqa: E731
            Condition(cid, i, bool(ok), detail, source, bool(applies)))
        add("asm6.input", chk.input_excess <= 0,
            f"max |K x| - u_max on Omega(eps={_fmt(d.eps)}) = {_fmt(chk.input_excess)} (u_max {_fmt(d.input_limit)})")
        add("asm6.decrease", chk.decrease_excess <= 1e-12,
            f"max [V(f(x,-Kx)) - V(x) + |x|^2_Q*]/|x|^2 on Omega(eps={_fmt(d.eps)}) = {chk.decrease_excess:.3e} (must be <= 0)")
        add("asm6.omega_in_X", chk.box_excess <= 0,
            f"max over Omega(eps={_fmt(d.eps)}) of |s| - s_max, |v| - v_max = {_fmt(chk.box_excess)}")
        if initial_feasibility:
            from rrmpc.agents.region import RegionKind, first_problem_feasibility, region_kind
            from rrmpc.models.fleet import vehicle_params

            kind: RegionKind | None = None if constraint == "terminal-only" else region_kind(constraint)
            x0 = np.array(vehicles[i - 1].initial_state, float)
            if kind is not None:
                viol = first_problem_feasibility(vehicle_params(fleet)[i - 1], d, kind, N, zeta, xi).violation(x0)
                add("asm8.x0_feasible", viol <= 1e-7,
                    f"P_{i} ({kind}) from x({i})(0) = {x0.tolist()}: least largest relative violation {viol:.3g}")
        lo, hi = q["xi_interval"]
        add("thm1.xi_interval (3.21a)", lo <= xi <= hi, f"xi = {_fmt(xi)}, (3.21a) interval [{_fmt(lo)}, {_fmt(hi)}]",
            applies=thm1)
        add("thm1.zeta_bound (3.21b)", zeta >= q["zeta_lower"], f"zeta = {_fmt(zeta)} >= {_fmt(q['zeta_lower'])} needed",
            applies=thm1)
        add("thm1.xi_r2_exact", xi >= q["xi_lower_r2_exact"],
            f"xi = {_fmt(xi)} >= sqrt(1 - lambda_min(P^-1 Q*)) = {_fmt(q['xi_lower_r2_exact'])} needed for (R2)",
            source="derived", applies=thm1)
        ball = (1 - (N - 1) * zeta / N) * d.c
        add("thm1.terminal_in_ball", q["terminal_radius"] <= ball,
            f"max |x| on Omega(eps) = {_fmt(q['terminal_radius'])} <= (1-(N_p-1)zeta/N_p)c = {_fmt(ball)} needed for (R3)",
            source="derived", applies=thm1)
        blo, bhi = q["beta_interval"]
        add("thm2.beta_interval", blo <= bhi, f"beta interval [{_fmt(blo)}, {_fmt(bhi)}]", applies=covered)
        cb = coupling_bounds(scn, designs, i)
        add("thm2.coupling (3.24)", cb["lhs_worst"] < cb["rhs_3_24"],
            f"need sum_j lambda_max(Q_ji) c_j = {_fmt(cb['lhs_worst'])} (worst k_S in 0..{s['n_a']}) < "
            f"eps^2 lambda_min(Q) - B = {_fmt(cb['rhs_3_24'])}; admissible lambda_max(Q_ji) < "
            f"{_fmt(cb['max_uniform_Q_ji_3_24'])}, scenario {_fmt(s['w'])}", applies=thm1)
        add("thm2.coupling_3.27", cb["lhs_worst"] < cb["rhs_3_27"],
            f"need sum_j lambda_max(Q_ji) c_j = {_fmt(cb['lhs_worst'])} < eps^2 lambda_min(Q)/lambda_max(P) - B = "
            f"{_fmt(cb['rhs_3_27'])}; admissible lambda_max(Q_ji) < {_fmt(cb['max_uniform_Q_ji_3_27'])}",
            source="derived", applies=thm1 or rem7)
        add("thm2.omega_star_in_terminal", q["omega_star_level"] <= d.eps ** 2,
            f"Omega* level {_fmt(q['omega_star_level'])} <= eps^2 = {_fmt(d.eps ** 2)}", source="derived",
            applies=covered)
        flo, fhi = q["fused_xi_interval"]
        add("rem7.xi_interval", flo <= xi <= fhi, f"xi = {_fmt(xi)}, Remark 7 interval [{_fmt(flo)}, {_fmt(fhi)}]",
            applies=rem7)
        add("rem7.coupling", cb["lhs_fused"] < cb["rhs_3_24"],
            f"need sum_j lambda_max(Q_ji) c_j(Remark 7) = {_fmt(cb['lhs_fused'])} < eps^2 lambda_min(Q) - B = "
            f"{_fmt(cb['rhs_3_24'])}", applies=rem7)
    return out


def violated(conditions: Sequence[Condition]) -> list[Condition]:
    """The failing conditions of the scenario's method."""
    return [c for c in conditions if c.applies and not c.ok]


def _agent_ranges(agents: Sequence[int]) -> str:
    """1,2,3,5 -> "1-3, 5"."""
    runs: list[list[int]] = []
    for a in sorted(set(agents)):
        if runs and a == runs[-1][1] + 1:
            runs[-1][1] = a
        else:
            runs.append([a, a])
    return ", ".join(str(lo) if lo == hi else f"{lo}-{hi}" for lo, hi in runs)


def run_findings(scenario_data: Scenario | dict[str, Any], designs: Sequence[VehicleDesign]) -> dict[str, Any]:
    """The theory checks of a whole run, once: every condition of the scenario's method on
    every agent, and one summary line naming the failing ones (grouped by condition).

    Parameters
    ----------
    scenario_data : Scenario or dict
        A fleet scenario.
    designs : sequence of VehicleDesign
        Every agent's terminal ingredients, in agent order.

    Returns
    -------
    dict
        ``conditions`` (every `Condition` as a dict), ``violated`` (``[{id, source, agents,
        detail}]``, the detail of the first failing agent), ``checked`` (how many distinct
        conditions apply) and ``summary`` (one line).
    """
    dmap = {i: d for i, d in enumerate(designs, start=1)}
    conds = check_conditions(scenario_data, dmap)
    applying = sorted({c.id for c in conds if c.applies})
    failing: dict[str, list[Condition]] = {}
    for c in violated(conds):
        failing.setdefault(c.id, []).append(c)
    groups: list[dict[str, Any]] = [{"id": cid, "source": cs[0].source, "agents": [c.agent for c in cs],
                                     "detail": cs[0].detail} for cid, cs in failing.items()]
    if not groups:
        summary = f"theory checks: all {len(applying)} conditions of the method hold on every agent (1-{len(designs)})"
    else:
        named = "; ".join(
            f"{cid}{'' if cs[0].source == 'thesis' else f' ({cs[0].source})'} on agent{'s' if len(cs) > 1 else ''} "
            f"{_agent_ranges([c.agent for c in cs])}" for cid, cs in failing.items())
        summary = (f"theory checks: {len(groups)} of {len(applying)} conditions fail, so the theorems do not cover "
                   f"this run (it still runs): {named}")
    return {"checked": len(applying), "conditions": [c.to_dict() for c in conds], "violated": groups,
            "summary": summary}


# --------------------------------------------------------------------------- the full report
def _m(a: np.ndarray) -> list:
    return np.asarray(a, float).tolist()


def design_report(scenario_data: Scenario | dict[str, Any], designs: list[VehicleDesign] | None = None) -> dict[str, Any]:
    """Every design quantity per vehicle, beside the thesis's value, and every condition."""
    from rrmpc.agents.build import fleet_designs
    from rrmpc.agents.fleet_design import design_vehicle
    from rrmpc.models.fleet import vehicle_params

    scn = as_scenario(scenario_data)
    fleet = scn.fleet_config
    designs = designs or fleet_designs(fleet)
    dmap = {i: d for i, d in enumerate(designs, start=1)}
    s = _agent_inputs(scn)
    params = vehicle_params(fleet)
    conds = check_conditions(scn, dmap)
    agents = []
    for i, d in enumerate(designs, start=1):
        auto = design_vehicle(params[i - 1], Q=d.Q, R=d.R, rho=d.rho, K=d.K, horizon_steps=s["N"])
        q = theorem_quantities(d.P, d.Q, d.Q_star, d.eps, d.lipschitz, d.rho, d.c, s["N"])
        P1 = d.P / d.lyapunov_margin
        P_th = np.array(THESIS["P"])
        Ak = d.A - d.B @ d.K
        q_th = theorem_quantities(P_th, d.Q, d.Q_star, THESIS["eps"],
                                  THESIS["L_f"][i - 1] if i <= 4 else d.lipschitz, d.rho, d.c, s["N"])
        agents.append({
            "agent": i,
            "A": _m(d.A), "B": _m(d.B.ravel()),
            "K": {"ours": _m(d.K.ravel()), "thesis": THESIS["K"], "source": "gain_k" if fleet.gain_k is not None else "DLQR"},
            "P": {"ours": _m(d.P), "kappa_margin": d.lyapunov_margin, "ours_kappa_1": _m(P1), "thesis": THESIS["P"],
                  "thesis_residual_eigs": _m(np.linalg.eigvalsh(Ak.T @ P_th @ Ak - P_th + d.Q_star)),
                  "thesis_decrease_W_eigs": _m(np.linalg.eigvalsh(P_th - Ak.T @ P_th @ Ak))},
            "P_1_3": p13_comparison(d),
            "Q_star": _m(d.Q_star),
            "eps": {"scenario": d.eps, "setting": "auto" if fleet.epsilon is None else fleet.epsilon, "largest_verified": auto.eps,
                    "limits": dict(auto.eps_limits), "thesis": THESIS["eps"]},
            "L_f": {"ours": d.lipschitz, "thesis": THESIS["L_f"][i - 1] if i <= 4 else None},
            "c": d.c, "rho": d.rho, "u_max": d.input_limit, "N_a": s["n_a"], "N_p": s["N"],
            "xi": {"scenario": s["xi"], "thesis": THESIS["xi"], "interval_3_21a": q["xi_interval"],
                   "lower_r2_exact": q["xi_lower_r2_exact"], "interval_with_thesis_P_eps_Lf": q_th["xi_interval"]},
            "zeta": {"scenario": s["zeta"], "thesis": THESIS["zeta"], "lower_3_21b": q["zeta_lower"],
                     "lower_with_thesis_Lf": q_th["zeta_lower"]},
            "beta_interval": q["beta_interval"], "beta_interval_with_thesis_P_eps": q_th["beta_interval"],
            "omega_star_level": q["omega_star_level"], "omega_star_level_with_thesis_P_eps": q_th["omega_star_level"],
            "fused_xi_interval": q["fused_xi_interval"],
            "Q_ji": {"scenario": s["w"], "thesis": THESIS["Q_ji"]},
            "coupling": coupling_bounds(scn, dmap, i),
        })
    return {
        "scenario": scn.name, "method": s["method"], "composition": scn.composition.as_dict(),
        "N_p": s["N"], "N_a": s["n_a"],
        "agents": agents,
        "conditions": [c.to_dict() for c in conds],
        "violated": [c.to_dict() for c in violated(conds)],
    }


__all__ = ["THESIS", "Condition", "bound_B", "bound_c_j", "bound_c_j_fused", "check_conditions", "coupling_bounds",
           "design_report", "fused_Xi", "lyapunov_13", "p13_comparison", "run_findings",
           "theorem_quantities", "violated"]
