"""``rrmpc solvers build``: the compiled paths' libraries built ahead, and a run without them.

With ``[solver].compile_missing = false`` a controller whose library is not in the cache
solves on CasADi's own functions (the same iterations) and the command compiles what is
missing, once. Here on the fleet (its vehicle NLPs compile in about a second each); the AUV's
default is held to the same rule by test_solver_section.py.
"""

from __future__ import annotations

import copy
from pathlib import Path

import numpy as np
import pytest
from runs import rrmpc

from rrmpc.agents import solvers
from rrmpc.orchestrator.harness import run_in_process
from rrmpc.orchestrator.scenarios import load_scenario
from rrmpc.orchestrator.sink import solver_path_counts
from rrmpc.scenario import dump_toml


def _fleet_on_generated_c(tmp_path: Path) -> Path:
    data = copy.deepcopy(load_scenario("fleet-thesis").data)
    data["solver"] = {"path": "ipopt-compiled", "compile_missing": False}
    data["scenario"]["steps"] = 8
    path = tmp_path / "fleet-c.toml"
    path.write_text(dump_toml(data))
    return path


def test_build_compiles_what_a_run_lacks_once_and_the_run_is_the_same_either_way(tmp_path, monkeypatch) -> None:
    cache = tmp_path / "cache"
    monkeypatch.setenv("RRMPC_CACHE_DIR", str(cache))
    toml = _fleet_on_generated_c(tmp_path)
    scn = load_scenario(str(toml))

    n0 = len(solvers.compilations)
    uncompiled = run_in_process(scn).arrays()
    assert len(solvers.compilations) == n0  # nothing compiled by the run
    counts = solver_path_counts(uncompiled)
    assert set(counts) == {"ipopt"}, counts

    first = rrmpc("solvers", "build", str(toml), "--methods", "proposed")
    assert first.returncode == 0, first.stderr
    libs = {p.name: p.stat().st_mtime_ns for p in cache.glob("vehicle_mpc*.so")}
    assert libs and f"compiling {len(libs)} NLP libraries" in first.stdout
    assert f"{len(libs)} compiled in" in first.stdout and "Traceback" not in first.stderr

    again = rrmpc("solvers", "build", str(toml), "--methods", "proposed")
    assert again.returncode == 0 and "nothing to compile" in again.stdout
    assert {p.name: p.stat().st_mtime_ns for p in cache.glob("vehicle_mpc*.so")} == libs

    compiled = run_in_process(scn).arrays()
    assert set(solver_path_counts(compiled)) == {"ipopt-compiled"}
    for key, value in uncompiled.items():
        if key != "solver_path":  # which path ran is recorded; everything else is bit for bit the same
            assert np.array_equal(compiled[key], value, equal_nan=value.dtype.kind == "f"), key


@pytest.mark.parametrize(("args", "message"), [
    (("solvers", "build", "no-such-scenario"), "unknown scenario 'no-such-scenario'"),
    (("solvers", "build", "auv-nominal", "--methods", "fastest"), "auv-nominal: unknown method fastest of the auv"),
    (("solvers", "build", "--methods", ","), "--methods needs at least one method"),
    (("solvers", "build", "--jobs", "0"), "--jobs: must be at least 1"),
])
def test_bad_input_is_one_line(args: tuple[str, ...], message: str) -> None:
    res = rrmpc(*args)
    assert res.returncode == 2
    assert "Traceback" not in res.stderr
    assert message in res.stderr.strip().splitlines()[-1]  # one line (argparse's usage lines before it)
