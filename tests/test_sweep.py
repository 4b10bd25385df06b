"""`rrmpc sweep`: key paths, grids and samples, one-line errors, the table, the cache, Dask identity.

The closed loops are tiny (a few fleet steps). The Dask tests (embedded LocalCluster with
1 and 2 workers, an existing cluster by address, an interrupted sweep resumed) are marked
slow; the pure spec tests and one sweep in this process (``--workers 0``) are not.
"""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from rrmpc.orchestrator.cli import main
from rrmpc.orchestrator.sweep import is_timing
from rrmpc.orchestrator.sweep_spec import expand, parse_path, spec_from_text
from rrmpc.wire.errors import SweepError

RRMPC = [sys.executable, "-m", "rrmpc.orchestrator"]

#: 2 values of one key x 2 methods x 2 seeds, on 8-step fleet loops.
SPEC_2X2X2 = """
[sweep]
base = "fleet-thesis"
name = "tiny"
methods = ["proposed", "standard"]
seeds = [1, 2]

[set]
"scenario.steps" = 8

[grid]
"fleet.coupling_weight" = [0.01, 0.05]
"""


def _write(tmp_path: Path, text: str, name: str = "spec.toml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def _table(out: Path) -> list[dict[str, str]]:
    """sweep.csv without its wall-clock columns."""
    with open(out / "sweep.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    return [{k: v for k, v in r.items() if not is_timing(k)} for r in rows]


def _digest(out: Path) -> str:
    return json.loads((out / "sweep.json").read_text())["table_digest"]


# --------------------------------------------------------------------------- key paths and points
def test_key_paths_parse_one_based() -> None:
    p = parse_path("fleet.vehicles[2].disturbance.amplitude")
    assert p.parts == ("fleet", "vehicles", 1, "disturbance", "amplitude")
    assert parse_path("fleet.vehicles[*].initial_state").parts == ("fleet", "vehicles", "*", "initial_state")
    for bad in ("", "fleet..x", "fleet.", ".fleet", "fleet[x]", "fleet.vehicles[1", "9fleet", "a b"):
        with pytest.raises(SweepError):
            parse_path(bad)
    with pytest.raises(SweepError, match="1-based"):
        parse_path("attack.rules[0].rate")


def test_grid_points_in_order_with_distinct_keys(tmp_path: Path) -> None:
    spec = spec_from_text(SPEC_2X2X2, "t.toml", tmp_path)
    points = expand(spec)
    assert spec.size() == len(points) == 8
    assert [(p.values["fleet.coupling_weight"], p.method, p.seed) for p in points[:4]] == [
        (0.01, "proposed", 1), (0.01, "proposed", 2), (0.01, "standard", 1), (0.01, "standard", 2)]
    assert [p.index for p in points] == list(range(8))
    assert len({p.key for p in points}) == 8
    assert points[5].data["fleet"]["coupling_weight"] == 0.05 and points[5].data["scenario"]["steps"] == 8
    assert points[5].data["scenario"]["method"] == "proposed" and points[5].data["scenario"]["seed"] == 2
    assert [p.key for p in expand(spec_from_text(SPEC_2X2X2, "again.toml", tmp_path))] == [p.key for p in points]


def test_wildcards_zipped_keys_and_method_tables(tmp_path: Path) -> None:
    spec = spec_from_text("""
[sweep]
base = "fleet-thesis"
seeds = 2
[grid]
"fleet.vehicles[*].disturbance.amplitude" = [0.0, 0.001]
"attack.rules[1].alpha+attack.rules[1].gamma" = [[2.0, 0.3], [3.0, 0.4]]
[methods]
proposed = "proposed"
fused-tight = { "scenario.method" = "fused", "fleet.xi" = 0.9 }
""", "t.toml", tmp_path)
    points = expand(spec)
    assert len(points) == 2 * 2 * 2 * 2 and spec.seeds == (1, 2)
    p = next(p for p in points if p.method == "fused-tight" and p.values["attack.rules[1].alpha"] == 3.0)
    assert [v["disturbance"]["amplitude"] for v in p.data["fleet"]["vehicles"]] == [0.0] * 4
    assert p.data["attack"]["rules"][0]["gamma"] == 0.4 and p.data["fleet"]["xi"] == 0.9
    assert p.data["scenario"]["method"] == "fused"
    assert [k.text for k in spec.keys] == ["fleet.vehicles[*].disturbance.amplitude", "attack.rules[1].alpha",
                                           "attack.rules[1].gamma"]


def test_generated_fleet_base_sweeps_the_generator_options(tmp_path: Path) -> None:
    spec = spec_from_text("""
[sweep]
base = { generate = "fleet", topology = "ring", alpha = 2.0, gamma = 0.3 }
[set]
"scenario.steps" = 7
"fleet.vehicles[*].disturbance.amplitude" = 0.0
[grid]
"generate.agents" = [3, 8]
"generate.seed" = [1, 2]
""", "g.toml", tmp_path)
    points = expand(spec)
    assert [(p.values["generate.agents"], p.values["generate.seed"]) for p in points] == [(3, 1), (3, 2), (8, 1), (8, 2)]
    for p in points:
        vehicles = p.data["fleet"]["vehicles"]
        assert len(vehicles) == p.values["generate.agents"] and p.data["scenario"]["steps"] == 7
        assert [v["neighbors"] for v in vehicles][:2] == [[len(vehicles)], [1]]  # the ring
        assert all(v["disturbance"]["amplitude"] == 0.0 for v in vehicles)
        assert p.data["scenario"]["seed"] == 1  # generate.seed draws the fleet; sweep.seeds the attacks
    assert points[0].data["fleet"]["vehicles"][0]["initial_state"] != points[1].data["fleet"]["vehicles"][0][
        "initial_state"]


def test_random_sample_is_seeded_and_grows_by_its_prefix(tmp_path: Path) -> None:
    def spec(size: int, seed: int) -> list[tuple]:
        s = spec_from_text(f"""
[sweep]
base = "auv-short-dos"
[sample]
size = {size}
seed = {seed}
[sample.keys]
"attack.rules[1].rate" = {{ uniform = [0.0, 0.5] }}
"auv.mpc.horizon_steps" = {{ integers = [4, 10] }}
"auv.buffer_exhausted" = {{ choice = ["hold-last", "zero"] }}
"auv.mpc.epsilon" = {{ log_uniform = [0.001, 0.1] }}
""", "s.toml", tmp_path)
        return [tuple(p.values.values()) for p in expand(s)]

    a = spec(6, 3)
    assert a == spec(6, 3) and a[:4] == spec(4, 3) and a != spec(6, 4)
    assert all(0 <= r[0] <= 0.5 and 4 <= r[1] <= 10 and isinstance(r[1], int) and r[2] in ("hold-last", "zero")
               and 0.001 <= r[3] <= 0.1 for r in a)


# --------------------------------------------------------------------------- bad specs: one line, exit 2
BAD_SPECS = [
    ("invalid-toml", "[sweep\n", "invalid TOML"),
    ("no-base", "[sweep]\nseeds = 2\n", "sweep.base is missing"),
    ("unknown-base", '[sweep]\nbase = "no-such-scenario"\n', "neither a built-in"),
    ("unknown-table", '[sweep]\nbase = "auv-nominal"\n[gird]\n"scenario.steps" = [1]\n', "unknown table 'gird'"),
    ("unknown-sweep-key", '[sweep]\nbase = "auv-nominal"\nmethod = "x"\n', "sweep: unknown key 'method'"),
    ("path-syntax", '[sweep]\nbase = "auv-nominal"\n[grid]\n"auv..mpc" = [1]\n', "not a key path"),
    ("zero-index", '[sweep]\nbase = "auv-short-dos"\n[grid]\n"attack.rules[0].rate" = [0.1]\n', "1-based"),
    ("unknown-last-key", '[sweep]\nbase = "fleet-thesis"\n[grid]\n"fleet.coupling" = [0.1]\n',
     "fleet: unknown key 'coupling'"),
    ("unknown-table-key", '[sweep]\nbase = "fleet-thesis"\n[grid]\n"fleet.mpc.horizon" = [3]\n',
     "fleet has no key 'mpc'"),
    ("unknown-section", '[sweep]\nbase = "auv-nominal"\n[grid]\n"fleet.coupling_weight" = [0.1]\n',
     "fleet"),
    ("index-out-of-range", '[sweep]\nbase = "auv-short-dos"\n[grid]\n"attack.rules[3].rate" = [0.1]\n',
     "no [3]"),
    ("bad-value", '[sweep]\nbase = "fleet-thesis"\n[grid]\n"fleet.coupling_weight" = [0.01, -1.0]\n',
     "value -1.0"),
    ("wrong-type", '[sweep]\nbase = "auv-nominal"\n[set]\n"scenario.steps" = "ten"\n', "scenario.steps"),
    ("unknown-method", '[sweep]\nbase = "auv-nominal"\nmethods = ["proposed", "bogus"]\n', "scenario.method"),
    ("seed-swept", '[sweep]\nbase = "auv-nominal"\n[grid]\n"scenario.seed" = [1, 2]\n', "sweep.seeds"),
    ("grid-and-sample", '[sweep]\nbase = "auv-nominal"\n[grid]\n"scenario.steps" = [1]\n[sample]\nsize = 2\n',
     "not both"),
    ("bad-distribution", '[sweep]\nbase = "auv-nominal"\n[sample]\nsize = 2\nkeys = { "scenario.steps" = '
     '{ normal = [1, 2] } }\n', "expected one of"),
    ("empty-values", '[sweep]\nbase = "auv-nominal"\n[grid]\n"scenario.steps" = []\n', "non-empty array"),
    ("zip-arity", '[sweep]\nbase = "auv-short-dos"\n[grid]\n"attack.rules[1].rate+scenario.steps" = [[0.1]]\n',
     "one per key"),
    ("bad-ratio", '[sweep]\nbase = "auv-nominal"\nmethods = ["proposed", "standard"]\n[figures]\nratio = ["a", "b"]\n',
     "figures.ratio"),
    ("realtime", '[sweep]\nbase = "auv-nominal"\n[set]\n"scenario.clock" = "realtime"\n', "lockstep"),
    ("generator-option", '[sweep]\nbase = { generate = "fleet", size = 3 }\n', "unknown generator option 'size'"),
    ("generator-key", '[sweep]\nbase = { generate = "fleet" }\n[grid]\n"generate.nodes" = [3]\n',
     "'generate.nodes' is not a generator option"),
    ("generator-value", '[sweep]\nbase = { generate = "fleet" }\n[grid]\n"generate.agents" = [3, 0]\n',
     "generate.agents: expected an integer >= 1"),
    ("generate-without-generator", '[sweep]\nbase = "fleet-thesis"\n[grid]\n"generate.agents" = [3]\n',
     "no [generate] table"),
    ("bad-combination", '[sweep]\nbase = "auv-short-dos"\n[grid]\n"attack.rules[1].min_duration" = [1, 3]\n'
     '"attack.rules[1].max_duration" = [2, 4]\n', "min_duration"),
]


@pytest.mark.parametrize("text, needle", [(t, n) for _, t, n in BAD_SPECS], ids=[i for i, _, _ in BAD_SPECS])
def test_bad_spec_is_one_line_exit_2(tmp_path: Path, capsys, text: str, needle: str) -> None:
    spec = _write(tmp_path, text)
    assert main(["sweep", str(spec), "--out", str(tmp_path / "out"), "--workers", "0"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("rrmpc: error: ") and err.count("\n") == 1, err
    assert needle in err, err
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("args, needle", [
    (["--workers", "2", "--scheduler", "tcp://127.0.0.1:8786"], "exclude each other"),
    (["--workers", "-1"], "--workers must be >= 0"),
])
def test_bad_executor_flags(tmp_path: Path, capsys, args: list[str], needle: str) -> None:
    spec = _write(tmp_path, SPEC_2X2X2)
    assert main(["sweep", str(spec), "--out", str(tmp_path / "out"), *args]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and needle in err, err


def test_bad_spec_through_the_real_cli_has_no_traceback(tmp_path: Path) -> None:
    spec = _write(tmp_path, '[sweep]\nbase = "fleet-thesis"\n[grid]\n"fleet.vehicles[9].r" = [1]\n')
    res = subprocess.run([*RRMPC, "sweep", str(spec), "--out", str(tmp_path / "o")], capture_output=True, text=True,
                         timeout=120, stdin=subprocess.DEVNULL)
    assert res.returncode == 2 and res.stderr.count("\n") == 1 and "Traceback" not in res.stderr, res.stderr
    assert "fleet.vehicles has 4 element(s), no [9]" in res.stderr
    missing = subprocess.run([*RRMPC, "sweep", str(tmp_path / "nope.toml")], capture_output=True, text=True,
                             timeout=120, stdin=subprocess.DEVNULL)
    assert missing.returncode == 2 and "sweep spec not found" in missing.stderr


# --------------------------------------------------------------------------- a sweep in this process
def test_sweep_in_process_table_failures_figures_and_cache(tmp_path: Path) -> None:
    """A failing point is a row with `error`; a second run recomputes nothing."""
    spec = _write(tmp_path, """
[sweep]
base = "fleet-thesis"
name = "inproc"
seeds = [1]
[set]
"scenario.steps" = 4
[grid]
"fleet.coupling_weight" = [0.01, 0.05]
[methods]
proposed = "proposed"
standard = "standard"
unstable-gain = { "scenario.method" = "proposed", "fleet.gain_k" = [100.0, 100.0] }
""")
    out = tmp_path / "out"
    assert main(["sweep", str(spec), "--out", str(out), "--workers", "0", "--quiet"]) == 0
    rows = _table(out)
    assert [r["point"] for r in rows] == [str(i) for i in range(6)]
    assert [r["method"] for r in rows[:3]] == ["proposed", "standard", "unstable-gain"]
    assert {"point", "key", "method", "seed", "fleet.coupling_weight", "error", "feasible", "in_terminal_set",
            "ds_mean_m", "infeasible_solves", "final_in_omega_star_all", "final_V_max"} <= set(rows[0])
    bad = [r for r in rows if r["method"] == "unstable-gain"]
    assert all("not Schur stable" in r["error"] and r["ds_mean_m"] == "" and r["feasible"] == "false" for r in bad)
    assert all(r["error"] == "" and float(r["ds_mean_m"]) > 0 for r in rows if r["method"] != "unstable-gain")
    summary = json.loads((out / "sweep.json").read_text())
    assert summary["points"] == 6 and summary["computed"] == 6 and summary["failed"] == 2
    assert {"wall_s", "solve_ms_p50", "solve_ms_p99"} <= set(summary["identity_excludes"])
    for name in ("ds_mean_m_vs_fleet.coupling_weight.png", "outcome_vs_fleet.coupling_weight.png"):
        assert (out / name).stat().st_size > 10_000, name
    cache = sorted((out / "cache").glob("*.json"))
    assert len(cache) == 6  # failing points are cached too: the loop's exception is deterministic
    mtimes = {p.name: p.stat().st_mtime_ns for p in cache}
    assert main(["sweep", str(spec), "--out", str(out), "--workers", "0", "--quiet", "--no-figures"]) == 0
    again = json.loads((out / "sweep.json").read_text())
    assert again["computed"] == 0 and again["cached"] == 6 and again["table_digest"] == summary["table_digest"]
    assert {p.name: p.stat().st_mtime_ns for p in (out / "cache").glob("*.json")} == mtimes
    assert _table(out) == rows


def test_two_keys_two_methods_give_the_ratio_heat_map(tmp_path: Path) -> None:
    spec = _write(tmp_path, """
[sweep]
base = "fleet-thesis"
methods = ["proposed", "standard"]
[set]
"scenario.steps" = 3
[grid]
"fleet.coupling_weight" = [0.01, 0.05]
"attack.rules[1].alpha" = [1.0, 2.0]
[figures]
band = "p10-p90"
""")
    out = tmp_path / "out"
    assert main(["sweep", str(spec), "--out", str(out), "--workers", "0", "--quiet"]) == 0
    names = json.loads((out / "sweep.json").read_text())["figures"]
    assert "ratio_ds_mean_m_proposed_over_standard.png" in names
    assert {"ds_mean_m_vs_fleet.coupling_weight.png", "ds_mean_m_vs_attack.rules1.alpha.png",
            "outcome_vs_attack.rules1.alpha.png"} <= set(names)
    for n in names:
        assert (out / n).stat().st_size > 10_000, n


def test_sample_sweep_and_a_sweep_without_keys_draw_their_figures(tmp_path: Path) -> None:
    sample = _write(tmp_path, """
[sweep]
base = "fleet-thesis"
methods = ["proposed", "standard"]
[set]
"scenario.steps" = 3
[sample]
size = 3
seed = 5
[sample.keys]
"fleet.coupling_weight" = { uniform = [0.0, 0.05] }
""", "sample.toml")
    assert main(["sweep", str(sample), "--out", str(tmp_path / "s"), "--workers", "0", "--quiet"]) == 0
    rows = _table(tmp_path / "s")
    assert len(rows) == 6 and len({r["fleet.coupling_weight"] for r in rows}) == 3
    assert (tmp_path / "s" / "ds_mean_m_vs_fleet.coupling_weight.png").stat().st_size > 10_000
    plain = _write(tmp_path, '[sweep]\nbase = "fleet-thesis"\nmethods = ["proposed", "standard"]\nseeds = 2\n'
                             '[set]\n"scenario.steps" = 3\n', "plain.toml")
    assert main(["sweep", str(plain), "--out", str(tmp_path / "p"), "--workers", "0", "--quiet"]) == 0
    assert json.loads((tmp_path / "p" / "sweep.json").read_text())["figures"] == ["ds_mean_m_by_method.png",
                                                                                  "outcome_by_method.png"]
    assert all((tmp_path / "p" / n).stat().st_size > 5_000 for n in ("ds_mean_m_by_method.png", "outcome_by_method.png"))


# --------------------------------------------------------------------------- Dask
@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> tuple[Path, Path]:
    """The 2x2x2 sweep run in this process: (spec, output)."""
    d = tmp_path_factory.mktemp("sweep-ref")
    spec = _write(d, SPEC_2X2X2)
    assert main(["sweep", str(spec), "--out", str(d / "ref"), "--workers", "0", "--quiet", "--no-figures"]) == 0
    return spec, d / "ref"


@pytest.mark.slow
@pytest.mark.parametrize("workers", ["1", "2"])
def test_identical_table_on_1_and_2_dask_workers(reference: tuple[Path, Path], tmp_path: Path, workers: str) -> None:
    spec, ref = reference
    out = tmp_path / f"w{workers}"
    assert main(["sweep", str(spec), "--out", str(out), "--workers", workers, "--quiet"]) == 0
    assert _table(out) == _table(ref)
    assert _digest(out) == _digest(ref)
    assert json.loads((out / "sweep.json").read_text())["executor"].startswith(f"{workers} Dask worker")
    assert (out / "ds_mean_m_vs_fleet.coupling_weight.png").is_file()


@pytest.mark.slow
def test_identical_table_on_an_existing_cluster(reference: tuple[Path, Path], tmp_path: Path, monkeypatch) -> None:
    from distributed import LocalCluster

    spec, ref = reference
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        monkeypatch.setenv("DASK_SCHEDULER_ADDRESS", cluster.scheduler_address)
        assert main(["sweep", str(spec), "--out", str(tmp_path / "env"), "--quiet", "--no-figures"]) == 0
        assert main(["sweep", str(spec), "--out", str(tmp_path / "flag"), "--quiet", "--no-figures",
                     "--scheduler", cluster.scheduler_address]) == 0
    for out in (tmp_path / "env", tmp_path / "flag"):
        assert _table(out) == _table(ref)
        assert json.loads((out / "sweep.json").read_text())["executor"].startswith("the Dask cluster at tcp://")


@pytest.mark.slow
def test_unreachable_scheduler_is_one_line(tmp_path: Path) -> None:
    spec = _write(tmp_path, SPEC_2X2X2)
    env = {**os.environ, "DASK_DISTRIBUTED__COMM__TIMEOUTS__CONNECT": "2s"}  # Dask's own setting, honoured
    res = subprocess.run([*RRMPC, "sweep", str(spec), "--out", str(tmp_path / "o"), "--scheduler",
                          "tcp://127.0.0.1:9"], capture_output=True, text=True, timeout=120, stdin=subprocess.DEVNULL,
                         env=env)
    assert res.returncode == 2 and res.stderr.count("\n") == 1, res.stderr
    assert "cannot reach the Dask scheduler at tcp://127.0.0.1:9" in res.stderr
    assert not (tmp_path / "o").exists()


@pytest.mark.slow
def test_interrupted_sweep_resumes_without_recomputing(reference: tuple[Path, Path], tmp_path: Path) -> None:
    """Kill the sweep (and its workers) once some points are cached; the re-run computes only the rest."""
    spec, ref = reference
    out = tmp_path / "out"
    proc = subprocess.Popen([*RRMPC, "sweep", str(spec), "--out", str(out), "--workers", "1", "--quiet"],
                            stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            start_new_session=True)
    try:
        deadline = time.monotonic() + 180
        while time.monotonic() < deadline and proc.poll() is None:
            if len(list((out / "cache").glob("*.json"))) >= 2:
                break
            time.sleep(0.02)
        assert proc.poll() is None, proc.stderr.read().decode() if proc.stderr else ""
        os.killpg(proc.pid, signal.SIGKILL)
    finally:
        if proc.poll() is None:
            proc.wait(timeout=30)
    cached = {p.name: p.stat().st_mtime_ns for p in (out / "cache").glob("*.json")}
    assert 2 <= len(cached) < 8, len(cached)
    assert not list((out / "cache").glob("*.tmp-*")), "a killed sweep leaves whole cache files only"
    assert not (out / "sweep.csv").exists()
    assert main(["sweep", str(spec), "--out", str(out), "--workers", "1", "--quiet", "--no-figures"]) == 0
    summary = json.loads((out / "sweep.json").read_text())
    assert summary["cached"] == len(cached) and summary["computed"] == 8 - len(cached)
    after = {p.name: p.stat().st_mtime_ns for p in (out / "cache").glob("*.json")}
    assert len(after) == 8 and all(after[k] == v for k, v in cached.items())  # never rewritten
    assert _table(out) == _table(ref) and _digest(out) == _digest(ref)


# --------------------------------------------------------------------------- rrmpc design --campaign on the engine
@pytest.mark.slow
def test_design_campaign_runs_on_the_sweep_engine(tmp_path: Path) -> None:
    """The same campaign.json in this process and on 2 Dask workers; a re-run reuses every cached run."""
    args = ["design", "fleet-thesis", "--campaign", "3", "--campaign-steps", "10", "--grid", "7", "--no-regions",
            "--seed", "2"]
    assert main([*args, "--out", str(tmp_path / "serial"), "--workers", "0"]) == 0
    assert main([*args, "--out", str(tmp_path / "dask"), "--workers", "2"]) == 0

    def report(d: Path) -> dict:
        c = json.loads((d / "campaign.json").read_text())
        assert c["runs"] == 3 and c["failed_runs"] == 0
        return {k: v for k, v in c.items() if k not in ("wall_s", "execution")}

    assert report(tmp_path / "serial") == report(tmp_path / "dask")
    cache = {p.name: p.stat().st_mtime_ns for p in (tmp_path / "dask" / "campaign-cache").glob("*.json")}
    assert len(cache) == 3
    assert main([*args, "--out", str(tmp_path / "dask"), "--workers", "2"]) == 0
    assert {p.name: p.stat().st_mtime_ns for p in (tmp_path / "dask" / "campaign-cache").glob("*.json")} == cache
    assert report(tmp_path / "dask") == report(tmp_path / "serial")


@pytest.mark.parametrize("name, size", [("auv-burst", 90), ("fleet-size", 48), ("auv-fraction", 250), ("auv-burst-length", 250),
                                        ("fleet-map-thesis", 240), ("fleet-map-generated", 60),
                                        ("fleet-margin-na", 150), ("fleet-margin-coupling", 80)])
def test_example_specs_are_valid(name: str, size: int) -> None:
    from rrmpc.orchestrator.sweep_spec import load_spec

    spec = load_spec(Path(__file__).resolve().parents[1] / "experiments" / "sweeps" / f"{name}.toml")
    assert spec.size() == size and len(expand(spec)) == size
