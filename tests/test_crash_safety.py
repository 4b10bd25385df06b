"""Faults that must not corrupt a run: a hung role, a torn step log, bad input to summarise.

* A SIGSTOPped controller in lockstep: the run ends within the phase timeout naming it.
* The step log stops at a torn last line; ``rrmpc summarise`` refuses bad input in one line.

The SIGKILLed orchestrator (its roles end by themselves, ``rrmpc summarise`` rebuilds the
flushed prefix) and the roles that join only the run they were started for are probes of
test_adversary.py.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from runs import RRMPC, alive, role_pids, rrmpc, wait_for_steps

from rrmpc.orchestrator.events import STEPS_FILE, StepLog, read_steps
from rrmpc.orchestrator.scenarios import load_scenario
from rrmpc.wire.errors import Stop


def test_summarise_bad_input_is_one_line(tmp_path: Path) -> None:
    result = rrmpc("summarise", str(tmp_path))
    assert result.returncode == 2 and result.stderr.startswith("rrmpc: error:") and result.stderr.count("\n") == 1
    (tmp_path / "scenario.toml").write_text(load_scenario("auv-nominal").to_toml())
    (tmp_path / STEPS_FILE).write_text('{"k": 0, "done": [[')  # torn first line: nothing flushed
    result = rrmpc("summarise", str(tmp_path))
    assert result.returncode == 2 and "no recorded step" in result.stderr


def test_step_log_stops_at_a_torn_line(tmp_path: Path) -> None:
    log = StepLog(tmp_path / STEPS_FILE)
    body = {"k": 0, "phase": "actuate", "sent": {}, "record": {"x": [0.1, float("nan"), 1e300, -0.0]}}
    log.write(0, {("plant", "actuate"): body}, {"auv/ca"})
    log.write(1, {("plant", "actuate"): body}, set())
    log.close()
    with (tmp_path / STEPS_FILE).open("a") as f:
        f.write('{"k": 2, "done": [["plant", "act')
    steps = list(read_steps(tmp_path / STEPS_FILE))
    assert [s[0] for s in steps] == [0, 1]
    k, done, dropped, _, links = steps[0]
    assert links == {}
    assert dropped == {"auv/ca"} and list(done) == [("plant", "actuate")]
    x = done[("plant", "actuate")]["record"]["x"]
    assert x[0] == 0.1 and np.isnan(x[1]) and x[2] == 1e300 and np.signbit(x[3])


@pytest.mark.slow
def test_stopped_controller_ends_the_run_within_the_phase_timeout(tmp_path: Path) -> None:
    out = tmp_path / "stopped"
    proc = subprocess.Popen([*RRMPC, "run", "auv-nominal", "--steps", "3000", "--out", str(out), "--no-figures",
                             "--quiet", "--phase-timeout", "2"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, start_new_session=True)
    pid = None
    try:
        wait_for_steps(out, 20, proc)
        pid = role_pids(out)["controller/auv"]
        os.kill(pid, signal.SIGSTOP)
        _, stderr = proc.communicate(timeout=120)  # a hang fails here
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
        if pid is not None and alive(pid):
            os.kill(pid, signal.SIGKILL)
    assert proc.returncode == 1
    lines = [ln for ln in stderr.splitlines() if ln.startswith("rrmpc: error:")]
    assert len(lines) == 1, stderr
    # The phase timeout (2 s), not Zenoh's lease (10 s), ends it, and names the stopped role.
    assert "timed out after 2 s" in lines[0] and "still waiting on controller/auv" in lines[0], lines[0]
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["complete"] is False and "controller/auv" in metrics["error"]
    assert metrics["steps"] == len(list(read_steps(out / STEPS_FILE))) >= 20


def test_phase_timeout_flag_is_checked() -> None:
    result = rrmpc("run", "auv-nominal", "--phase-timeout", "0", "--steps", "2")
    assert result.returncode == 2 and "--phase-timeout" in result.stderr and result.stderr.count("\n") == 1


def test_the_next_local_run_removes_a_killed_runs_credentials(tmp_path: Path) -> None:
    from rrmpc.orchestrator.runner import SECRETS_PREFIX, remove_orphaned_secrets

    gone = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    dead, alive = int(gone.stdout), os.getpid()
    orphan = tmp_path / f"{SECRETS_PREFIX}{dead}-abc"
    mine = tmp_path / f"{SECRETS_PREFIX}{alive}-def"
    other = tmp_path / f"{SECRETS_PREFIX}xyz"  # not of this naming: never touched
    for d in (orphan, mine, other):
        (d / "keys").mkdir(parents=True)
    assert remove_orphaned_secrets(tmp_path) == [orphan]
    assert not orphan.exists() and mine.exists() and other.exists()


def _interrupted(**_args: object) -> None:
    raise Stop("SIGTERM")  # what the role's signal handler raises, wherever the main thread is


def test_a_signal_during_a_solve_ends_the_role_instead_of_failing_the_solve() -> None:
    """The MPCs guard their solves against any failure (a failed solve must not end the
    controller), but a SIGTERM that comes during one is not a failure: `Stop` passes the guard."""
    from rrmpc.agents.solvers import SolverSettings
    from rrmpc.orchestrator.solver_bench import auv_mpc, vehicle_mpcs

    vehicle = vehicle_mpcs(SolverSettings(path="sqp", qpsol="osqp"), agents=(1,))[1]
    vehicle._hard.solver = _interrupted  # type: ignore[assignment]
    with pytest.raises(Stop):
        vehicle.solve(0, np.array([0.8, -0.3]), [np.zeros((vehicle.N, 2))], [0.1])
    auv = auv_mpc(SolverSettings())
    auv._hard.solver = _interrupted  # type: ignore[assignment]
    with pytest.raises(Stop):
        auv.solve(0, np.array([-0.1, 0.1, 0.0349, 5.0, 1.0, 0.0]))
