"""Recorded MPC problem instances and the per-path solve-time benchmark (reported, never asserted).

An instance is one call of `AuvMpc.solve` / `VehicleMpc.solve` captured in a short
in-process closed loop on the default IPOPT path: the arguments (k, measured state,
neighbour sequences) AND the MPC's warm-start memory just before the call (previous
primal, duals, step, sequence). `solve_*_instance` restores that memory into any MPC built
for the same problem and re-solves, so every solver path sees exactly the same problem
and the same initial guess.

AUV: thesis x(0), sine reference, thesis disturbances, the C-A link jammed in bursts
(so warm starts are shifted by up to 8 steps, as in the DoS scenarios). Fleet: the four
thesis vehicles with a seeded random DoS on every edge (bursts <= N_a).
"""

from __future__ import annotations

import copy
import functools
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from typing import Any, Literal

import numpy as np

from rrmpc.agents.auv_controller import AuvController
from rrmpc.agents.auv_mpc import AuvMpc, AuvMpcConfig, MpcSolution
from rrmpc.agents.fleet_design import design_vehicle
from rrmpc.agents.solvers import SolverSettings
from rrmpc.agents.vehicle_controller import VehicleController, config_for_method
from rrmpc.agents.vehicle_mpc import MpcResult, VehicleMpc
from rrmpc.models.auv import AuvParams
from rrmpc.models.fleet import THESIS_VEHICLES
from rrmpc.models.reference import SineReference
from rrmpc.orchestrator.scenarios import load_scenario
from rrmpc.plant.actuator_buffer import ActuatorBuffer
from rrmpc.plant.auv_plant import AuvPlant, AuvPlantConfig, saturate
from rrmpc.plant.fleet_plant import THESIS_COUPLING_WEIGHT, THESIS_NEIGHBOURS, FleetPlant

AUV_X0 = np.array([-0.1, 0.1, 0.0349, 5.0, np.cos(np.pi / 18.0), 0.0])
AUV_JAM = [(10, 4), (20, 8), (35, 3), (45, 6), (60, 8), (75, 2), (85, 5)]  # (start, length) C-A bursts
FLEET_N_A = 3

# The benchmarked paths: name -> SolverSettings.
PATHS: dict[str, SolverSettings] = {
    "ipopt": SolverSettings(),
    "ipopt-compiled": SolverSettings(path="ipopt-compiled"),
    "sqp-qrqp": SolverSettings(path="sqp", qpsol="qrqp"),
    "sqp-osqp": SolverSettings(path="sqp", qpsol="osqp"),
    "sqp-rti": SolverSettings(path="sqp", rti_iterations=1),  # the real-time mode: one SQP iteration
    "sqp-piqp": SolverSettings(path="sqp", qpsol="piqp"),
    "sqp-compiled-osqp": SolverSettings(path="sqp-compiled", qpsol="osqp"),  # SQP on generated C
    "sqp-compiled-piqp": SolverSettings(path="sqp-compiled", qpsol="piqp", sqp_max_iter=20),  # the AUV default
    # the real-time mode of the AUV's default path: one SQP iteration, else its exact solve
    "sqp-compiled-rti": SolverSettings(path="sqp-compiled", qpsol="piqp", sqp_max_iter=20, rti_iterations=1),
}


#: The first steps a target's solve-time percentiles leave out (cold start, initial transient).
CLOSED_LOOP_SKIP = 10


def default_path_name(scenario: str) -> str:
    """The `PATHS` entry that built-in ``scenario``'s controllers solve on by default.

    Parameters
    ----------
    scenario : str
        A built-in scenario (its system's ``[solver]`` defaults, `SystemSchema.solver_defaults`).

    Returns
    -------
    str
        The name of the benchmarked path with the same solver, QP solver and real-time mode.
    """
    cfg = load_scenario(scenario).solver
    for name, s in PATHS.items():
        if (s.path, s.rti_iterations) == (cfg.path, cfg.rti_iterations) and (
                s.path.startswith("ipopt") or s.qpsol == cfg.qpsol):
            return name
    raise ValueError(f"{scenario}: its default solver {cfg.path}/{cfg.qpsol} is not a benchmarked path")


@dataclass(frozen=True)
class Instance:
    """One recorded solve call: positional arguments and the MPC's warm-start memory."""

    args: tuple
    memory: dict[str, Any]


# what a solve call depends on besides its arguments: the warm start and the early-recovery flag
# (a step after a failed hard NLP solves the soft one first), so each instance replays in any order
_AUV_MEMORY = ("_prev_k", "_prev_w", "_prev_lam_x", "_prev_lam_g", "_prev_sequence", "_last_hard_infeasible")
_VEH_MEMORY = ("_prev_k", "_prev_u", "_last_hard_infeasible")


def _recording(mpc: Any, names: tuple[str, ...], out: list[Instance]) -> None:
    solve = mpc.solve

    def wrapped(*args):
        out.append(Instance(copy.deepcopy(args), {n: copy.deepcopy(getattr(mpc, n)) for n in names}))
        return solve(*args)

    mpc.solve = wrapped


def _restore(mpc: Any, inst: Instance) -> None:
    for name, value in inst.memory.items():
        setattr(mpc, name, copy.deepcopy(value))


# ---------------------------------------------------------------------- AUV
def auv_problem(formulation: Literal["force", "tau"] = "force", horizon_steps: int = 8) -> tuple[AuvMpcConfig, AuvParams, SineReference]:
    return AuvMpcConfig(formulation=formulation, horizon_steps=horizon_steps), AuvParams(), SineReference()


def record_auv_instances(steps: int = 60, formulation: Literal["force", "tau"] = "force", horizon_steps: int = 8) -> list[Instance]:
    """The AuvMpc.solve calls of a `steps`-step closed loop under C-A bursts (default IPOPT path)."""
    config, params, ref = auv_problem(formulation, horizon_steps)
    ctrl = AuvController(config, params, ref)
    out: list[Instance] = []
    _recording(ctrl.mpc, _AUV_MEMORY, out)
    plant = AuvPlant(AuvPlantConfig(params=params), AUV_X0)
    buf = ActuatorBuffer(mode="sequence")
    jammed = np.zeros(steps, bool)
    for start, length in AUV_JAM:
        jammed[start : start + length] = True
    for k in range(steps):
        res = ctrl.step(k, plant.measure())
        assert res is not None  # the controller has a measurement at every step here
        if not jammed[k]:
            buf.receive(k, res.torque_sequence)
        F, _ = buf.command(k)
        plant.step(saturate(F, params)[0])
    return out


def auv_mpc(settings: SolverSettings, formulation: Literal["force", "tau"] = "force", horizon_steps: int = 8) -> AuvMpc:
    config, params, ref = auv_problem(formulation, horizon_steps)
    return AuvMpc(replace(config, solver=settings), params, ref)


def solve_auv_instance(mpc: AuvMpc, inst: Instance) -> MpcSolution:
    _restore(mpc, inst)
    return mpc.solve(*inst.args)


# ---------------------------------------------------------------------- fleet
def fleet_designs() -> list:
    return [design_vehicle(p) for p in THESIS_VEHICLES]


def record_vehicle_instances(steps: int = 40, seed: int = 1, designs: list | None = None) -> dict[int, list[Instance]]:
    """Per agent, the VehicleMpc.solve calls of a `steps`-step fleet closed loop (proposed, random DoS)."""
    designs = designs or fleet_designs()
    # dual mode off while recording: every step solves P_i (with it the fleet latches to -K x early)
    cfg = config_for_method("proposed", FLEET_N_A, THESIS_COUPLING_WEIGHT, dual_mode="off")
    ctrls = {i: VehicleController(i, THESIS_VEHICLES[i - 1], designs[i - 1], cfg, list(THESIS_NEIGHBOURS[i]))
             for i in range(1, 5)}
    out: dict[int, list[Instance]] = {i: [] for i in ctrls}
    for i, c in ctrls.items():
        _recording(c.mpc, _VEH_MEMORY, out[i])
    plant = FleetPlant.thesis()
    rng = np.random.default_rng(seed)
    for k in range(steps):
        x = plant.measure()
        all_in = all(ctrls[i].in_terminal(x[i - 1]) for i in ctrls)
        outs = {i: ctrls[i].step(k, x[i - 1], all_in) for i in ctrls}
        for i in ctrls:
            for j in THESIS_NEIGHBOURS[i]:
                if rng.random() > 0.2:
                    ctrls[i].receive(j, k, outs[j].lengthened_states)
        plant.step(np.array([outs[i].u0 for i in range(1, 5)]))
    return out


def vehicle_mpcs(settings: SolverSettings, designs: list | None = None, agents: tuple[int, ...] = (1, 2, 3, 4),
                 horizon_steps: int | None = None) -> dict[int, VehicleMpc]:
    """One VehicleMpc per thesis agent, built like VehicleController builds it."""
    designs = designs or fleet_designs()
    cfg = replace(config_for_method("proposed", FLEET_N_A, THESIS_COUPLING_WEIGHT), solver=settings)
    if horizon_steps is not None:
        cfg = replace(cfg, horizon_steps=horizon_steps)
    return {i: VehicleController(i, THESIS_VEHICLES[i - 1], designs[i - 1], cfg, list(THESIS_NEIGHBOURS[i])).mpc
            for i in agents}


def solve_vehicle_instance(mpc: VehicleMpc, inst: Instance) -> MpcResult:
    _restore(mpc, inst)
    return mpc.solve(*inst.args)


# ---------------------------------------------------------------------- benchmark
def _solve_flat(mpcs: dict[int, Any], item: tuple[int, Any]) -> Any:
    """Solve one (agent, instance) pair of the flattened vehicle instances."""
    return solve_vehicle_instance(mpcs[item[0]], item[1])


def _interleaved(solvers: dict[str, Callable[[Any], Any]], instances: Sequence[Any],
                 repeats: int) -> tuple[dict[str, list[float]], dict[str, list[Any]]]:
    """Times [ms] per path (paths alternate per instance) and the results of an untimed warm-up pass."""
    times: dict[str, list[float]] = {name: [] for name in solvers}
    results = {name: [solve(inst) for inst in instances] for name, solve in solvers.items()}  # untimed warm-up pass
    for _ in range(repeats):
        for inst in instances:
            for name, solve in solvers.items():
                t0 = time.perf_counter()
                solve(inst)
                times[name].append(1e3 * (time.perf_counter() - t0))
    return times, results


def _row(name: str, ms: list[float], base_p50: float, base_p99: float, fallbacks: int, n: int, dev: float,
         late: np.ndarray) -> str:
    a = np.asarray(ms)
    p50, p99 = np.percentile(a, 50), np.percentile(a, 99)
    return (f"{name:16s} {p50:8.3f} {p99:8.3f} {a.max():8.3f} {p50 / base_p50:7.2f} {p99 / base_p99:7.2f}"
            f" {fallbacks:5d}/{n:<4d} {dev:10.2e} {np.percentile(a[late], 50):8.3f} {np.percentile(a[late], 99):8.3f}")


def benchmark(auv_steps: int = 100, fleet_steps: int = 40, repeats: int = 3, paths: dict[str, SolverSettings] | None = None) -> dict:
    """Time every path on the same recorded AUV (N=8) and vehicle (N=10) instances; print a table."""
    paths = paths or PATHS
    report: dict[str, dict] = {}
    header = (f"{'path':16s} {'p50 ms':>8s} {'p99 ms':>8s} {'max ms':>8s} {'p50/ip':>7s} {'p99/ip':>7s}"
              f" {'fallbk':>10s} {'max|dU|':>10s} {'p50 k>=' + str(CLOSED_LOOP_SKIP):>8s}"
              f" {'p99 k>=' + str(CLOSED_LOOP_SKIP):>8s}")

    # AUV, force formulation (the proposed method)
    auv_inst = record_auv_instances(auv_steps)
    mpcs = {name: auv_mpc(s) for name, s in paths.items()}
    times, results = _interleaved({n: functools.partial(solve_auv_instance, m) for n, m in mpcs.items()},
                                  auv_inst, repeats)
    ref = np.array([r.torque_sequence for r in results["ipopt"]])
    late = np.tile(np.arange(len(auv_inst)) >= CLOSED_LOOP_SKIP, repeats)  # instance k is step k
    print(f"AUV MPC (force, N=8), {len(auv_inst)} recorded instances x {repeats}; max|dU| = max |F - F_ipopt| [N]")
    print(header)
    base = np.percentile(times["ipopt"], 50), np.percentile(times["ipopt"], 99)
    report["auv"] = {}
    for name in paths:
        dev = float(np.max(np.abs(np.array([r.torque_sequence for r in results[name]]) - ref)))
        fb = sum(r.solver_path == "sqp->ipopt" for r in results[name])
        print(_row(name, times[name], *base, fb, len(auv_inst), dev, late))
        report["auv"][name] = _summary(times[name], base, fb, dev, late)

    # fleet: every agent's problem, instances of all four agents
    designs = fleet_designs()
    veh_inst = record_vehicle_instances(fleet_steps, designs=designs)
    flat = [(i, inst) for i, lst in veh_inst.items() for inst in lst]
    late = np.tile([k >= CLOSED_LOOP_SKIP for lst in veh_inst.values() for k in range(len(lst))], repeats)
    vm = {name: vehicle_mpcs(s, designs) for name, s in paths.items()}
    times, results = _interleaved({n: functools.partial(_solve_flat, m) for n, m in vm.items()},
                                  flat, repeats)
    ref = np.array([r.inputs for r in results["ipopt"]])
    print(f"\nvehicle MPC (proposed, N=10), {len(flat)} recorded instances (4 agents) x {repeats}; max|dU| [m/s^2]")
    print(header)
    base = np.percentile(times["ipopt"], 50), np.percentile(times["ipopt"], 99)
    report["vehicle"] = {}
    for name in paths:
        dev = float(np.max(np.abs(np.array([r.inputs for r in results[name]]) - ref)))
        fb = sum(r.solver_path == "sqp->ipopt" for r in results[name])
        print(_row(name, times[name], *base, fb, len(flat), dev, late))
        report["vehicle"][name] = _summary(times[name], base, fb, dev, late)
    return report


def ipopt_profile(instances: Sequence[Instance], paths: Sequence[str] = ("ipopt", "ipopt-compiled")) -> dict[str, Any]:
    """Where an AUV IPOPT solve's time goes, per path, over the recorded instances.

    Per solve: the wall time, IPOPT's iterations, the time in the NLP's function
    evaluations (CasADi's ``t_wall_nlp_*`` statistics: Hessian of the Lagrangian, constraint
    Jacobian, ...) and the rest (IPOPT's own linear algebra with MUMPS, and the call's overhead).
    """
    out: dict[str, Any] = {}
    for name in paths:
        mpc = auv_mpc(PATHS[name])
        evals: dict[str, float] = {}
        wall, iters = 0.0, 0
        for inst in instances:
            t0 = time.perf_counter()
            solve_auv_instance(mpc, inst)
            wall += time.perf_counter() - t0
            st = mpc._hard.solver.stats()
            iters += int(st.get("iter_count", 0))
            for key, value in st.items():
                if key.startswith("t_wall_nlp_") and isinstance(value, (int, float)):
                    evals[key[len("t_wall_"):]] = evals.get(key[len("t_wall_"):], 0.0) + float(value)
        n = max(len(instances), 1)
        spent = sum(evals.values())
        out[name] = {"solve_ms": 1e3 * wall / n, "iterations": iters / n,
                     "ms_per_iteration": 1e3 * wall / max(iters, 1),
                     "function_evaluations_ms": 1e3 * spent / n, "ipopt_and_call_ms": 1e3 * (wall - spent) / n,
                     "evaluations_ms": {k: 1e3 * v / n for k, v in sorted(evals.items(), key=lambda kv: -kv[1])}}
        p = out[name]
        print(f"profile {name:15s}: {p['solve_ms']:.2f} ms per solve = {p['iterations']:.1f} IPOPT iterations x "
              f"{p['ms_per_iteration']:.2f} ms; function evaluations {p['function_evaluations_ms']:.2f} ms "
              f"(Hessian {p['evaluations_ms'].get('nlp_hess_l', 0.0):.2f}), IPOPT itself and the call "
              f"{p['ipopt_and_call_ms']:.2f} ms", flush=True)
    return out


#: The AUV closed loops of `auv_closed_loops`: built-in scenarios, each with the `proposed` method.
CLOSED_LOOP_SCENARIOS = ("auv-nominal", "auv-long-dos")


def auv_closed_loops(scenarios: Sequence[str] = CLOSED_LOOP_SCENARIOS,
                     paths: Sequence[str] = ("default", "ipopt", "sqp-compiled-rti"),
                     steps: int | None = None) -> dict[str, Any]:
    """Solve times and tracking of whole AUV closed loops in one process, per solver path.

    What a controller sees: one NLP solved step after step (warm caches), unlike the recorded
    instances, where the paths are interleaved. Each loop is the scenario's `proposed` method
    to its end (or `steps`), lockstep in one process; a path is a `PATHS` name or "default"
    (the scenario's own `[solver]`).

    Returns
    -------
    dict
        Per scenario and path: ``p50_ms``, ``p99_ms``, ``max_ms`` of the hard solves after the
        first `CLOSED_LOOP_SKIP` steps, ``pos_rmse_m``, ``solver_paths`` and, for every path but
        "default", ``rmse_ratio_to_default``.
    """
    import tempfile
    from pathlib import Path

    from rrmpc.orchestrator.harness import run_in_process
    from rrmpc.scenario import scenario_from_dict

    out: dict[str, Any] = {}
    for name in scenarios:
        base = copy.deepcopy(load_scenario(name).data)
        base["scenario"]["method"] = "proposed"
        if steps is not None:
            base["scenario"]["steps"] = steps
        rows: dict[str, Any] = {}
        for path in paths:
            data = copy.deepcopy(base)
            if path != "default":
                s = PATHS[path]
                data["solver"] = {"path": s.path, "qpsol": s.qpsol, "rti_iterations": s.rti_iterations,
                                  "sqp_max_iter": s.sqp_max_iter}
            sink = run_in_process(scenario_from_dict(data))
            ms = sink.solve_ms()[CLOSED_LOOP_SKIP:]
            with tempfile.TemporaryDirectory(prefix="rrmpc-bench-") as tmp:
                metrics = sink.finish(Path(tmp), 0.0)
            rows[path] = {"p50_ms": float(np.percentile(ms, 50)), "p99_ms": float(np.percentile(ms, 99)),
                          "max_ms": float(np.max(ms)), "pos_rmse_m": float(metrics["pos_rmse_m"]),
                          "solver_paths": metrics["solver_paths"]}
            r = rows[path]
            print(f"closed loop {name}/proposed on {path:18s}: solve p50 / p99 / max {r['p50_ms']:.2f} / "
                  f"{r['p99_ms']:.2f} / {r['max_ms']:.2f} ms after step {CLOSED_LOOP_SKIP}, RMSE {r['pos_rmse_m']:.5f} m, "
                  f"{r['solver_paths']}", flush=True)
        for path, r in rows.items():
            if path != "default" and "default" in rows:
                r["rmse_ratio_to_default"] = r["pos_rmse_m"] / rows["default"]["pos_rmse_m"]
        out[name] = rows
    return out


def _summary(ms: list[float], base: tuple[float, float], fallbacks: int, dev: float,
             late: np.ndarray) -> dict[str, float]:
    """Percentiles of one path's times over all instances, and (``*_after_skip_ms``) over the
    instances of the steps from `CLOSED_LOOP_SKIP` on (`late`: a mask over `ms`)."""
    a = np.asarray(ms)
    p50, p99 = float(np.percentile(a, 50)), float(np.percentile(a, 99))
    return {"p50_ms": p50, "p99_ms": p99, "max_ms": float(a.max()), "p50_ratio": p50 / base[0],
            "p99_ratio": p99 / base[1], "fallbacks": fallbacks, "max_abs_dev": dev,
            "p50_after_skip_ms": float(np.percentile(a[late], 50)),
            "p99_after_skip_ms": float(np.percentile(a[late], 99))}


__all__ = [
    "CLOSED_LOOP_SCENARIOS",
    "CLOSED_LOOP_SKIP",
    "Instance",
    "auv_closed_loops",
    "PATHS",
    "auv_mpc",
    "benchmark",
    "ipopt_profile",
    "record_auv_instances",
    "record_vehicle_instances",
    "solve_auv_instance",
    "solve_vehicle_instance",
    "vehicle_mpcs",
]
