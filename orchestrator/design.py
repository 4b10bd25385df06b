"""`rrmpc design SCENARIO [--json] [--out DIR] [--grid N] [--campaign N --seed S [--workers N]]`: chapter 3's theory.

1. The design table: every quantity of chapter 3 per vehicle beside the thesis's printed
   value, and pass/fail of every condition (agents.theory.check_conditions, the same
   function the vehicle controllers call at start-up).
2. The region of attraction of the first hard P_i (Assumption 8) on an (s, v) grid for the
   three robustness constraints (agents.region), figure `region_of_attraction.png`, areas
   in `design.json`.
3. With --campaign N: N closed loops **in-process** through the pure cores
   (orchestrator.harness.run_in_process, the oracle the Zenoh runs are tested
   against), each on a modified copy of the scenario: initial states drawn inside the
   computed region of the scenario method's constraint, a random sinusoidal disturbance
   per vehicle with amplitude <= rho_i, and an independent random frequency-duration
   attack (Assumption 7) on every neighbour edge with ceil(alpha/(1-gamma)) <= N_a. The
   controllers keep the base scenario's design (K, P, eps; rho = the scenario's bound), so
   the promises are those of the base scenario's conditions. A run with a hard-infeasible
   solve while Theorem 1's conditions hold, or not ending in Omega_i* while Theorem 2's
   also hold, is a counterexample and is saved as a runnable scenario TOML. The campaign
   is a sweep on the sweep engine (orchestrator.sweep.run_tasks): the N scenarios are
   drawn here, each closed loop is one Dask task (`campaign_loop`; an embedded
   LocalCluster with a worker per core by default, --workers N, --scheduler ADDR), and
   each finished run is cached in `campaign-cache/`, so a campaign into the same --out
   resumes; `campaign.json` is the same whatever ran it.
"""

from __future__ import annotations

import copy
import json
import math
import time
from pathlib import Path
from typing import Any

import numpy as np

from rrmpc.agents.region import RegionKind, region_kind
from rrmpc.scenario import Scenario, scenario_from_dict
from rrmpc.wire.errors import DesignError


def _jsonable(v: Any) -> Any:
    if isinstance(v, dict):
        return {str(k): _jsonable(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_jsonable(x) for x in v]
    if isinstance(v, (np.floating, float)):
        f = float(v)
        return f if math.isfinite(f) else (None if math.isnan(f) else ("inf" if f > 0 else "-inf"))
    if isinstance(v, np.integer):
        return int(v)
    if isinstance(v, np.bool_):
        return bool(v)
    if isinstance(v, np.ndarray):
        return _jsonable(v.tolist())
    return v


# --------------------------------------------------------------------------- regions
def regions(scn: Scenario, designs: list, grid: int = 41, kinds: tuple[RegionKind, ...] | None = None) -> dict[int, dict]:
    """{agent: {kind: RegionGrid}} for the three constraint types (or `kinds`)."""
    from rrmpc.agents.region import KINDS, FirstProblemFeasibility
    from rrmpc.models.fleet import vehicle_params

    fleet = scn.data["fleet"]
    params = vehicle_params(scn.fleet_config)
    out: dict[int, dict] = {}
    for i, d in enumerate(designs, start=1):
        out[i] = {}
        for kind in kinds or KINDS:
            chk = FirstProblemFeasibility(params[i - 1], d, kind, fleet["horizon_steps"], fleet["zeta"], fleet["xi"])
            out[i][kind] = (chk.grid(grid, grid), chk)
    return out


def region_summary(regs: dict[int, dict], scn: Scenario) -> dict[str, Any]:
    from rrmpc.agents.region import KIND_LABELS, box_area
    from rrmpc.models.fleet import vehicle_params

    params = vehicle_params(scn.fleet_config)
    agents = {}
    for i, by_kind in regs.items():
        area = box_area(params[i - 1])
        a = {kind: g.area(area) for kind, (g, _) in by_kind.items()}
        origin = {}
        for kind, (_grid, chk) in by_kind.items():
            origin[kind] = bool(chk.feasible(np.zeros(2)))
        order = sorted(a, key=lambda k: -a[k])
        only = {f"{k1}_not_{k2}": float(np.mean(g1.feasible & ~g2.feasible)) * area
                for k1, (g1, _) in by_kind.items() for k2, (g2, _) in by_kind.items() if k1 != k2}
        agents[str(i)] = {"area_m_mps": a, "fraction_of_X": {k: g.fraction for k, (g, _) in by_kind.items()},
                          "origin_feasible": origin, "ordering": " >= ".join(order),
                          "set_difference_area_m_mps": only}
    n = next(iter(regs.values()))
    g0 = next(iter(n.values()))[0]
    return {"grid": [int(g0.s_grid.size), int(g0.v_grid.size)], "box_area_m_mps": box_area(params[0]),
            "labels": {k: KIND_LABELS[k] for k in next(iter(regs.values()))},
            "area_definition": "feasible fraction of the grid points times the area of X",
            "feasibility": "phase-1 NLP (min of the largest relative violation), first P_i, neighbour sequences zero",
            "agents": agents}


def region_figure(regs: dict[int, dict], scn: Scenario, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Patch

    from rrmpc.agents.region import KIND_LABELS

    m = len(regs)
    cols = min(m, 4)
    rows = int(math.ceil(m / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols, 4.0 * rows), squeeze=False)
    colours = {"shrinking": "tab:blue", "proposed": "tab:orange", "fused": "tab:green"}
    hatches = {"shrinking": "//", "proposed": "\\\\", "fused": ".."}
    for idx, (i, by_kind) in enumerate(regs.items()):
        ax = axes[idx // cols][idx % cols]
        for kind, (g, _) in by_kind.items():
            S, V = np.meshgrid(g.s_grid, g.v_grid, indexing="ij")
            ax.contourf(S, V, g.feasible.astype(float), levels=[0.5, 1.5], colors=[colours.get(kind, "grey")],
                        alpha=0.25)
            ax.contour(S, V, g.feasible.astype(float), levels=[0.5], colors=[colours.get(kind, "grey")],
                       linewidths=1.6)
        x0 = scn.data["fleet"]["vehicles"][i - 1]["initial_state"]
        ax.plot(*x0, "k*", ms=10)
        ax.set_title(f"vehicle {i}")
        ax.set_xlabel("s [m]")
        ax.set_ylabel("v [m/s]")
        ax.set_xlim(g.s_grid[0], g.s_grid[-1])
        ax.set_ylim(g.v_grid[0], g.v_grid[-1])
        ax.set_aspect("equal")
    for idx in range(m, rows * cols):
        axes[idx // cols][idx % cols].axis("off")
    handles = [Patch(facecolor=colours[k], alpha=0.4, edgecolor=colours[k], hatch=hatches[k], label=KIND_LABELS[k])
               for k in next(iter(regs.values()))]
    handles.append(plt.Line2D([], [], marker="*", color="k", ls="", label="x_i(0)"))
    fig.legend(handles=handles, loc="lower center", ncol=len(handles), frameon=False)
    fig.suptitle(f"{scn.name}: feasible set of the first P_i (Assumption 8)")
    fig.tight_layout(rect=(0, 0.07, 1, 0.95))
    fig.savefig(path, dpi=110)
    plt.close(fig)


# --------------------------------------------------------------------------- table
def _f(v: Any, nd: int = 4) -> str:
    if v is None:
        return "-"
    if isinstance(v, str):
        return v
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_f(x, nd) for x in v) + "]"
    return f"{float(v):.{nd}g}"


def table_rows(report: dict[str, Any]) -> list[tuple[str, str, list[str]]]:
    """(quantity, thesis, [value per agent])."""
    A = report["agents"]
    rows: list[tuple[str, str, list[str]]] = []

    def row(name: str, thesis: Any, get) -> None:  # noqa: ANN001
        rows.append((name, _f(thesis), [_f(get(a)) for a in A]))

    row("A (linearisation)", None, lambda a: a["A"])
    row("B", None, lambda a: a["B"])
    row(f"K ({A[0]['K']['source']}, u=-Kx)", A[0]["K"]["thesis"], lambda a: a["K"]["ours"])
    row(f"P (Asm 6, kappa={A[0]['P']['kappa_margin']})", A[0]["P"]["thesis"], lambda a: a["P"]["ours"])
    row("P (1.3) kappa=mid", None, lambda a: a["P_1_3"]["P_at_kappa_mid"])
    row("P (1.3) best fit kappa", None, lambda a: a["P_1_3"]["kappa_best_fit"])
    row("P (1.3) best-fit |dP|_F", None, lambda a: a["P_1_3"]["best_fit_frobenius_distance"])
    row("eps (scenario)", A[0]["eps"]["thesis"], lambda a: a["eps"]["scenario"])
    row("eps largest verified", None, lambda a: a["eps"]["largest_verified"])
    row("L_f", None, lambda a: a["L_f"]["ours"])
    rows[-1] = ("L_f", _f([a["L_f"]["thesis"] for a in A]), rows[-1][2])
    row("c_i", None, lambda a: a["c"])
    row("rho", None, lambda a: a["rho"])
    row("u_max [m/s^2]", None, lambda a: a["u_max"])
    row("N_a", None, lambda a: a["N_a"])
    row("xi (scenario)", A[0]["xi"]["thesis"], lambda a: a["xi"]["scenario"])
    row("xi interval (3.21a)", None, lambda a: a["xi"]["interval_3_21a"])
    row("xi lower, (R2) exact", None, lambda a: a["xi"]["lower_r2_exact"])
    row("zeta (scenario)", A[0]["zeta"]["thesis"], lambda a: a["zeta"]["scenario"])
    row("zeta lower (3.21b)", None, lambda a: a["zeta"]["lower_3_21b"])
    row("beta interval (Thm 2)", None, lambda a: a["beta_interval"])
    row("Omega* level", None, lambda a: a["omega_star_level"])
    row("B_i", None, lambda a: a["coupling"]["B"])
    row("c_j(k_S=0..N_a)", None, lambda a: [v for vs in a["coupling"]["c_j"].values() for v in vs])
    row("Q_ji = w I", A[0]["Q_ji"]["thesis"], lambda a: a["Q_ji"]["scenario"])
    row("(3.24) max lambda_max(Q_ji)", None, lambda a: a["coupling"]["max_uniform_Q_ji_3_24"])
    row("(3.27) max lambda_max(Q_ji)", None, lambda a: a["coupling"]["max_uniform_Q_ji_3_27"])
    row("xi interval (Remark 7)", None, lambda a: a["fused_xi_interval"])
    row("c_j Remark 7", None, lambda a: list(a["coupling"]["c_j_fused"].values()))
    if "regions" in report:
        for kind in report["regions"]["labels"]:
            rows.append((f"RoA area {kind} [m*m/s]", "-",
                         [_f(report["regions"]["agents"][str(a["agent"])]["area_m_mps"][kind]) for a in A]))
    return rows


def format_table(report: dict[str, Any]) -> str:
    A = report["agents"]
    rows = table_rows(report)
    head = ("quantity", "thesis", *[f"agent {a['agent']}" for a in A])
    body = [(n, t, *vals) for n, t, vals in rows]
    widths = [max(len(r[c]) for r in [head, *body]) for c in range(len(head))]
    widths = [min(w, 44) for w in widths]
    fmt = lambda r: "  ".join(str(x)[:widths[c]].ljust(widths[c]) for c, x in enumerate(r)).rstrip()  # noqa: E731
    lines = [f"design of {report['scenario']} (method {report['method']}, N_p = {report['N_p']}, N_a = {report['N_a']})",
             fmt(head), fmt(["-" * w for w in widths])]
    lines += [fmt(r) for r in body]
    # conditions
    ids: list[str] = []
    for c in report["conditions"]:
        if c["id"] not in ids:
            ids.append(c["id"])
    by = {(c["id"], c["agent"]): c for c in report["conditions"]}
    agents = [a["agent"] for a in A]
    chead = ("condition", "source", "applies", *[f"agent {i}" for i in agents])
    crows = []
    for cid in ids:
        first = by[(cid, agents[0])]
        crows.append((cid, first["source"], "yes" if first["applies"] else "no",
                      *[("pass" if by[(cid, i)]["ok"] else "FAIL") if (cid, i) in by else "-" for i in agents]))
    cw = [max(len(r[c]) for r in [chead, *crows]) for c in range(len(chead))]
    cf = lambda r: "  ".join(str(x).ljust(cw[c]) for c, x in enumerate(r)).rstrip()  # noqa: E731
    lines += ["", cf(chead), cf(["-" * w for w in cw])] + [cf(r) for r in crows]
    bad = report["violated"]
    lines.append("")
    lines.append(f"{len(bad)} violated condition(s) of method {report['method']}" + (":" if bad else ""))
    lines += [f"  agent {c['agent']} violates {c['id']}: {c['detail']}" for c in bad]
    return "\n".join(lines)


# --------------------------------------------------------------------------- campaign
def _base_designs(scn: Scenario) -> list:
    from rrmpc.agents.build import fleet_designs

    return fleet_designs(scn.fleet_config)


def campaign_scenario(scn: Scenario, r: int, seed: int, regs: dict[int, dict], n_a: int, steps: int,
                      eps: list[float]) -> Scenario:
    """Run r's modified copy of `scn` (see the module docstring)."""
    from rrmpc.agents.region import sample_in_region

    rng = np.random.default_rng([int(seed), int(r)])
    data = copy.deepcopy(scn.data)
    fleet = data["fleet"]
    kind = region_kind(scn.composition["constraint"])
    rules = []
    for i, veh in enumerate(fleet["vehicles"], start=1):
        g, chk = regs[i][kind]
        veh["initial_state"] = [float(x) for x in sample_in_region(g, rng, chk)]
        rho = abs(scn.data["fleet"]["vehicles"][i - 1]["disturbance"]["amplitude"])
        veh["disturbance"] = {"amplitude": float(np.round(rng.uniform(0.0, rho), 7)),
                              "omega": float(np.round(rng.uniform(0.0, math.pi), 5)),
                              "phase": float(np.round(rng.uniform(0.0, 2 * math.pi), 5))}
        for j in veh["neighbors"]:
            if n_a <= 0:
                continue
            gamma = float(np.round(rng.uniform(0.05, 0.6), 4))
            alpha = float(np.round(rng.uniform(1.0, n_a * (1.0 - gamma)), 4)) if n_a * (1 - gamma) > 1 else 0.0
            if math.ceil(alpha / (1 - gamma) - 1e-9) > n_a:  # rounding guard
                alpha = float(np.floor(n_a * (1 - gamma) * 1e4) / 1e4)
            rules.append({"edges": [f"{j}->{i}"], "kind": "frequency-duration", "alpha": alpha, "gamma": gamma,
                          "rate": float(np.round(rng.uniform(0.1, 0.6), 3))})
    fleet["n_a"] = int(n_a)
    fleet["epsilon"] = [float(e) for e in eps][0] if len(set(eps)) == 1 else fleet["epsilon"]
    data["attack"]["rules"] = rules
    data["scenario"].update({"steps": int(steps), "seed": int(rng.integers(0, 2**31 - 1)),
                             "name": f"{scn.name}-campaign-{r:04d}",
                             "description": f"campaign run {r} of {scn.name} (seed {seed})"})
    return scenario_from_dict(data, source=f"campaign run {r}")


def campaign_loop(payload: dict[str, Any]) -> dict[str, Any]:
    """One campaign closed loop, in process (runs in a sweep worker); its row of ``campaign.json``.

    Parameters
    ----------
    payload : dict
        ``scenario`` (a resolved campaign scenario tree), ``P`` (one terminal matrix per
        agent) and ``omega`` (the Omega_i* levels) of the base design.

    Returns
    -------
    dict
        ``hard_infeasible_solves``, ``infeasible_agents``, ``first_infeasible_step``,
        ``final_in_omega_star``, ``final_V``, ``state_violations``, ``attacked_edge_steps``.
    """
    from rrmpc.orchestrator.harness import run_in_process

    s = scenario_from_dict(payload["scenario"], source="campaign run")
    arr = run_in_process(s).arrays()
    x = arr["x"]
    P = np.asarray(payload["P"], dtype=float)
    V = np.einsum("mi,mij,mj->m", x[-1], P, x[-1])
    hard = arr["hard_infeasible"].astype(bool)
    any_inf = bool(hard.any())
    return {"hard_infeasible_solves": int(hard.sum()),
            "infeasible_agents": [int(i + 1) for i in np.flatnonzero(hard.any(axis=0))],
            "first_infeasible_step": int(np.argmax(hard.any(axis=1))) if any_inf else None,
            "final_in_omega_star": [bool(v <= o) for v, o in zip(V, payload["omega"])],
            "final_V": [float(v) for v in V],
            "state_violations": int(arr["state_violation"].sum()),
            "attacked_edge_steps": int(arr["edge_jammed"].sum())}


def run_campaign(scn: Scenario, n: int, seed: int, out: Path, steps: int = 60, grid: int = 41,
                 progress: bool = True, regs: dict[int, dict] | None = None, executor: Any = None) -> dict[str, Any]:
    """N random closed loops of `scn` on the sweep engine; writes and returns ``campaign.json``.

    The runs (`campaign_scenario`) are built here; each is one task of
    `rrmpc.orchestrator.sweep.run_tasks` (`campaign_loop` in a Dask worker, cached under
    ``campaign-cache/`` by the hash of its scenario and the base design), so a campaign
    runs on every core, on an existing cluster, and resumes when interrupted.
    """
    from rrmpc.agents.build import fleet_n_a
    from rrmpc.agents.theory import check_conditions
    from rrmpc.orchestrator.sweep import Executor, Task, run_tasks
    from rrmpc.orchestrator.sweep_spec import point_key

    executor = executor or Executor()
    designs = _base_designs(scn)
    n_a = fleet_n_a(scn)
    method = scn.method
    kind = region_kind(scn.composition["constraint"])
    if regs is None or any(kind not in v for v in regs.values()):
        regs = regions(scn, designs, grid, kinds=(kind,))
    conds = check_conditions(scn, {i: d for i, d in enumerate(designs, start=1)}, initial_feasibility=False)
    thm1_ids = list(dict.fromkeys(c.id for c in conds if c.applies and c.id.startswith(("asm6.", "thm1.", "rem7.xi"))))
    thm2_ids = list(dict.fromkeys(c.id for c in conds if c.applies and c.id.startswith(("thm2.", "rem7."))))
    thm1_holds = all(c.ok for c in conds if c.id in thm1_ids) and scn.composition["constraint"] in ("robust", "fused")
    thm2_holds = thm1_holds and all(c.ok for c in conds if c.id in thm2_ids)
    omega = [float(d.omega_star_level) for d in designs]
    P = [np.asarray(d.P, dtype=float).tolist() for d in designs]
    cex_dir = out / "counterexamples"
    t0 = time.monotonic()
    # campaign runs differ from the base in x(0), disturbances and attacks, not in its designs
    scenarios = [campaign_scenario(scn, r, seed, regs, n_a, steps, [d.eps for d in designs]) for r in range(n)]
    tasks = []
    for s in scenarios:
        payload = {"scenario": s.data, "P": P, "omega": omega}
        tasks.append(Task(point_key("campaign", s.data, {"P": P, "omega": omega}), campaign_loop, payload))
    results, _stats = run_tasks(tasks, executor, out / "campaign-cache", label=f"campaign {scn.name}",
                                quiet=not progress)
    runs: list[dict[str, Any]] = []
    n_inf = n_omega = 0
    for r, (s, res) in enumerate(zip(scenarios, results)):
        row: dict[str, Any] = {"run": r, "initial_states": [v["initial_state"] for v in s.data["fleet"]["vehicles"]]}
        if not res["ok"]:
            row.update({"error": res["error"], "counterexample": []})
            runs.append(row)
            continue
        row.update(res["value"])
        any_inf = row["hard_infeasible_solves"] > 0
        all_omega = all(row["final_in_omega_star"])
        n_inf += any_inf
        n_omega += all_omega
        broken = []
        if thm1_holds and any_inf:
            broken.append("Theorem 1 (recursive feasibility): hard-infeasible solve")
        if thm2_holds and not all_omega:
            broken.append("Theorem 2 (convergence to Omega*): not in Omega* at the end")
        row["counterexample"] = broken
        if broken:
            cex_dir.mkdir(parents=True, exist_ok=True)
            path = cex_dir / f"run-{r:04d}.toml"
            path.write_text(f"# counterexample: {'; '.join(broken)}\n# campaign of {scn.name}, seed {seed}, run {r}\n"
                            + s.to_toml())
            row["saved"] = str(path)
        runs.append(row)
    ok_runs = [r_ for r_ in runs if "error" not in r_]
    report = {
        "scenario": scn.name, "method": method, "runs": n, "seed": seed, "steps_per_run": steps, "N_a": n_a,
        "execution": f"in-process pure cores (orchestrator.harness.run_in_process), lockstep, one task per run on "
                     f"the sweep engine: {executor.describe()}; cached in campaign-cache/",
        "initial_states": f"uniform over the feasible cells of the {kind} region grid ({grid}x{grid}), re-verified",
        "disturbance": "w_i = a sin(omega k + phase), a ~ U[0, rho_i], omega ~ U[0, pi], phase ~ U[0, 2 pi)",
        "attacks": "per neighbour edge j->i: frequency-duration, gamma ~ U[0.05, 0.6], alpha ~ U[1, N_a (1-gamma)]",
        "theorem1_conditions_hold": thm1_holds, "theorem2_conditions_hold": thm2_holds,
        "theorem1_condition_ids": thm1_ids, "theorem2_condition_ids": thm2_ids,
        "infeasible_run_rate": n_inf / len(ok_runs) if ok_runs else None,
        "all_in_omega_star_rate": n_omega / len(ok_runs) if ok_runs else None,
        "failed_runs": n - len(ok_runs),
        "hard_infeasible_solves_total": int(sum(r_["hard_infeasible_solves"] for r_ in ok_runs)),
        "per_agent_in_omega_star_rate": [float(np.mean([r_["final_in_omega_star"][i] for r_ in ok_runs]))
                                         if ok_runs else None for i in range(len(designs))],
        "counterexamples": [r_ for r_ in runs if r_["counterexample"]],
        "wall_s": time.monotonic() - t0,
        "runs_detail": runs,
    }
    (out / "campaign.json").write_text(json.dumps(_jsonable(report), indent=1) + "\n")
    return report


# --------------------------------------------------------------------------- the command
def run_design(scenario: str, out: Path | None, as_json: bool, campaign: int | None, seed: int, grid: int,
               steps: int, no_regions: bool = False, executor: Any = None) -> int:
    from rrmpc.agents.theory import design_report
    from rrmpc.orchestrator.scenarios import load_scenario

    scn = load_scenario(scenario)
    if scn.system != "fleet":
        raise DesignError(f"design applies to fleet scenarios; '{scn.name}' is an {scn.system} scenario")
    if grid < 3 or grid > 401:
        raise DesignError(f"--grid must be in [3, 401], got {grid}")
    if campaign is not None and campaign < 1:
        raise DesignError(f"--campaign must be >= 1, got {campaign}")
    if steps < 1:
        raise DesignError(f"--campaign-steps must be >= 1, got {steps}")
    out = out or Path("runs") / f"{scn.name}-design-{time.strftime('%Y%m%d-%H%M%S')}"
    if out.exists() and not out.is_dir():
        raise DesignError(f"--out {out} exists and is not a directory")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise DesignError(f"--out {out}: cannot create the directory: {exc.strerror or exc}") from None
    designs = _base_designs(scn)
    report = design_report(scn, designs)
    regs = None
    if not no_regions:
        regs = regions(scn, designs, grid)
        report["regions"] = region_summary(regs, scn)
        region_figure(regs, scn, out / "region_of_attraction.png")
    if campaign is not None:
        c = run_campaign(scn, campaign, seed, out, steps=steps, grid=grid, progress=not as_json, regs=regs,
                         executor=executor)
        report["campaign"] = {k: v for k, v in c.items() if k != "runs_detail"}
    report = _jsonable(report)
    (out / "design.json").write_text(json.dumps(report, indent=1) + "\n")
    if as_json:
        print(json.dumps(report))
    else:
        print(format_table(report))
        if campaign is not None:
            c = report["campaign"]
            print(f"\ncampaign: {c['runs']} runs x {c['steps_per_run']} steps: infeasible-run rate "
                  f"{c['infeasible_run_rate']:.3f}, all-in-Omega* rate {c['all_in_omega_star_rate']:.3f}, "
                  f"{len(c['counterexamples'])} counterexample(s)")
        print(f"-> {out}/design.json" + ("" if no_regions else f", {out}/region_of_attraction.png"))
    return 0


__all__ = ["DesignError", "campaign_loop", "campaign_scenario", "format_table", "region_figure", "region_summary", "regions",
           "run_campaign", "run_design"]
