"""Large fleets, one process per vehicle: what a role process imports, the designs the orchestrator
serves, the controller NLPs the zygote builds, the fleet-size limit, the start-up progress and
the role start method. The 12-vehicle ring's
processes against the in-process run are in ``tests/test_fleet_processes.py``.

Behaviour only; the timings are in ``rrmpc bench --only scaling`` (reported, never asserted).
"""

from __future__ import annotations

import dataclasses
import io
import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from runs import RRMPC, rrmpc

import rrmpc.agents.build as build
from rrmpc.orchestrator.generate import fleet_scenario
from rrmpc.orchestrator.progress import Progress
from rrmpc.orchestrator.system import get
from rrmpc.scenario.fleet import MAX_VEHICLES

ATTACK = {"kind": "frequency-duration", "alpha": 2.0, "gamma": 0.3}

#: What a role process has no use for: the plotting stack, the sweep engine, SciPy, and the
#: certificate stack (Zenoh does TLS itself; a role reads credentials only with --secrets-dir).
NOT_IN_A_ROLE = ("matplotlib", "dask", "distributed", "scipy", "cryptography", "pandas")

#: A vehicle role process as the run's zygote makes it: the zygote's imports (PRELOAD) and
#: warm-up, then what the role does before it serves (scenario, its node).
ROLE_IMPORTS = """
import importlib, json, sys
from rrmpc.orchestrator.zygote import PRELOAD, _warm
for name in PRELOAD:
    importlib.import_module(name)
from rrmpc.orchestrator.generate import fleet_scenario
text = fleet_scenario(3, "ring").to_toml()
_warm(text)
from rrmpc.orchestrator.role import parse_scenario
from rrmpc.orchestrator.system import system_of
from rrmpc.wire.bus import MemoryBus
from rrmpc.wire.runtime import RoleRuntime
scn = parse_scenario(text)
system = system_of(scn)
system.build_node("controller/veh/2", RoleRuntime("controller/veh/2", "test", MemoryBus()), scn)
print(json.dumps(sorted({m.split(".")[0] for m in sys.modules})))
"""


def test_a_vehicle_role_process_imports_no_plotting_sweep_or_certificate_stack() -> None:
    out = subprocess.run([sys.executable, "-c", ROLE_IMPORTS], capture_output=True, text=True, timeout=120,
                         stdin=subprocess.DEVNULL)
    assert out.returncode == 0, out.stderr
    modules = set(json.loads(out.stdout.splitlines()[-1]))
    assert {"casadi", "numpy", "zenoh", "rrmpc"} <= modules
    assert not modules & set(NOT_IN_A_ROLE), sorted(modules & set(NOT_IN_A_ROLE))


def _assert_same_design(a: Any, b: Any) -> None:
    """Field by field, bit for bit: arrays by their bytes, everything else by its repr (exact for floats, NaN too)."""
    assert type(a) is type(b)
    for f in dataclasses.fields(a):
        x, y = getattr(a, f.name), getattr(b, f.name)
        if isinstance(x, np.ndarray):
            assert x.dtype == y.dtype and x.shape == y.shape and x.tobytes() == y.tobytes(), f.name
        else:
            assert repr(x) == repr(y), f.name


def test_served_designs_equal_the_computed_ones(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    scn = fleet_scenario(12, "ring", coupling_weight=0.1, steps=5, attack=dict(ATTACK))
    directory = tmp_path / "designs"
    # The generated fleet cycles through the four vehicles of Table 3.1: four distinct designs.
    assert build.write_designs(scn.fleet_config, directory) == 4
    assert len(list(directory.glob("vehicle-design-*.pickle"))) == 4
    monkeypatch.setattr(build, "_DESIGNS", {})
    monkeypatch.setenv(build.DESIGN_DIR_ENV, str(directory))
    for i in (1, 2, 7, 12):
        served = build.vehicle_design_of(scn, i)
        _assert_same_design(served, build.vehicle_design(scn.fleet_config, i))
    # A directory another user could write is never read: the design is computed instead.
    monkeypatch.setattr(build, "_DESIGNS", {})
    directory.chmod(0o777)
    for path in directory.iterdir():
        path.write_bytes(b"not a pickle")
    _assert_same_design(build.vehicle_design_of(scn, 3), build.vehicle_design(scn.fleet_config, 3))


def test_generate_accepts_the_limit_and_refuses_beyond_it_in_one_line(tmp_path: Path) -> None:
    ok = rrmpc("generate", "fleet", "--agents", str(MAX_VEHICLES), "--out", str(tmp_path / "max.toml"))
    assert MAX_VEHICLES >= 128
    assert ok.returncode == 0, ok.stderr
    assert (tmp_path / "max.toml").read_text().count("[[fleet.vehicles]]") == MAX_VEHICLES
    bad = rrmpc("generate", "fleet", "--agents", str(MAX_VEHICLES + 1), "--out", str(tmp_path / "more.toml"))
    assert bad.returncode == 2 and not (tmp_path / "more.toml").exists()
    assert bad.stderr.count("\n") == 1 and "Traceback" not in bad.stderr
    assert f"1..{MAX_VEHICLES}" in bad.stderr


def test_progress_shows_start_up_and_no_eta_before_steps_are_timed() -> None:
    stream = io.StringIO()
    progress = Progress(20, "fleet", stream=stream)
    progress.startup(0, 130)
    progress.startup(1, 130)  # within a second of the last line: not repeated off a TTY
    progress.startup(130, 130)  # every role ready: always shown
    for done in range(1, 21):
        progress.update(done)
    lines = stream.getvalue().splitlines()
    assert lines[0].startswith("fleet: start-up") and lines[0].endswith("roles ready 0/130")
    assert lines[1].endswith("roles ready 130/130") and len([ln for ln in lines if "start-up" in ln]) == 2
    steps = {int(ln.split("step ")[1].split("/")[0]): ln for ln in lines if "step " in ln}
    assert sorted(steps) == [1, *range(2, 21, 2)]  # the first step, then a line per 10 % off a TTY
    assert "eta   --" in steps[1] and "eta   --" in steps[2]  # not yet measured: no ETA at all
    assert all("eta   --" not in ln and "steps/s" in ln for d, ln in steps.items() if d > 2)


def test_a_prebuilt_controller_nlp_is_taken_once_and_solves_as_a_built_one(monkeypatch: pytest.MonkeyPatch) -> None:
    import rrmpc.agents.vehicle_mpc as vehicle_mpc

    scn = fleet_scenario(8, "ring", coupling_weight=0.1, steps=5, attack=dict(ATTACK))
    monkeypatch.setattr(vehicle_mpc, "_PREBUILT", {})
    # Four vehicle types of Table 3.1, one neighbour each on the ring: four distinct NLPs.
    assert build.prebuild_vehicle_controllers(scn) == 4 and len(vehicle_mpc._PREBUILT) == 4
    taken = build.vehicle_controller_from_scenario(scn, 1, build.vehicle_design_of(scn, 1))
    assert len(vehicle_mpc._PREBUILT) == 3  # vehicle 1 took its NLP ...
    own = build.vehicle_controller_from_scenario(scn, 5, build.vehicle_design_of(scn, 5))
    assert own.mpc._hard is not taken.mpc._hard  # ... and vehicle 5, of the same type, built its own
    monkeypatch.setattr(vehicle_mpc, "_PREBUILT", {})
    fresh = build.vehicle_controller_from_scenario(scn, 1, build.vehicle_design_of(scn, 1))
    x, seqs = np.array([0.8, -0.3]), [np.full((fresh.N, 2), 0.1)]
    a, b = taken.mpc.solve(0, x, seqs, [0.1]), fresh.mpc.solve(0, x, seqs, [0.1])
    assert np.asarray(a.inputs).tobytes() == np.asarray(b.inputs).tobytes() and a.status == b.status


def test_a_role_drops_the_nlps_it_did_not_take_and_still_solves(monkeypatch: pytest.MonkeyPatch) -> None:
    import rrmpc.agents.vehicle_mpc as vehicle_mpc

    scn = fleet_scenario(8, "ring", coupling_weight=0.1, steps=5, attack=dict(ATTACK))
    monkeypatch.setattr(vehicle_mpc, "_PREBUILT", {})
    build.prebuild_vehicle_controllers(scn)
    taken = build.vehicle_controller_from_scenario(scn, 2, build.vehicle_design_of(scn, 2))
    assert vehicle_mpc.release_prebuilt() == 3 and vehicle_mpc._PREBUILT == {}
    assert get("fleet").role_process_built(scn) is None and vehicle_mpc._PREBUILT == {}  # the system's hook: the same
    fresh = build.vehicle_controller_from_scenario(scn, 2, build.vehicle_design_of(scn, 2))
    x, seqs = np.array([0.8, -0.3]), [np.full((fresh.N, 2), 0.1)]
    a, b = taken.mpc.solve(0, x, seqs, [0.1]), fresh.mpc.solve(0, x, seqs, [0.1])
    assert np.asarray(a.inputs).tobytes() == np.asarray(b.inputs).tobytes() and a.status == b.status


def test_an_unknown_role_start_is_refused_in_one_line(tmp_path: Path) -> None:
    env = {**os.environ, "RRMPC_ROLE_START": "spawn"}
    res = subprocess.run([*RRMPC, "run", "fleet-thesis", "--steps", "2", "--out", str(tmp_path / "run"), "--quiet"],
                         capture_output=True, text=True, timeout=120, stdin=subprocess.DEVNULL, env=env)
    assert res.returncode == 2 and res.stderr.count("\n") == 1 and "Traceback" not in res.stderr
    assert "RRMPC_ROLE_START must be fork or exec" in res.stderr
