"""The vehicle controller's early recovery: after a step whose hard NLP of P_i failed, the soft NLP first.

Where the hard NLP would fail again its solve is skipped; where the soft optimum needs no
slack, the hard NLP is solved from the same start as without the recovery. So the fleet's
closed loop is the same function of the scenario with fewer solver iterations. The fused
method of the thesis fleet (Remark 7) starts outside its constraint set: vehicles 2-4 fail
the hard NLP for up to three steps in a row.
"""

from __future__ import annotations

import copy

import numpy as np
import pytest
from runs import in_process_with

from rrmpc.agents.vehicle_mpc import VehicleMpcConfig
from rrmpc.orchestrator.scenarios import load_scenario
from rrmpc.scenario import scenario_from_dict


def _fused(steps: int, solver: dict | None = None):
    d = copy.deepcopy(load_scenario("fleet-thesis").data)
    d["scenario"].update(method="fused", steps=steps)
    if solver:
        d["solver"] = solver
    return scenario_from_dict(d)


def _loop(monkeypatch: pytest.MonkeyPatch, scn, early: bool) -> dict[str, np.ndarray]:
    return in_process_with(monkeypatch, scn, "_controller_config", soft_first_after_infeasible=early)


def test_soft_first_is_the_default() -> None:
    assert VehicleMpcConfig().soft_first_after_infeasible


@pytest.mark.parametrize("solver", [{"path": "ipopt"}, {"path": "sqp", "qpsol": "osqp"}], ids=["ipopt", "sqp-osqp"])
def test_early_recovery_keeps_the_fleet_closed_loop_and_saves_iterations(
        monkeypatch: pytest.MonkeyPatch, solver: dict) -> None:
    scn = _fused(steps=12, solver=solver)
    late = _loop(monkeypatch, scn, early=False)
    early = _loop(monkeypatch, scn, early=True)
    failed = late["hard_infeasible"]
    assert int(failed.sum()) >= 8, "the scenario must have runs of failed hard NLPs"
    assert int((failed[1:] & failed[:-1]).sum()) >= 4, "and failures on consecutive steps"
    for key in late:
        if key not in ("iterations", "solver_path"):
            if late[key].dtype.kind != "f":
                assert np.array_equal(late[key], early[key]), key
            elif solver["path"] == "ipopt":  # IPOPT: bit-identical
                assert np.array_equal(late[key], early[key], equal_nan=True), key
            else:  # OSQP adapts its step size over the calls, so a skipped call moves the last bits
                # (1.2e-10 relative on thrusts of 100 N, where SQP goes on to its 1e-14 minimum step)
                np.testing.assert_allclose(early[key], late[key], rtol=1e-9, atol=1e-9, equal_nan=True, err_msg=key)
    # a failed hard solve after a failed one is skipped: fewer iterations there, never more anywhere
    # on IPOPT; OSQP's state carried over the calls may cost SQP one more iteration on a later step
    slack = 0 if solver["path"] == "ipopt" else 1
    assert np.all(early["iterations"] <= late["iterations"] + slack)
    assert early["iterations"].sum() < late["iterations"].sum()
    again = failed[1:] & failed[:-1]
    assert np.all(early["iterations"][1:][again] < late["iterations"][1:][again])
