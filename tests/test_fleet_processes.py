"""Chapter 3 end to end: one controller process per vehicle, the plant, the attacker, over Zenoh.

* `rrmpc run fleet-thesis` runs six processes that exchange sequences only over Zenoh, and
  its trajectory is bit-identical run to run and to the in-process harness; so is a
  generated 12-vehicle ring's (15 processes forked from the run's zygote), and a run whose
  roles start as fresh interpreters (``RRMPC_ROLE_START=exec``);
* `rrmpc compare` of the four methods writes every figure;
* the acceptance numbers on fleet-thesis and on a generated 6-vehicle ring;
* a vehicle controller that exits mid-run is detected and the recording stays readable.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest
from runs import RRMPC, assert_identical, load_npz, rrmpc

from rrmpc.agents.build import fleet_designs
from rrmpc.orchestrator.fleet.recording import fleet_metrics
from rrmpc.orchestrator.generate import fleet_scenario
from rrmpc.orchestrator.harness import run_in_process
from rrmpc.orchestrator.scenarios import load_scenario

#: The DoS of the generated scaling fleets (`rrmpc generate fleet --alpha 2 --gamma 0.3`).
ATTACK_FD = {"kind": "frequency-duration", "alpha": 2.0, "gamma": 0.3}


@pytest.fixture(scope="module")
def fleet_runs(tmp_path_factory: pytest.TempPathFactory) -> list[Path]:
    base = tmp_path_factory.mktemp("fleet")
    outs = []
    for n in (1, 2):
        out = base / f"run{n}"
        res = rrmpc("run", "fleet-thesis", "--steps", "60", "--out", str(out), "--no-figures", "--quiet")
        assert res.returncode == 0, res.stderr
        outs.append(out)
    return outs


@pytest.mark.process
def test_fleet_run_is_six_processes_over_zenoh(fleet_runs: list[Path]) -> None:
    roles = json.loads((fleet_runs[0] / "manifest.json").read_text())["roles"]
    expected = {"plant", "attacker", "orchestrator", *(f"controller/veh/{i}" for i in range(1, 5))}
    assert set(roles) == expected
    assert len({r["pid"] for r in roles.values()}) == 7 and len({r["zid"] for r in roles.values()}) == 7
    # Neighbour sequences really crossed the attacker: every neighbour edge has decisions.
    applied = json.loads((fleet_runs[0] / "attacks.json").read_text())["applied"]
    edges = {a["edge"] for a in applied}
    assert {"veh/3->1", "veh/1->2", "veh/1->3", "veh/2->4"} <= edges
    dropped = sum(1 for a in applied if not a["forwarded"])
    metrics = json.loads((fleet_runs[0] / "metrics.json").read_text())
    assert dropped == metrics["attacked_edge_steps"] > 10


@pytest.mark.process
def test_fleet_lockstep_is_bit_identical_and_equals_harness(fleet_runs: list[Path], tmp_path: Path) -> None:
    a, b = (load_npz(d / "trajectory.npz") for d in fleet_runs)
    assert_identical(a, b)
    scn = load_scenario("fleet-thesis").with_overrides(steps=60)
    np.savez(tmp_path / "h.npz", **run_in_process(scn).arrays())
    assert_identical(a, load_npz(tmp_path / "h.npz"))


@pytest.mark.process
def test_twelve_vehicle_processes_equal_the_in_process_run(tmp_path: Path) -> None:
    scn = fleet_scenario(12, "ring", coupling_weight=0.1, steps=12, attack=dict(ATTACK_FD))
    path = tmp_path / "ring12.toml"
    path.write_text(scn.to_toml())
    out = tmp_path / "run"
    res = rrmpc("run", str(path), "--out", str(out), "--no-figures", "--quiet")
    assert res.returncode == 0, res.stderr
    manifest = json.loads((out / "manifest.json").read_text())
    pids = {r["pid"] for r in manifest["roles"].values()}
    assert len(manifest["roles"]) == 15 and len(pids) == 15 and os.getpid() not in pids
    assert len(list((out / "logs").glob("*.log"))) == 14  # one per role: the zygote's is not among them
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["complete"] and metrics["startup"]["roles"] == 14 and metrics["startup"]["ready_s"] > 0
    np.savez(tmp_path / "h.npz", **run_in_process(scn).arrays())
    assert_identical(load_npz(out / "trajectory.npz"), load_npz(tmp_path / "h.npz"))


@pytest.mark.process
def test_roles_started_as_fresh_interpreters_give_the_same_run(tmp_path: Path) -> None:
    out = tmp_path / "run"
    env = {**os.environ, "RRMPC_ROLE_START": "exec"}
    res = subprocess.run([*RRMPC, "run", "fleet-thesis", "--steps", "8", "--out", str(out), "--no-figures", "--quiet"],
                         capture_output=True, text=True, timeout=300, stdin=subprocess.DEVNULL, env=env)
    assert res.returncode == 0, res.stderr
    assert sorted(p.name for p in (out / "logs").iterdir()) == sorted(
        f"{r.replace('/', '_')}.log" for r in ("plant", "attacker", *(f"controller/veh/{i}" for i in range(1, 5))))
    np.savez(tmp_path / "h.npz", **run_in_process(load_scenario("fleet-thesis").with_overrides(steps=8)).arrays())
    assert_identical(load_npz(out / "trajectory.npz"), load_npz(tmp_path / "h.npz"))


def _metrics(scn) -> dict:
    sink = run_in_process(scn)
    return fleet_metrics(scn, sink.arrays(), sink.rec.solve_ms, 0.0, fleet_designs(scn.data))


def _with_axes(scn, method: str, **axes: str):
    """`scn` with another preset and explicit axis keys of [fleet] over it."""
    import copy

    from rrmpc.scenario import scenario_from_dict

    d = copy.deepcopy(scn.data)
    d["scenario"]["method"] = method
    d["fleet"].update(axes)
    return scenario_from_dict(d)


def test_fleet_thesis_acceptance_numbers() -> None:
    scn = load_scenario("fleet-thesis")
    proposed = _metrics(scn)
    standard = _metrics(scn.with_overrides(method="standard"))
    robust_only = _metrics(scn.with_overrides(method="robust-only"))
    assert all(proposed["final_in_omega_star"]) and all(standard["final_in_omega_star"])
    assert proposed["state_violations"] == 0 and proposed["input_violations"] == 0
    # Reference numbers (lockstep is a pure function of scenario and seed).
    assert proposed["ds_mean_m"] == pytest.approx(0.01593, abs=2e-4)
    assert robust_only["ds_mean_m"] == pytest.approx(0.01594, abs=2e-4)
    assert standard["ds_mean_m"] == pytest.approx(0.02050, abs=2e-4)
    # The fair standard DMPC keeps its untightened state constraint: no vehicle leaves X
    # either; what separates it from robust-only (same zero sequences, no dual mode) is the
    # tightening, which shortens the transient (ds_mean -22 %).
    assert standard["state_violations"] == 0 and standard["input_violations"] == 0
    assert robust_only["ds_mean_m"] < 0.8 * standard["ds_mean_m"]
    # x3(0) is outside the feasible set of the tightened problem: one counted, survived solve.
    assert proposed["infeasible_solves"] == 1 and standard["infeasible_solves"] == 0
    # Algorithm 2 re-checks (3.12) at every step; here it never fails once it held.
    assert proposed["dual_mode_step"] == 11 and proposed["feedback_mode_from_step"] == 11
    assert proposed["dual_mode_exits"] == 0 and proposed["feedback_steps"] == 89
    # Without any state constraint (terminal only), vehicles 3 and 4 leave X.
    terminal_only = _metrics(_with_axes(scn, "standard", constraint="terminal-only"))
    assert terminal_only["state_violations"] == 3
    assert terminal_only["ds_mean_m"] == pytest.approx(0.02261, abs=2e-4)


@pytest.mark.slow
def test_six_vehicle_ring_with_stronger_coupling_and_attacks_on_every_edge() -> None:
    scn = fleet_scenario(6, "ring", coupling_weight=0.2, seed=1,
                         attack={"kind": "frequency-duration", "alpha": 3.0, "gamma": 0.4})
    assert scn.data["attack"]["rules"][0]["edges"] == ["*->*"]
    proposed = _metrics(scn)
    standard = _metrics(scn.with_overrides(method="standard"))
    assert proposed["attacked_edge_steps"] > 150
    assert all(proposed["final_in_omega_star"]) and len(proposed["final_in_omega_star"]) == 6
    assert proposed["state_violations"] == 0 and proposed["input_violations"] == 0
    # A tie: the lengthened sequences change d_s by well under 1 % here (README, chapter 3).
    assert proposed["ds_mean_m"] <= standard["ds_mean_m"] * 1.01
    assert proposed["ds_mean_m"] == pytest.approx(0.02624, abs=2e-4)


@pytest.mark.process
@pytest.mark.slow
def test_compare_four_methods_writes_every_figure(tmp_path: Path) -> None:
    out = tmp_path / "cmp"
    res = rrmpc("compare", "fleet-thesis", "--methods", "proposed,robust-only,standard,fused", "--steps", "40",
                "--out", str(out), "--quiet", timeout=600)
    assert res.returncode == 0, res.stderr
    for png in ("attacks.png", "states.png", "omega_star.png", "torques.png", "deviation.png"):
        assert (out / png).stat().st_size > 10_000
        for m in ("proposed", "robust-only", "standard", "fused"):
            assert (out / m / png).stat().st_size > 10_000
    table = json.loads((out / "compare.json").read_text())["methods"]
    assert set(table) == {"proposed", "robust-only", "standard", "fused"}


@pytest.mark.process
@pytest.mark.slow
def test_vehicle_controller_exit_is_detected(tmp_path: Path) -> None:
    out = tmp_path / "run"
    proc = subprocess.Popen([*RRMPC, "run", "fleet-thesis", "--steps", "5000", "--out", str(out), "--no-figures",
                             "--quiet"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:
            ev = out / "events.jsonl"
            if ev.exists() and ev.read_text().count('"event": "step"') >= 15:
                break
            time.sleep(0.2)
        else:
            pytest.fail("the fleet run never reached step 15")
        pid = json.loads((out / "manifest.json").read_text())["roles"]["controller/veh/2"]["pid"]
        os.kill(pid, signal.SIGTERM)  # a clean exit: its liveliness token goes away
        _, stderr = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 1
    lines = [ln for ln in stderr.splitlines() if ln.startswith("rrmpc: error:")]
    assert len(lines) == 1 and "controller/veh/2" in lines[0], stderr
    assert "Traceback" not in stderr
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["complete"] is False and "controller/veh/2" in metrics["error"]
    traj = load_npz(out / "trajectory.npz")
    n = len(traj["source"])
    assert 15 <= n < 5000 and traj["x"].shape == (n + 1, 4, 2) and np.all(np.isfinite(traj["x"]))
