"""The AUV controller's early recovery: after a step whose hard NLP failed, the soft NLP first.

Where the hard NLP would fail again, its solve is skipped; where the soft optimum needs no
slack, the hard NLP is solved from the same start as without the recovery. So the closed
loop is the same function of the scenario, at a fraction of the IPOPT iterations
(measured over whole runs by experiments/early_recovery.py).
"""

from __future__ import annotations

import copy

import numpy as np
import pytest
from runs import in_process_with

import rrmpc.agents.build as build
from rrmpc.orchestrator.scenarios import load_scenario
from rrmpc.scenario import scenario_from_dict


def _high_attack_standard(steps: int):
    """The attacked-fraction family's 61 % point (launch rate 0.38, bursts of 1-7 steps)."""
    d = copy.deepcopy(load_scenario("auv-short-dos").data)
    d["scenario"].update(method="standard", steps=steps)
    d["attack"]["rules"][0].update(rate=0.38, min_duration=1, max_duration=7)
    return scenario_from_dict(d)


def _loop(monkeypatch: pytest.MonkeyPatch, scn, early: bool) -> dict[str, np.ndarray]:
    return in_process_with(monkeypatch, scn, "auv_mpc_config", soft_first_after_infeasible=early)


def test_soft_first_is_the_default() -> None:
    assert build.auv_mpc_config_from_scenario(load_scenario("auv-nominal")).soft_first_after_infeasible


def test_early_recovery_keeps_the_closed_loop_and_saves_iterations(monkeypatch: pytest.MonkeyPatch) -> None:
    scn = _high_attack_standard(steps=40)
    late = _loop(monkeypatch, scn, early=False)
    early = _loop(monkeypatch, scn, early=True)
    failed = int(late["hard_infeasible"].sum())
    assert failed >= 20, "the scenario must sit in the standard baseline's failure regime"
    # what differs by design: the iterations, and on an SQP path the solver recorded where the hard
    # solve is skipped (the soft NLP's IPOPT, where hard-first records SQP's failure handed to IPOPT)
    for key in late:
        if key not in ("iterations", "solver_path"):
            assert np.array_equal(late[key], early[key], equal_nan=True), key
    skipped = late["solver_path"] != early["solver_path"]
    assert np.all(late["hard_infeasible"][skipped])
    # every failed hard solve after the first one of a run of failures is skipped
    assert early["iterations"].sum() < 0.8 * late["iterations"].sum()
    assert np.all(early["iterations"] <= late["iterations"])
