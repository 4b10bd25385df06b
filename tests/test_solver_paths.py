"""Solver paths of agents.solvers on recorded MPC problem instances.

Instances: the AuvMpc.solve / VehicleMpc.solve calls of short in-process closed loops on
the default IPOPT path (orchestrator.solver_bench), each with the MPC's warm-start memory,
re-solved on every path from the same warm start.

Tolerances (the IPOPT optimum is the reference; IPOPT's own tol is 1e-8):
* "ipopt-compiled": the same IPOPT iterations on compiled functions; measured bit-identical
  here, asserted to |dF| <= 1e-6 N, |du| <= 1e-9 m/s^2 (gcc may contract floating point
  differently on another machine);
* "sqp" (qrqp, osqp, piqp) and scaled IPOPT: another algorithm converging to the same local
  optimum: |dF| <= 0.5 N (3.5e-5 of the 14.5 kN torque range; measured <= 2.4e-2 N),
  cost difference <= 1e-5 |J| + 1e-7 (IPOPT relaxes bounds by 1e-8 relative, SQP does not);
  vehicle |du| <= 1e-5 m/s^2 (u_max ~ 4.3; measured
  <= 1e-6). SQP failures fall back to IPOPT (then the result is IPOPT's).

No assertion on time.
"""

from __future__ import annotations

import os
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from rrmpc.agents import solvers
from rrmpc.agents.auv_mpc import AuvMpc, AuvMpcConfig
from rrmpc.agents.solvers import Scaling, SolverSettings, build_solver
from rrmpc.agents.vehicle_mpc import VehicleMpcConfig
from rrmpc.orchestrator import solver_bench as sb

AUV_STEPS = 20  # recorded closed-loop steps (C-A burst at steps 10-13: shifted warm starts)
FLEET_STEPS = 8
TOL_F_N = 0.5
TOL_COST_REL = 1e-5
TOL_COST_ABS = 1e-7
TOL_U = 1e-5

SQP_QRQP = SolverSettings(path="sqp", qpsol="qrqp")
SQP_OSQP = SolverSettings(path="sqp", qpsol="osqp")
SQP_PIQP = SolverSettings(path="sqp", qpsol="piqp")
IPOPT_SCALED = SolverSettings(path="ipopt", scale=True)


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    """A private compiled-library cache for this module (env var also seen by subprocesses)."""
    d = tmp_path_factory.mktemp("rrmpc-cache")
    old = os.environ.get("RRMPC_CACHE_DIR")
    os.environ["RRMPC_CACHE_DIR"] = str(d)
    yield d
    if old is None:
        del os.environ["RRMPC_CACHE_DIR"]
    else:
        os.environ["RRMPC_CACHE_DIR"] = old


@pytest.fixture(scope="module")
def auv_instances():
    return sb.record_auv_instances(AUV_STEPS)


@pytest.fixture(scope="module")
def auv_reference(auv_instances):
    mpc = sb.auv_mpc(SolverSettings())
    return [sb.solve_auv_instance(mpc, inst) for inst in auv_instances]


@pytest.fixture(scope="module")
def designs():
    return sb.fleet_designs()


@pytest.fixture(scope="module")
def vehicle_instances(designs):
    return sb.record_vehicle_instances(FLEET_STEPS, designs=designs)


@pytest.fixture(scope="module")
def vehicle_reference(designs, vehicle_instances):
    mpcs = sb.vehicle_mpcs(SolverSettings(), designs)
    return {i: [sb.solve_vehicle_instance(mpcs[i], inst) for inst in lst] for i, lst in vehicle_instances.items()}


# ---------------------------------------------------------------------- settings
def test_settings_defaults_and_validation() -> None:
    s = SolverSettings()
    assert s.path == "ipopt" and not s.scaled
    assert AuvMpcConfig().solver == s and VehicleMpcConfig().solver == s
    assert SolverSettings(path="sqp").scaled and not SolverSettings(path="ipopt-compiled").scaled
    assert SolverSettings(path="sqp", scale=False).scaled is False
    with pytest.raises(ValueError):
        SolverSettings(path="snopt")
    with pytest.raises(ValueError):
        SolverSettings(path="sqp", qpsol="gurobi")
    with pytest.raises(ValueError):
        SolverSettings(sqp_max_iter=0)


def test_cache_dir_resolution(monkeypatch, tmp_path) -> None:
    monkeypatch.delenv("RRMPC_CACHE_DIR", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    assert solvers.cache_dir() == tmp_path / "rrmpc"
    monkeypatch.setenv("RRMPC_CACHE_DIR", str(tmp_path / "x"))
    assert solvers.cache_dir() == tmp_path / "x"


def test_scaling_is_a_change_of_variables() -> None:
    """Scaled solve returns the physical primal and duals (compare with the unscaled IPOPT)."""
    x, p = ca.SX.sym("x", 2), ca.SX.sym("p")
    nlp = {"x": x, "p": p, "f": (x[0] - 3000 * p) ** 2 / 1e6 + (x[1] - 1) ** 2, "g": ca.vertcat(x[0] + 1000 * x[1], x[0] * x[1])}
    opts = {"print_time": False, "ipopt.print_level": 0, "ipopt.sb": "yes", "ipopt.tol": 1e-12}
    args = dict(x0=[0, 0], p=1.0, lbx=[-5000, -2], ubx=[2500, 2], lbg=[-np.inf, -np.inf], ubg=[2800, 1e4])
    ref = build_solver("t", nlp, opts)(**args)
    scaling = Scaling(np.array([1e3, 1.0]), np.array([1e3, 1e3]))
    for settings in (IPOPT_SCALED, SQP_QRQP):
        s = build_solver("t", nlp, opts, settings, scaling)
        sol = s(**args)
        assert s.stats()["success"] and not s.stats()["fallback"]
        for key, atol in (("x", 1e-6), ("lam_x", 1e-7), ("lam_g", 1e-7)):
            np.testing.assert_allclose(np.asarray(sol[key], float).ravel(), np.asarray(ref[key], float).ravel(), atol=atol)
        assert float(sol["f"]) == pytest.approx(float(ref["f"]), rel=1e-6)


def test_default_path_is_plain_nlpsol(vehicle_instances, designs) -> None:
    """The default wrapper passes the call through: bit-identical to a raw CasADi nlpsol."""
    mpc = sb.vehicle_mpcs(SolverSettings(), designs)[1]
    assert mpc._hard.solver._passthrough
    inst = vehicle_instances[1][3]
    res = sb.solve_vehicle_instance(mpc, inst)
    raw = mpc._hard.solver._main.function  # the nlpsol Function itself, called the usual way
    sb._restore(mpc, inst)
    u0, _ = mpc._guess(inst.args[0], np.asarray(inst.args[1], float))
    p = mpc.parameters(*inst.args[1:])
    sol = raw(x0=u0, p=p, lbx=mpc._hard.lbx, ubx=mpc._hard.ubx, lbg=mpc._hard.lbg, ubg=mpc._hard.ubg)
    assert np.array_equal(np.clip(np.array(sol["x"]).ravel(), -mpc.u_max, mpc.u_max), res.inputs)


# ---------------------------------------------------------------------- AUV paths
def _compare_auv(results, reference, tol_f: float) -> None:
    for r, ref in zip(results, reference):
        assert r.status == ref.status == "optimal"
        np.testing.assert_allclose(r.torque_sequence, ref.torque_sequence, rtol=0, atol=tol_f)
        assert r.cost == pytest.approx(ref.cost, rel=TOL_COST_REL, abs=TOL_COST_ABS)


@pytest.mark.parametrize("settings", [SQP_QRQP, SQP_OSQP, SQP_PIQP, IPOPT_SCALED],
                         ids=["sqp-qrqp", "sqp-osqp", "sqp-piqp", "ipopt-scaled"])
def test_auv_paths_reach_ipopt_optimum(settings, auv_instances, auv_reference) -> None:
    mpc = sb.auv_mpc(settings)
    results = [sb.solve_auv_instance(mpc, inst) for inst in auv_instances]
    _compare_auv(results, auv_reference, TOL_F_N)
    paths = {r.solver_path for r in results}
    if settings.path == "sqp":
        assert paths <= {"sqp", "sqp->ipopt"} and "sqp" in paths
        assert mpc._hard.solver.fallbacks == sum(r.solver_path == "sqp->ipopt" for r in results)
        # a fallback counts the SQP iterations too
        for r, ref in zip(results, auv_reference):
            if r.solver_path == "sqp->ipopt":
                assert r.iterations > ref.iterations
    else:
        assert paths == {"ipopt"}


def test_sqp_fallback_is_the_ipopt_solve(auv_instances, auv_reference) -> None:
    """An SQP that cannot converge (1 iteration) hands over to IPOPT: IPOPT's result exactly."""
    mpc = sb.auv_mpc(replace(SQP_QRQP, sqp_max_iter=1))
    res = [sb.solve_auv_instance(mpc, inst) for inst in auv_instances[:3]]
    assert [r.solver_path for r in res] == ["sqp->ipopt"] * 3
    for r, ref in zip(res, auv_reference[:3]):
        assert np.array_equal(r.torque_sequence, ref.torque_sequence)
        assert r.iterations == ref.iterations + 1 and r.hard_return_status == ref.hard_return_status


def test_auv_tau_formulation_sqp() -> None:
    """The thesis formulation (torque rows of g scaled to kN) on the SQP path, when asked for
    (`AuvMpcConfig.tau_on_sqp`; by default its hard NLP goes to IPOPT on the SQP paths)."""
    inst = sb.record_auv_instances(8, formulation="tau")
    config, params, ref_ = sb.auv_problem("tau")
    ref_mpc = sb.auv_mpc(SolverSettings(), "tau")
    mpc = AuvMpc(replace(config, solver=SQP_QRQP, tau_on_sqp=True), params, ref_)
    assert mpc._hard.solver.settings.sqp
    ref = [sb.solve_auv_instance(ref_mpc, i) for i in inst]
    res = [sb.solve_auv_instance(mpc, i) for i in inst]
    _compare_auv(res, ref, TOL_F_N)


@pytest.mark.slow
def test_auv_compiled_path(cache, auv_instances, auv_reference) -> None:
    """The AUV NLPs (hard + soft, N=8) as compiled C reach IPOPT's iterates exactly.

    Compiled at -O0 (about 30 s here against 90 s at the default -O1): what is checked, the
    generated C against CasADi's virtual machine, does not depend on gcc's optimisation level
    (no -ffast-math at either), and the default flags are compiled by the vehicle test below.
    """
    mpc = sb.auv_mpc(SolverSettings(path="ipopt-compiled", compiler_flags=("-O0",)))
    results = [sb.solve_auv_instance(mpc, inst) for inst in auv_instances]
    for r, ref in zip(results, auv_reference):
        assert r.status == ref.status and r.iterations == ref.iterations and r.solver_path == "ipopt-compiled"
        np.testing.assert_allclose(r.torque_sequence, ref.torque_sequence, rtol=0, atol=1e-6)


# ---------------------------------------------------------------------- vehicle paths
@pytest.mark.parametrize("settings", [SQP_QRQP, SQP_OSQP, SQP_PIQP, IPOPT_SCALED],
                         ids=["sqp-qrqp", "sqp-osqp", "sqp-piqp", "ipopt-scaled"])
def test_vehicle_paths_reach_ipopt_optimum(settings, designs, vehicle_instances, vehicle_reference) -> None:
    mpcs = sb.vehicle_mpcs(settings, designs)
    tol = TOL_U
    n = 0
    for i, lst in vehicle_instances.items():
        for inst, ref in zip(lst, vehicle_reference[i]):
            r = sb.solve_vehicle_instance(mpcs[i], inst)
            assert r.status == ref.status
            np.testing.assert_allclose(r.inputs, ref.inputs, rtol=0, atol=tol)
            assert r.cost == pytest.approx(ref.cost, rel=TOL_COST_REL, abs=TOL_COST_ABS)
            n += 1
    assert n == 4 * FLEET_STEPS


def test_compiled_needs_a_compiler(monkeypatch, tmp_path, designs) -> None:
    monkeypatch.setenv("RRMPC_CACHE_DIR", str(tmp_path))
    with pytest.raises(RuntimeError, match="needs a C compiler: 'no-such-cc' not found"):
        sb.vehicle_mpcs(SolverSettings(path="ipopt-compiled", compiler="no-such-cc"), designs)


def test_vehicle_compiled_path_and_cache(cache, designs, vehicle_instances, vehicle_reference) -> None:
    """Compiled IPOPT = IPOPT; the library is reused by another process and keyed by the NLP."""
    n0 = len(solvers.compilations)
    mpc = sb.vehicle_mpcs(SolverSettings(path="ipopt-compiled"), designs, agents=(1,))[1]
    assert mpc._hard.solver.compiled and mpc._soft.solver.compiled
    assert len(solvers.compilations) == n0 + 2
    for inst, ref in zip(vehicle_instances[1], vehicle_reference[1]):
        r = sb.solve_vehicle_instance(mpc, inst)
        assert r.status == ref.status and r.iterations == ref.iterations and r.solver_path == "ipopt-compiled"
        np.testing.assert_allclose(r.inputs, ref.inputs, rtol=0, atol=1e-9)

    def libs() -> dict[str, int]:
        return {p.name: p.stat().st_mtime_ns for p in Path(cache).glob("vehicle_mpc*.so")}

    before = libs()
    assert len(before) == 2 and not list(Path(cache).glob(".*.tmp"))
    # a second build in another process loads the cached libraries: nothing compiled, files untouched
    code = (
        "from rrmpc.agents import solvers; from rrmpc.agents.solvers import SolverSettings; "
        "from rrmpc.orchestrator import solver_bench as sb; "
        "m = sb.vehicle_mpcs(SolverSettings(path='ipopt-compiled'), agents=(1,))[1]; "
        "print(len(solvers.compilations), m._hard.solver.compiled, m._hard.solver.library.name)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=os.environ.copy(), timeout=120)
    assert out.returncode == 0, out.stderr
    count, compiled, name = out.stdout.split()
    assert (count, compiled) == ("0", "False") and name in before
    assert libs() == before

    # another NLP (horizon 6) is another cache entry; the old entries stay
    short = sb.vehicle_mpcs(SolverSettings(path="ipopt-compiled"), designs, agents=(1,), horizon_steps=6)[1]
    assert short._hard.solver.compiled and short._hard.solver.library.name not in before
    after = libs()
    assert len(after) == 4 and all(after[k] == v for k, v in before.items())


def test_vehicle_sqp_compiled_path_shares_one_library(cache, designs, vehicle_instances, vehicle_reference) -> None:
    """SQP on generated C reaches IPOPT's optimum like SQP; every SQP setting (QP solver, real-time
    mode) loads the one library of the NLP, which is not the IPOPT path's; its fallback and the
    soft NLP load IPOPT's libraries."""
    n0 = len(solvers.compilations)
    mpc = sb.vehicle_mpcs(SolverSettings(path="sqp-compiled", qpsol="osqp"), designs, agents=(1,))[1]
    assert mpc._hard.solver.compiled and "sqpmethod" in mpc._hard.solver.library.name
    for inst, ref in zip(vehicle_instances[1], vehicle_reference[1]):
        r = sb.solve_vehicle_instance(mpc, inst)
        assert r.status == ref.status and r.solver_path in ("sqp-compiled", "sqp->ipopt")
        np.testing.assert_allclose(r.inputs, ref.inputs, rtol=0, atol=TOL_U)
        assert r.cost == pytest.approx(ref.cost, rel=TOL_COST_REL, abs=TOL_COST_ABS)
    compiled = len(solvers.compilations) - n0
    other = sb.vehicle_mpcs(SolverSettings(path="sqp-compiled", qpsol="qrqp", rti_iterations=1), designs,
                            agents=(1,))[1]
    assert not other._hard.solver.compiled and other._hard.solver.library == mpc._hard.solver.library
    assert len(solvers.compilations) - n0 == compiled  # the second setting compiled nothing
    # the hard NLP's SQP functions once; IPOPT's libraries of the hard NLP (its fallback) and of
    # the soft one (IPOPT's on an SQP path) are compiled too, as this path is (or were already
    # cached by an IPOPT-compiled test of the session)
    assert 1 <= compiled <= 3
    assert mpc._soft.solver.settings.path == "ipopt-compiled" and mpc._soft.solver.library is not None
    assert mpc._soft.solver.library.is_file()
    ipopt_hard = sb.vehicle_mpcs(SolverSettings(path="ipopt-compiled"), designs, agents=(1,))[1]._hard.solver
    assert mpc._hard.solver.fallback_library == ipopt_hard.library and ipopt_hard.library.is_file()
    assert not ipopt_hard.compiled  # the SQP path's fallback had compiled it

