"""Process-level end-to-end runs: roles as separate OS processes over Zenoh.

* lockstep runs are bit-identical run to run, and equal to the in-process harness;
* the manifest shows every role as its own process with its own Zenoh id;
* a role killed mid-run ends the run with a one-line error, not a hang, and the
  recording up to that point stays readable;
* the realtime clock runs and counts its deadline misses.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest
from runs import RRMPC, assert_identical, load_npz, rrmpc

from rrmpc.orchestrator.harness import run_in_process
from rrmpc.orchestrator.scenarios import load_scenario

pytestmark = [pytest.mark.process]

@pytest.fixture(scope="module")
def two_runs(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    base = tmp_path_factory.mktemp("det")
    outs = []
    for n in (1, 2):
        out = base / f"run{n}"
        res = rrmpc("run", "auv-long-dos", "--steps", "80", "--out", str(out), "--no-figures", "--quiet")
        assert res.returncode == 0, res.stderr
        outs.append(out)
    return outs[0], outs[1]


@pytest.mark.parametrize("scenario, method", [("auv-nominal", "proposed"), ("auv-short-dos", "standard"),
                                              ("auv-long-dos", "proposed-tau")])
def test_every_auv_scenario_runs_the_same_over_zenoh_and_in_memory(scenario: str, method: str,
                                                                   tmp_path: Path) -> None:
    """The same nodes on the Zenoh bus (separate processes) and on the memory bus (one process)."""
    res = rrmpc("run", scenario, "--method", method, "--steps", "40", "--out", str(tmp_path / "d"), "--no-figures",
                "--quiet")
    assert res.returncode == 0, res.stderr
    scn = load_scenario(scenario).with_overrides(steps=40, method=method)
    np.savez(tmp_path / "m.npz", **run_in_process(scn).arrays())
    assert_identical(load_npz(tmp_path / "d" / "trajectory.npz"), load_npz(tmp_path / "m.npz"))


def test_lockstep_runs_are_bit_identical(two_runs: tuple[Path, Path]) -> None:
    a, b = two_runs
    assert_identical(load_npz(a / "trajectory.npz"), load_npz(b / "trajectory.npz"))


def test_distributed_run_equals_in_process_harness(two_runs: tuple[Path, Path], tmp_path: Path) -> None:
    scn = load_scenario("auv-long-dos").with_overrides(steps=80)
    np.savez(tmp_path / "harness.npz", **run_in_process(scn).arrays())
    assert_identical(load_npz(two_runs[0] / "trajectory.npz"), load_npz(tmp_path / "harness.npz"))
    # The attack really happened: some torque packets were dropped and the buffer replayed.
    traj = load_npz(two_runs[0] / "trajectory.npz")
    assert traj["ca_jammed"].sum() > 5
    assert np.isin(traj["source"], (1, 2)).sum() == traj["ca_jammed"].sum()  # buffered or exhausted


def test_manifest_lists_distinct_processes(two_runs: tuple[Path, Path]) -> None:
    manifest = json.loads((two_runs[0] / "manifest.json").read_text())
    roles = manifest["roles"]
    assert {"plant", "controller/auv", "attacker", "orchestrator"} <= set(roles)
    pids = [roles[r]["pid"] for r in roles]
    zids = [roles[r]["zid"] for r in roles]
    assert len(set(pids)) == len(pids) and len(set(zids)) == len(zids)
    for role in ("plant", "controller/auv", "attacker"):
        assert roles[role]["pid"] == roles[role]["launched_pid"]
    # Where each role ran: this host, and this process's container (None outside one) for all.
    from rrmpc.wire.runtime import container_id

    for role, entry in roles.items():
        assert entry["host"] == socket.gethostname(), role
        assert entry["container"] == container_id(), role
    assert manifest["seed"] == 1 and manifest["clock"] == "lockstep"
    metrics = json.loads((two_runs[0] / "metrics.json").read_text())
    assert metrics["complete"] is True and metrics["steps"] == 80
    attacks = json.loads((two_runs[0] / "attacks.json").read_text())
    dropped = sum(1 for a in attacks["applied"] if a["edge"] == "auv/ca" and not a["forwarded"])
    assert dropped == metrics["attacked_steps_ca"]


@pytest.mark.slow
@pytest.mark.parametrize("victim", ["attacker", "controller/auv"])
def test_killed_role_ends_the_run_with_a_clear_error(tmp_path: Path, victim: str) -> None:
    out = tmp_path / "run"
    proc = subprocess.Popen([*RRMPC, "run", "auv-nominal", "--steps", "3000", "--out", str(out), "--no-figures",
                             "--quiet"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    try:
        deadline = time.monotonic() + 120
        events = out / "events.jsonl"
        while time.monotonic() < deadline:
            if events.exists() and events.read_text().count('"event": "step"') >= 20:
                break
            time.sleep(0.2)
        else:
            pytest.fail("the run never reached step 20")
        pid = json.loads((out / "manifest.json").read_text())["roles"][victim]["pid"]
        os.kill(pid, signal.SIGKILL)
        _, stderr = proc.communicate(timeout=60)  # a hang fails here
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 1
    lines = [ln for ln in stderr.splitlines() if ln.startswith("rrmpc: error:")]
    assert len(lines) == 1 and victim in lines[0], stderr
    assert "Traceback" not in stderr
    # The recording up to the failure is complete and readable.
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["complete"] is False and victim in metrics["error"]
    traj = load_npz(out / "trajectory.npz")
    assert 20 <= len(traj["source"]) < 3000
    assert np.all(np.isfinite(traj["x"]))
    steps = [json.loads(ln) for ln in (out / "events.jsonl").read_text().splitlines()]
    assert steps[-1]["event"] == "run_end"
    # No role outlives the run.
    for role in json.loads((out / "manifest.json").read_text())["roles"].values():
        with pytest.raises(ProcessLookupError):
            os.kill(role["pid"], 0)


@pytest.mark.slow
def test_realtime_clock_runs_and_counts_deadlines(tmp_path: Path) -> None:
    out = tmp_path / "rt"
    res = rrmpc("run", "auv-short-dos", "--steps", "40", "--clock", "realtime", "--out", str(out), "--quiet")
    assert res.returncode == 0, res.stderr
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["complete"] is True and metrics["clock"] == "realtime"
    assert metrics["steps"] == 40
    # Wall-clock losses depend on the machine's load: only their bookkeeping is asserted.
    assert isinstance(metrics["late_packets"], int) and isinstance(metrics["clock_overruns"], int)
    assert np.isfinite(metrics["pos_rmse_m"])
    for png in ("xy.png", "velocities.png", "torques.png", "errors.png"):
        assert (out / png).stat().st_size > 10_000
