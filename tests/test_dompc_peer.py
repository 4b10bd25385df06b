"""The do-mpc peer (rrmpc.orchestrator.dompc_peer) solves the problem AuvMpc solves.

With do-mpc installed (the ``bench`` extra), on recorded closed-loop instances do-mpc's first
torque must equal AuvMpc's to 1e-6 N (measured: at most ~1e-11 N, i.e. rounding, with the
same IPOPT iteration counts): the two NLPs are the same problem, with the same warm start and
IPOPT options. The same comparison against a do-mpc problem with one weight changed must
show a difference of newtons, so the check can fail. (Measured on 60 instances: dropping
(2.18d) from the do-mpc problem moves the first torque by up to 1.6 kN on every instance;
relaxing (2.18c) by up to 3e-5 N on 16 of them, caught by the 1e-6 N tolerance.) Without do-mpc those tests are skipped;
the one-line reason of `dompc_available` is checked either way.
"""

from __future__ import annotations

import subprocess
import sys
from dataclasses import replace

import casadi as ca
import numpy as np
import pytest

from rrmpc.agents.auv_mpc import AuvMpc, AuvMpcConfig
from rrmpc.agents.solvers import SolverSettings
from rrmpc.models.auv import AuvParams
from rrmpc.models.reference import SineReference
from rrmpc.orchestrator import dompc_peer
from rrmpc.orchestrator.solver_bench import record_auv_instances, solve_auv_instance

TOLERANCE_N = 1e-6


@pytest.fixture(scope="module")
def instances():
    pytest.importorskip("do_mpc")
    return record_auv_instances(12)  # includes the first C-A burst (k = 10..13)


def test_reason_when_do_mpc_is_missing(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "do_mpc", None)  # `import do_mpc` raises ImportError
    reason = dompc_peer.dompc_available()
    assert reason == "do-mpc is not installed: pip install 'rrmpc[bench]'"
    assert "\n" not in reason
    with pytest.raises(RuntimeError, match="rrmpc\\[bench\\]"):
        dompc_peer.benchmark_dompc([], repeats=1)


def test_module_imports_without_do_mpc() -> None:
    code = ("import sys; sys.modules['do_mpc'] = None\n"
            "import rrmpc.orchestrator.dompc_peer as m\n"
            "assert m.dompc_available() == m.MISSING, m.dompc_available()\n")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr


def test_available_when_installed() -> None:
    pytest.importorskip("do_mpc")
    assert dompc_peer.dompc_available() is None


def test_prediction_step_is_auv_mpc_step() -> None:
    config, params = AuvMpcConfig(), AuvParams()
    mpc = AuvMpc(config, params, SineReference())
    x, F = ca.SX.sym("x", 6), ca.SX.sym("F", 3)
    ours = ca.Function("ours", [x, F], [dompc_peer.prediction_step(x, F, config, params)])
    theirs = ca.Function("theirs", [x, F], [mpc._step_force(x, F)])
    rng = np.random.default_rng(0)
    for _ in range(5):
        xv = rng.normal(size=6) * [1, 1, 1, 2, 1, 0.5]
        Fv = rng.uniform(-5500, 9000, size=3)
        assert np.array_equal(np.array(ours(xv, Fv)), np.array(theirs(xv, Fv)))


def test_first_torque_equals_auv_mpc(instances) -> None:
    peer = dompc_peer.DompcAuvMpc("project")
    project = AuvMpc(peer.config, peer.params, peer.reference)
    devs = []
    for inst in instances:
        F, ok, status = peer.solve_instance(inst)
        sol = solve_auv_instance(project, inst)
        assert ok, status
        assert sol.status == "optimal"
        devs.append(float(np.max(np.abs(F - sol.torque_sequence[0]))))
    assert max(devs) <= TOLERANCE_N, devs


def test_a_different_problem_is_detected(instances) -> None:
    config = replace(AuvMpcConfig(), weight_error=(2.0, 8.0, 1.0, 1.0, 1.0, 1.0))  # Q_11: 20 -> 2
    peer = dompc_peer.DompcAuvMpc("project", config=config)
    project = AuvMpc(AuvMpcConfig(), AuvParams(), SineReference())
    devs = [float(np.max(np.abs(peer.solve_instance(inst)[0] - solve_auv_instance(project, inst).torque_sequence[0])))
            for inst in instances[:4]]
    assert max(devs) > 1.0, devs


def test_benchmark_report(instances) -> None:
    report = dompc_peer.benchmark_dompc(instances[:3], repeats=1, default_path=SolverSettings(path="ipopt-compiled"))
    assert report["rrmpc_default"]["path"] == "ipopt-compiled" and report["ratio_p50_default"] > 0
    for entry, options in ((report, "project"), (report["default_options"], "default")):
        assert entry["options"] == options
        assert entry["compared"] == 3 and entry["dompc_failed"] == 0
        for key in ("dompc", "rrmpc_ipopt"):
            assert set(entry[key]) >= {"p50_ms", "p99_ms", "max_ms"}
        assert entry["ratio_p50"] > 0
    assert report["max_abs_dF_first_N"] <= TOLERANCE_N
    assert report["same_iterations"] == 3
