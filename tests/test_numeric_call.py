"""`NumericFunction`: a CasADi Function on NumPy buffers gives the usual call's results bit for bit."""

from __future__ import annotations

import copy
from typing import Any

import casadi as ca
import numpy as np
import pytest

from rrmpc.agents import numeric_call
from rrmpc.agents.numeric_call import NumericFunction
from rrmpc.agents.solvers import SolverSettings, sqp_options
from rrmpc.orchestrator.harness import run_in_process
from rrmpc.orchestrator.scenarios import load_scenario
from rrmpc.scenario import scenario_from_dict


def _function() -> ca.Function:
    x, m, s = ca.SX.sym("x", 3), ca.SX.sym("M", 2, 3), ca.SX.sym("s")
    with_zero = ca.vertcat(x[0] * s, ca.SX(1, 1), ca.sin(x[2]))  # a structural zero: a sparse result
    return ca.Function("f", [x, m, s], [ca.mtimes(m, x), with_zero, ca.sumsqr(x) + s, 2 * m.T],
                       ["x", "M", "s"], ["y", "z", "q", "Mt"])


def test_results_equal_casadis_call_bit_for_bit() -> None:
    f = _function()
    nf = NumericFunction(f)
    rng = np.random.default_rng(3)
    for _ in range(20):
        x, m, s = rng.normal(size=3), rng.normal(size=(2, 3)), float(rng.normal())
        for ref, got in zip(f(x, m, s), nf(x, m, s)):
            ref = np.array(ref)
            if isinstance(got, float):
                assert ref.shape == (1, 1) and got == ref.item()
            else:
                assert got.shape == ref.shape and np.array_equal(got, ref)
        by_name = nf(x=x.reshape(1, 3), M=m, s=s)  # a row for a column vector, as CasADi allows
        assert sorted(by_name) == ["Mt", "q", "y", "z"]
        assert np.array_equal(by_name["y"], np.array(f(x=x, M=m, s=s)["y"]))


def test_inputs_left_out_take_the_functions_defaults_and_scalars_broadcast() -> None:
    f = _function()
    nf = NumericFunction(f)
    x, m = np.array([1.0, -2.0, 0.5]), np.ones((2, 3))
    assert nf(x=x, M=m)["q"] == float(f(x=x, M=m)["q"])  # s: its default, 0
    assert np.array_equal(nf(x=7.0, M=m, s=1.0)["y"], np.array(f(x=7.0, M=m, s=1.0)["y"]))


def test_bad_calls_fail_with_one_clear_error() -> None:
    nf = NumericFunction(_function())
    m = np.ones((2, 3))
    with pytest.raises(ValueError, match="input 'x' has shape \\(4,\\), the function takes 3x1"):
        nf(np.zeros(4), m, 1.0)
    with pytest.raises(ValueError, match="input 'M' has shape \\(3, 2\\), the function takes 2x3"):
        nf(np.zeros(3), m.T, 1.0)
    with pytest.raises(TypeError, match="no input named 'w'"):
        nf(x=np.zeros(3), w=1.0)
    with pytest.raises(TypeError, match="takes 3 inputs, got 2"):
        nf(np.zeros(3), m)


def test_stats_are_those_of_the_last_call_alone() -> None:
    x = ca.SX.sym("x", 2)
    nlp = {"x": x, "f": ca.sumsqr(x - 1) + x[0] ** 4, "g": x[0] + x[1]}
    opts = {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes", "error_on_fail": False}
    plain = ca.nlpsol("plain", "ipopt", nlp, opts)
    numeric = NumericFunction(ca.nlpsol("numeric", "ipopt", nlp, opts), error_on_fail=False)
    for call in range(4):
        plain(x0=0.2 * call, lbg=0, ubg=1)
        numeric(x0=0.2 * call, lbg=0, ubg=1)
        if call == 1:
            continue  # a call whose stats nobody reads: the next call's are its own all the same
        ref, got = plain.stats(), numeric.stats()
        for key in ("iter_count", "n_call_nlp_f", "n_call_nlp_grad_f", "n_call_nlp_hess_l", "n_call_nlp_jac_g"):
            assert got[key] == ref[key] > 0, key
        running = numeric._buffer.stats()["t_wall_nlp_hess_l"]  # what the buffer's memory has summed up
        assert 0 < got["t_wall_nlp_hess_l"] and (call == 0 or got["t_wall_nlp_hess_l"] < running)
        assert numeric.stats()["n_call_nlp_f"] == ref["n_call_nlp_f"]  # read twice: the same


def _infeasible_sqp() -> tuple[dict, dict]:
    x = ca.SX.sym("x", 2)
    nlp = {"x": x, "f": ca.sumsqr(x), "g": ca.sumsqr(x)}
    return nlp, {"x0": np.array([3.0, 1.0]), "ubg": -1.0}  # x'x <= -1: no feasible point


def test_a_solver_that_fails_quietly_returns_its_iterate_and_stats_as_casadi_does() -> None:
    nlp, args = _infeasible_sqp()
    opts = sqp_options(SolverSettings(path="sqp", qpsol="osqp"))  # error_on_fail off
    plain = ca.nlpsol("plain", "sqpmethod", nlp, opts)
    numeric = NumericFunction(ca.nlpsol("numeric", "sqpmethod", nlp, opts), error_on_fail=False)
    ref, got = plain(**args), numeric(**args)
    assert np.array_equal(got["x"], np.array(ref["x"])) and got["f"] == float(ref["f"])
    assert not numeric.stats()["success"]
    assert numeric.stats()["return_status"] == plain.stats()["return_status"]
    assert numeric.stats()["iter_count"] == plain.stats()["iter_count"] > 0


def test_a_failing_evaluation_raises_when_the_function_says_so() -> None:
    nlp, args = _infeasible_sqp()
    opts = {**sqp_options(SolverSettings(path="sqp", qpsol="osqp")), "error_on_fail": True}
    with pytest.raises(RuntimeError, match="failed"):
        NumericFunction(ca.nlpsol("strict", "sqpmethod", nlp, opts))(**args)


def test_a_solve_that_reports_failure_quietly_gives_casadis_results(monkeypatch: pytest.MonkeyPatch) -> None:
    """The fused method's first step on SQP + OSQP: vehicle 1's hard NLP has no feasible point,
    SQP stops with a failure flag (the call's return code 1, "Non_Regular_Sensitivities").
    With the solver's error_on_fail off, the iterate and stats are those of CasADi's own call."""
    d = copy.deepcopy(load_scenario("fleet-thesis").data)
    d["scenario"].update(method="fused", steps=1)
    d["solver"] = {"path": "sqp", "qpsol": "osqp"}
    failed: list[tuple[NumericFunction, dict[str, Any], dict[str, Any], dict[str, Any]]] = []
    call = numeric_call.NumericFunction.__call__

    def noting(self: NumericFunction, *args: Any, **named: Any) -> Any:
        out = call(self, *args, **named)
        if self._buffer.ret() != 0 and not failed:
            failed.append((self, {k: np.array(v, float) for k, v in named.items()}, out, self.stats()))
        return out

    monkeypatch.setattr(numeric_call.NumericFunction, "__call__", noting)
    run_in_process(scenario_from_dict(d))
    assert failed, "the scenario's first step must have a solve that reports failure"
    numeric, args, got, stats = failed[0]
    assert not stats["success"] and stats["return_status"] == "Non_Regular_Sensitivities"
    ref = numeric.function(**args)
    for key, value in got.items():
        assert np.array_equal(np.array(ref[key]).ravel(), np.ravel(value), equal_nan=True), key
    assert numeric.function.stats()["return_status"] == stats["return_status"]


def test_a_function_that_keeps_no_statistics_gives_the_same_results_and_refuses_stats() -> None:
    f = _function()
    kept, lean = NumericFunction(f), NumericFunction(f, keep_stats=False)
    rng = np.random.default_rng(5)
    for _ in range(5):
        x, m, s = rng.normal(size=3), rng.normal(size=(2, 3)), float(rng.normal())
        for ref, got in zip(kept(x, m, s), lean(x, m, s)):
            assert np.array_equal(np.asarray(ref), np.asarray(got))
    with pytest.raises(RuntimeError, match="keep_stats=False"):
        lean.stats()
