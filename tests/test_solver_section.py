"""The ``[solver]`` scenario section: validated at the edge, applied to every controller, recorded.

The solver paths themselves (tolerances on recorded instances, the compile cache) are tested in
test_solver_paths.py; here the scenario chooses them and a closed loop runs on them.
"""

from __future__ import annotations

import copy
from dataclasses import replace

import numpy as np
import pytest
from runs import rrmpc

from rrmpc.agents.auv_mpc import AuvMpc
from rrmpc.agents.build import auv_mpc_config_from_scenario, vehicle_controller_from_scenario
from rrmpc.agents.solvers import SolverSettings
from rrmpc.orchestrator import solver_bench as sb
from rrmpc.orchestrator.harness import run_in_process
from rrmpc.orchestrator.scenarios import builtin_names, load_scenario
from rrmpc.orchestrator.sink import solver_path_counts
from rrmpc.orchestrator.solver_build import build_solvers
from rrmpc.orchestrator.system import get
from rrmpc.scenario import SolverConfig, scenario_from_dict
from rrmpc.wire.errors import ConfigError


def _with_solver(name: str, steps: int | None = None, **solver: object):
    d = copy.deepcopy(load_scenario(name).data)
    d["solver"] = dict(solver)
    if steps is not None:
        d["scenario"]["steps"] = steps
    return scenario_from_dict(d)


def test_the_auv_s_default_is_sqp_with_piqp_on_generated_c_never_compiled_by_a_run() -> None:
    scn = load_scenario("auv-nominal")
    assert scn.solver == SolverConfig(path="sqp-compiled", qpsol="piqp", sqp_max_iter=20, compile_missing=False)
    assert scn.data["solver"] == {"path": "sqp-compiled", "qpsol": "piqp", "scale": "auto", "sqp_max_iter": 20,
                                  "rti_iterations": 0, "rti_tol_pr": 1e-6, "compile_missing": False}
    settings = SolverSettings(path="sqp-compiled", qpsol="piqp", sqp_max_iter=20, compile_missing=False)
    assert auv_mpc_config_from_scenario(scn).solver == settings
    # what the SQP path hands its soft NLPs, the tau formulation's hard NLP and its fallback
    assert settings.ipopt_equivalent() == SolverSettings(path="ipopt-compiled", qpsol="piqp", scale=False,
                                                         sqp_max_iter=20, compile_missing=False)
    assert SolverSettings(path="sqp").ipopt_equivalent().path == "ipopt"
    # the dataclass's own default stays IPOPT, the reference
    assert SolverConfig().path == "ipopt" and SolverSettings().path == "ipopt"


def test_the_tau_formulation_s_hard_nlp_goes_to_ipopt_on_an_sqp_path_unless_asked() -> None:
    config, params, ref = sb.auv_problem("tau")
    sqp = SolverSettings(path="sqp", qpsol="piqp")
    assert AuvMpc(replace(config, solver=sqp), params, ref)._hard.solver.settings.path == "ipopt"
    assert AuvMpc(replace(config, solver=sqp, tau_on_sqp=True), params, ref)._hard.solver.settings.path == "sqp"
    force, _, _ = sb.auv_problem("force")
    assert AuvMpc(replace(force, solver=sqp), params, ref)._hard.solver.settings.path == "sqp"


def test_the_fleet_s_default_is_sqp_with_osqp_and_a_scenario_may_name_another() -> None:
    scn = load_scenario("fleet-thesis")
    assert scn.solver == SolverConfig(path="sqp", qpsol="osqp")
    assert vehicle_controller_from_scenario(scn, 1).mpc.config.solver == SolverSettings(path="sqp", qpsol="osqp")
    assert _with_solver("fleet-thesis", path="ipopt").solver.path == "ipopt"
    assert _with_solver("fleet-thesis", qpsol="qrqp").solver == SolverConfig(path="sqp")
    assert scenario_from_dict(scn.data).solver == scn.solver  # written out, read back: the same


#: Metrics of a run that are wall-clock timings or name the solver, not the closed loop.
_NOT_CLOSED_LOOP = ("solve_ms", "wall_s", "solver", "solver_paths", "startup", "per_agent")


#: Steps of each closed loop of the default-path rule: the AUV's scenarios are 600 steps long
#: (auv-long-dos's standard baseline alone took 228 s for the two runs); the first 80 hold
#: several DoS bursts of every AUV scenario and the fleet's dual-mode switch.
RULE_STEPS = 80


def auv_tau(scn) -> bool:
    """Whether `scn` is an AUV scenario on the tau formulation (its hard NLP is IPOPT's on an SQP path)."""
    return scn.system == "auv" and auv_mpc_config_from_scenario(scn).formulation == "tau"


def _not_on_ipopt() -> list[tuple[str, str]]:
    """(built-in scenario, method) for every method of each built-in lockstep scenario whose
    default path is not IPOPT (auv-real-link-jam runs on the realtime clock only, its
    controller is auv-nominal's)."""
    out = []
    for name in builtin_names():
        scn = load_scenario(name)
        if scn.solver.path != "ipopt" and scn.clock == "lockstep":
            out += [(name, method) for method in get(scn.system).schema.methods]
    return out


@pytest.mark.slow
@pytest.mark.parametrize(("name", "method"), _not_on_ipopt())
def test_a_built_in_scenario_on_its_default_path_matches_ipopt(name: str, method: str, tmp_path) -> None:
    """Every float metric of the closed loop (its first `RULE_STEPS` steps) within 1e-4
    (relative, or absolute below 1e-4) of the IPOPT run's, every count and flag equal, for every
    method: the rule a system's default path is held to. A default on generated C is held to it
    compiled (what `make` builds first; compiled here where the cache lacks it), not on its
    uncompiled stand-in."""
    path = load_scenario(name).solver.path
    if path.endswith("-compiled"):
        build_solvers([name], [method], say=lambda _line: None)
    runs = {}
    default = copy.deepcopy(load_scenario(name).data)
    default["scenario"]["method"] = method
    default["scenario"]["steps"] = min(default["scenario"]["steps"], RULE_STEPS)
    # an SQP path hands some NLPs to its IPOPT equivalent (the soft ones, the tau formulation's)
    equivalent = SolverSettings(path=path).ipopt_equivalent().path  # type: ignore[arg-type]
    on_ipopt = path != equivalent and auv_tau(scenario_from_dict(default))
    for label, data in (("default", default), ("ipopt", {**default, "solver": {"path": "ipopt"}})):
        sink = run_in_process(scenario_from_dict(data))
        (tmp_path / label).mkdir()
        runs[label] = sink.finish(tmp_path / label, 0.0)
    default, ref = runs["default"], runs["ipopt"]
    assert set(default["solver_paths"]) <= {path, "sqp->ipopt", equivalent}
    assert default["solver_paths"].get(equivalent if on_ipopt else path, 0) > 0
    if path == "ipopt-compiled":  # the same iterates bit for bit: every solve on the compiled path
        assert set(default["solver_paths"]) == {path}
    compared = 0
    for key, value in ref.items():
        if key.startswith(_NOT_CLOSED_LOOP) or not isinstance(value, (int, float, bool, list)):
            continue
        compared += 1
        if isinstance(value, float) or (isinstance(value, list) and value and all(isinstance(v, float) for v in value)):
            assert default[key] == pytest.approx(value, rel=1e-4, abs=1e-4), key
        else:
            assert default[key] == value, key
    assert compared >= 10


@pytest.mark.parametrize(("solver", "message"), [
    ({"path": "cvxpy"}, "solver.path: expected one of ipopt, ipopt-compiled, sqp"),
    ({"qpsol": "gurobi"}, "solver.qpsol: expected one of qrqp, osqp, piqp"),
    ({"scale": 3}, 'solver.scale: expected "auto", true or false, got int 3'),
    ({"sqp_max_iter": 0}, "solver.sqp_max_iter: 0 is out of range [1, 1000]"),
    ({"tolerance": 1e-3}, "solver: unknown key 'tolerance'"),
])
def test_bad_solver_keys_are_one_line_errors(solver: dict, message: str) -> None:
    with pytest.raises(ConfigError) as exc:
        _with_solver("auv-nominal", **solver)
    assert message in str(exc.value)
    assert "\n" not in str(exc.value)


def test_the_section_reaches_every_controller_and_survives_the_round_trip() -> None:
    scn = _with_solver("fleet-thesis", path="sqp", qpsol="osqp", scale=True, sqp_max_iter=20)
    for i in range(1, 5):
        s = vehicle_controller_from_scenario(scn, i).mpc.config.solver
        assert (s.path, s.qpsol, s.scale, s.sqp_max_iter) == ("sqp", "osqp", True, 20)
    auv = _with_solver("auv-nominal", path="ipopt-compiled", scale=False)
    assert auv_mpc_config_from_scenario(auv).solver == SolverSettings(path="ipopt-compiled", qpsol="piqp", scale=False,
                                                                      sqp_max_iter=20, compile_missing=False)
    eager = _with_solver("auv-nominal", path="ipopt-compiled", compile_missing=True)
    assert auv_mpc_config_from_scenario(eager).solver.compile_missing
    again = scenario_from_dict(scn.data)
    assert again.solver == scn.solver and "[solver]" in scn.to_toml()


def test_cli_refuses_a_bad_solver_path_in_one_line(tmp_path) -> None:
    f = tmp_path / "bad.toml"
    f.write_text('[scenario]\nsystem = "auv"\n[solver]\npath = "fast"\n')
    res = rrmpc("run", str(f), "--in-process", "--out", str(tmp_path / "out"))
    assert res.returncode != 0
    assert "solver.path" in res.stderr and "Traceback" not in res.stderr
    assert len(res.stderr.strip().splitlines()) == 1


def test_fleet_closed_loop_on_each_path(tmp_path, monkeypatch) -> None:
    """fleet-thesis, 12 steps under its DoS: the compiled path is bit-identical to IPOPT, SQP
    matches it to the paths' tolerance (docs/solvers.md), SQP on compiled C matches SQP to the
    compiler's rounding, and metrics.json names the path (and the recording each solve's)."""
    monkeypatch.setenv("RRMPC_CACHE_DIR", str(tmp_path / "cache"))
    runs = {}
    for path in ("ipopt", "ipopt-compiled", "sqp", "sqp-compiled"):
        sink = run_in_process(_with_solver("fleet-thesis", steps=12, path=path))
        (tmp_path / path).mkdir()
        runs[path] = (sink.arrays(), sink.finish(tmp_path / path, 0.0))
    ref, m_ref = runs["ipopt"]
    assert m_ref["solver"]["path"] == "ipopt"
    comp, m_comp = runs["ipopt-compiled"]
    assert m_comp["solver"]["path"] == "ipopt-compiled"
    assert np.array_equal(comp["x"], ref["x"]) and np.array_equal(comp["T_applied"], ref["T_applied"])
    sqp, m_sqp = runs["sqp"]
    assert m_sqp["solver"] == {"path": "sqp", "qpsol": "osqp", "scale": "auto", "sqp_max_iter": 50,
                               "rti_iterations": 0, "rti_tol_pr": 1e-6, "compile_missing": True}
    assert np.max(np.abs(sqp["x"] - ref["x"])) < 1e-5
    assert m_sqp["ds_mean_m"] == pytest.approx(m_ref["ds_mean_m"], rel=1e-4)
    sqpc, m_sqpc = runs["sqp-compiled"]
    assert m_sqpc["solver"]["path"] == "sqp-compiled" and set(m_sqpc["solver_paths"]) <= {"sqp-compiled", "sqp->ipopt"}
    assert m_sqpc["solver_paths"].get("sqp-compiled", 0) > 0
    assert np.max(np.abs(sqpc["x"] - sqp["x"])) < 1e-9


def _toy(settings: SolverSettings, circle: bool):
    """min x0^4 + (x1 - 1)^2 s.t. x0 + x1 = 1 (linear: one SQP step is feasible, not converged),
    or min (x0 - 2)^2 + (x1 - 1)^2 s.t. x0^2 + x1^2 = 1 (a linearised step is not feasible)."""
    import casadi as ca

    from rrmpc.agents.ipopt import ipopt_options
    from rrmpc.agents.solvers import build_solver

    x = ca.SX.sym("x", 2)
    if circle:
        f, g = (x[0] - 2) ** 2 + (x[1] - 1) ** 2, x[0] ** 2 + x[1] ** 2
    else:
        f, g = x[0] ** 4 + (x[1] - 1) ** 2, x[0] + x[1]
    return build_solver("toy", {"x": x, "p": ca.SX.sym("p", 0), "f": f, "g": g}, ipopt_options(200, 1e-10), settings)


def test_real_time_mode_accepts_a_feasible_iterate_and_falls_back_on_an_infeasible_one() -> None:
    rti = SolverSettings(path="sqp", rti_iterations=1, scale=False)
    s = _toy(rti, circle=False)
    sol = s(x0=[1.0, 0.0], lbx=-5, ubx=5, lbg=1, ubg=1)
    st = s.stats()
    assert st["solver_path"] == "sqp-rti" and st["success"] and not st["fallback"]
    x = np.asarray(sol["x"]).ravel()
    assert abs(x[0] + x[1] - 1) < 1e-12  # feasible after one step, but not yet the optimum:
    exact = _toy(SolverSettings(path="sqp", scale=False), circle=False)
    x_exact = np.asarray(exact(x0=[1.0, 0.0], lbx=-5, ubx=5, lbg=1, ubg=1)["x"]).ravel()
    assert exact.stats()["solver_path"] == "sqp" and not np.allclose(x, x_exact, atol=1e-3)
    # far from the circle one linearised step cannot satisfy x0^2 + x1^2 = 1: the exact SQP solve of
    # the same problem from the same start is returned, bit for bit the exact path's
    c = _toy(rti, circle=True)
    sol = c(x0=[3.0, -2.0], lbx=-5, ubx=5, lbg=1, ubg=1)
    st = c.stats()
    assert st["solver_path"] == "sqp" and st["rti_fallback"] and not st["fallback"] and st["success"]
    exact_c = _toy(SolverSettings(path="sqp", scale=False), circle=True)
    x_exact = np.asarray(exact_c(x0=[3.0, -2.0], lbx=-5, ubx=5, lbg=1, ubg=1)["x"]).ravel()
    assert np.array_equal(np.asarray(sol["x"]).ravel(), x_exact)
    assert st["iter_count"] == exact_c.stats()["iter_count"] + 1  # the rejected iteration counts too
    assert np.allclose(x_exact, np.array([2.0, 1.0]) / np.sqrt(5.0), atol=1e-7)
    # and where the exact SQP fails as well (here: one iteration allowed), IPOPT's solve is returned
    c1 = _toy(replace(rti, sqp_max_iter=1), circle=True)
    sol = c1(x0=[3.0, -2.0], lbx=-5, ubx=5, lbg=1, ubg=1)
    assert c1.stats()["solver_path"] == "sqp->ipopt" and c1.stats()["fallback"]
    assert np.allclose(np.asarray(sol["x"]).ravel(), np.array([2.0, 1.0]) / np.sqrt(5.0), atol=1e-7)


def test_real_time_mode_needs_the_sqp_path() -> None:
    with pytest.raises(ConfigError, match='solver.rti_iterations: the real-time mode needs path = "sqp" or '
                                          '"sqp-compiled", got path = "ipopt-compiled"'):
        _with_solver("auv-nominal", path="ipopt-compiled", rti_iterations=1)
    with pytest.raises(ValueError, match="needs the sqp path"):
        SolverSettings(path="ipopt-compiled", rti_iterations=2)


def test_fleet_closed_loop_in_real_time_mode() -> None:
    """fleet-thesis, 30 steps: one SQP iteration per solve where it is feasible, IPOPT where not;
    the regulation result equals the exact path's (measured: ds_mean equal to 5 digits over 100 steps)."""
    ref = run_in_process(_with_solver("fleet-thesis", steps=30, path="ipopt")).arrays()
    rti = run_in_process(_with_solver("fleet-thesis", steps=30, path="sqp", rti_iterations=1)).arrays()
    assert np.max(np.abs(rti["x"] - ref["x"])) < 1e-4
    # the recording says which solves were accepted real-time iterates and which fell back
    exact, real_time = solver_path_counts(ref), solver_path_counts(rti)
    solves = int((ref["mode"] == 0).sum())
    assert exact == {"ipopt": solves}
    assert real_time["sqp-rti"] >= 0.8 * solves
    assert sum(real_time.values()) == int((rti["mode"] == 0).sum())


def test_the_solver_names_have_one_place() -> None:
    """The [solver] keys' values (scenario.common) are the names the solver types list."""
    import typing

    from rrmpc.agents.solvers import QP_SOLVERS, QpSolver, SolverPath
    from rrmpc.scenario import SOLVER_PATHS

    assert typing.get_args(SolverPath) == SOLVER_PATHS
    assert typing.get_args(QpSolver) == QP_SOLVERS
