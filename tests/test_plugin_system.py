"""A third system registered as a plug-in runs through `rrmpc run` over processes.

`tests/toy_system.py` (a double integrator with one MPC controller) implements the System
protocol in one file; registering it through ``RRMPC_SYSTEMS`` is all the orchestrator,
the role processes and the in-process harness need.
"""

from __future__ import annotations

import json
import os
import subprocess
from pathlib import Path

import numpy as np
import pytest
from runs import RRMPC, assert_identical, load_npz

HERE = Path(__file__).resolve().parent

SCENARIO = """
[scenario]
name = "toy-dos"
system = "toy"
method = "mpc"
steps = 80

[toy]
initial_state = [1.0, 0.0]

[[attack.rules]]
edges = ["di/ca"]
kind = "intervals"
intervals = [[5, 4]]
"""


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env["RRMPC_SYSTEMS"] = "toy_system:SYSTEM"
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(HERE), env.get("PYTHONPATH", "")) if p)
    return env


def _run(tmp_path: Path, name: str, *extra: str) -> subprocess.CompletedProcess[str]:
    path = tmp_path / "toy.toml"
    path.write_text(SCENARIO)
    return subprocess.run([*RRMPC, "run", str(path), "--out", str(tmp_path / name), "--quiet", *extra],
                          capture_output=True, text=True, timeout=300, env=_env(), stdin=subprocess.DEVNULL)


@pytest.mark.process
def test_toy_system_runs_over_processes_and_equals_the_harness(tmp_path: Path) -> None:
    res = _run(tmp_path, "dist")
    assert res.returncode == 0, res.stderr
    metrics = json.loads((tmp_path / "dist" / "metrics.json").read_text())
    assert metrics["complete"] is True and metrics["system"] == "toy"
    assert metrics["attacked_steps"] == 4  # steps 5..8 of di/ca jammed, as scheduled
    assert abs(metrics["final_position_m"]) < 0.05  # the MPC brought p from 1 m to 0
    roles = json.loads((tmp_path / "dist" / "manifest.json").read_text())["roles"]
    assert set(roles) == {"plant", "controller/di", "attacker", "orchestrator"}
    assert len({r["pid"] for r in roles.values()}) == 4
    # The buffer covered the jammed steps: the applied input is the sequence sent at step 4.
    traj = load_npz(tmp_path / "dist" / "trajectory.npz")
    assert np.all(np.abs(traj["u"][5:9]) > 0) and traj["jammed"][5:9].all()
    res = _run(tmp_path, "mem", "--in-process")
    assert res.returncode == 0, res.stderr
    assert_identical(traj, load_npz(tmp_path / "mem" / "trajectory.npz"))


def test_unregistered_system_is_a_one_line_error(tmp_path: Path) -> None:
    path = tmp_path / "toy.toml"
    path.write_text(SCENARIO)
    res = subprocess.run([*RRMPC, "run", str(path), "--out", str(tmp_path / "x")], capture_output=True, text=True,
                         timeout=60, stdin=subprocess.DEVNULL)
    assert res.returncode == 2
    assert res.stderr.count("\n") == 1 and "toy" in res.stderr, res.stderr


def test_toy_system_fits_in_200_lines() -> None:
    assert len((HERE / "toy_system.py").read_text().splitlines()) < 200


def test_bad_plugin_spec_is_a_one_line_error(tmp_path: Path) -> None:
    env = {**_env(), "RRMPC_SYSTEMS": "no_such_module:SYSTEM"}
    res = subprocess.run([*RRMPC, "scenarios"], capture_output=True, text=True, timeout=60, env=env,
                         stdin=subprocess.DEVNULL)
    assert res.returncode == 2 and res.stderr.count("\n") == 1 and "RRMPC_SYSTEMS" in res.stderr, res.stderr
