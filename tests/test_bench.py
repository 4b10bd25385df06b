"""``rrmpc bench``: its inputs, its pure figures and one small run of each cheap section.

The benchmark reports, it never asserts a time: these tests check that it measures what it
says (overhead arithmetic, growth fit, target verdicts, the JSON it writes), not how fast.
"""

from __future__ import annotations

import json
import os
import subprocess
from pathlib import Path

import numpy as np
import pytest
from runs import RRMPC

from rrmpc.orchestrator.bench import step_overhead_ms, targets
from rrmpc.orchestrator.events import STEPS_FILE
from rrmpc.orchestrator.fleet_scaling import growth_exponent, memory_mb, per_vehicle_step


def test_growth_exponent_fits_a_power_law() -> None:
    sizes = [4, 16, 64, 128]
    assert growth_exponent(sizes, [0.01 * n for n in sizes]) == pytest.approx(1.0, abs=1e-12)
    assert growth_exponent(sizes, [0.002 * n**1.5 for n in sizes]) == pytest.approx(1.5, abs=1e-12)
    assert growth_exponent([4], [0.1]) is None
    assert growth_exponent([4, 4], [0.1, 0.2]) is None


def test_memory_splits_resident_pages_into_anonymous_and_file_backed() -> None:
    before = memory_mb(os.getpid())
    assert before is not None
    assert 0 < before.uss <= before.pss <= before.rss and 0 < before.anon < before.rss  # it maps libraries too
    assert before.anon + before.file == pytest.approx(before.rss)
    block = np.ones(40 * 2**20 // 8)  # 40 MB of anonymous pages, every one touched
    after = memory_mb(os.getpid())
    assert after is not None
    assert after.anon - before.anon == pytest.approx(40.0, abs=4.0)
    assert after.rss - before.rss == pytest.approx(40.0, abs=4.0)
    del block
    assert memory_mb(2**22 + 12345) is None  # no such process


def test_status_traffic_per_vehicle_step() -> None:
    metrics = {"steps": 20, "status_traffic": {"payloads": 120, "messages": 500}}
    assert per_vehicle_step(metrics, "payloads", 4) == 1.5 and per_vehicle_step(metrics, "messages", 4) == 6.25
    assert per_vehicle_step({"steps": 0, "status_traffic": {"payloads": 1}}, "payloads", 4) is None
    assert per_vehicle_step({"steps": 5}, "payloads", 4) is None  # a metrics.json without the figures


def test_step_overhead_subtracts_each_steps_slowest_solve(tmp_path: Path) -> None:
    walls = [0.0, 0.100, 0.250, 0.300]  # step walls of 100, 150, 50 ms
    (tmp_path / STEPS_FILE).write_text("".join(json.dumps({"k": k, "wall_s": w}) + "\n" for k, w in enumerate(walls)))
    solve = np.array([[5.0, 9.0], [40.0, 10.0], [20.0, 130.0], [1.0, 30.0]])  # ms, per step and vehicle
    np.savez(tmp_path / "timing.npz", solve_ms=solve)
    out = step_overhead_ms(tmp_path)
    assert out["steps"] == 3
    assert out["overhead_ms"]["max"] == pytest.approx(60.0)  # 100 - 40, 150 - 130, 50 - 30
    assert out["overhead_ms"]["p50"] == pytest.approx(20.0)
    assert out["wall_ms"]["mean"] == pytest.approx(100.0)


def test_targets_say_met_missed_or_not_measured() -> None:
    # the AUV's default path is SQP + PIQP on generated C: the IPOPT rows are not its
    report = {"solvers": {"auv": {"ipopt": {"p50_ms": 9.0, "p99_ms": 9.0}, "ipopt-compiled": {"p50_ms": 1.0, "p99_ms": 1.0},
                                  "sqp-compiled-piqp": {"p50_ms": 1.2, "p99_ms": 4.0, "p99_after_skip_ms": 2.5}},
                          # the fleet's default path is SQP + OSQP: IPOPT's vehicle figures are not its
                          "vehicle": {"ipopt": {"p50_ms": 0.1, "p99_ms": 0.2}, "sqp-osqp": {"p99_ms": 0.9}}},
              "scaling": {"rows": [{"agents": 64, "clock": "realtime", "deadline_misses": 3, "clock_overruns": 0}],
                          "growth_exponent": 0.9}}
    verdicts = {t["target"]: t["met"] for t in targets(report)}
    assert verdicts["AUV default path p50 [ms] <= 1.5"] is True
    assert verdicts["AUV default path p99 [ms] <= 3"] is False
    assert verdicts["AUV default path p99 from step 10 [ms] <= 3"] is True  # the cold start left out
    assert verdicts["AUV default path p50 from step 10 [ms] <= 1.5"] is None
    assert verdicts["vehicle default path p50 [ms] <= 0.3"] is None
    assert verdicts["vehicle default path p99 [ms] <= 0.6"] is False
    assert verdicts["N=64 realtime deadline misses <= 0"] is False
    assert verdicts["N=64 realtime clock overruns <= 0"] is True
    assert verdicts["lockstep growth exponent in N <= 1"] is True


@pytest.mark.parametrize("argv, message", [
    (["--only", "solvers,nope"], "--only: unknown section nope"),
    (["--agents", "4,129"], "--agents: sizes must be in 1..128"),
    (["--agents", "four"], "--agents: not a comma-separated list of integers"),
    (["--steps", "0"], "--steps: must be at least 1"),
])
def test_bad_bench_input_is_one_line_and_exit_2(argv: list[str], message: str) -> None:
    res = subprocess.run([*RRMPC, "bench", *argv], capture_output=True, text=True, timeout=60, stdin=subprocess.DEVNULL)
    assert res.returncode == 2
    assert message in res.stderr.strip().splitlines()[-1]
    assert "Traceback" not in res.stderr


def test_bench_scaling_section_writes_its_figures(tmp_path: Path) -> None:
    out = tmp_path / "bench.json"
    res = subprocess.run([*RRMPC, "bench", "--only", "scaling", "--agents", "2,3", "--steps", "4",
                          "--realtime-steps", "6", "--json", str(out), "--figures", str(tmp_path / "fig")],
                         capture_output=True, text=True, timeout=300, stdin=subprocess.DEVNULL)
    assert res.returncode == 0, res.stderr[-2000:]
    report = json.loads(out.read_text())
    rows = report["scaling"]["rows"]
    assert [(r["agents"], r["clock"]) for r in rows] == [(2, "lockstep"), (2, "realtime"), (3, "lockstep"),
                                                        (3, "realtime")]
    assert all(r["complete"] for r in rows)
    assert all(r["processes"] >= r["agents"] + 2 for r in rows if r["clock"] == "lockstep")  # vehicles, plant, attacker
    # every data packet after step 0 passes the attacker proxy: a rate, whatever the clock
    assert all(r["attacker_decisions_per_s"] > 0 for r in rows), [r["attacker_decisions_per_s"] for r in rows]
    # every status message is in some payload, and a payload holds one or more of them
    assert all(0 < r["status_payloads_per_vehicle_step"] <= r["status_messages_per_vehicle_step"] for r in rows)
    rt = [r for r in rows if r["clock"] == "realtime"]
    assert all(r["deadline_loops"] > 0 and r["deadline_misses"] is not None for r in rt)
    assert report["scaling"]["growth_exponent"] is not None
    assert report["machine"]["cpus"] >= 1
    assert (tmp_path / "fig" / "bench-scaling.png").stat().st_size > 0
    assert any(t["target"].startswith("N=2 realtime deadline misses") for t in report["targets"])


def test_auv_closed_loops_time_each_path_and_compare_its_tracking() -> None:
    from rrmpc.orchestrator.solver_bench import auv_closed_loops

    out = auv_closed_loops(("auv-nominal",), ("default", "ipopt"), steps=20)
    rows = out["auv-nominal"]
    assert set(rows) == {"default", "ipopt"}
    for r in rows.values():
        assert 0 < r["p50_ms"] <= r["p99_ms"] <= r["max_ms"]
    assert set(rows["default"]["solver_paths"]) == {"sqp-compiled"} or set(rows["default"]["solver_paths"]) == {"sqp"}
    assert rows["ipopt"]["solver_paths"] == {"ipopt": 20}
    # the default path's closed loop is IPOPT's to the rule's 1e-4
    assert rows["ipopt"]["rmse_ratio_to_default"] == pytest.approx(1.0, abs=1e-4)
    assert "rmse_ratio_to_default" not in rows["default"]


def test_solver_section_times_every_path_on_the_same_instances_and_the_steps_the_targets_count() -> None:
    from rrmpc.orchestrator.solver_bench import CLOSED_LOOP_SKIP, PATHS, benchmark

    paths = {name: PATHS[name] for name in ("ipopt", "sqp-piqp")}
    report = benchmark(auv_steps=CLOSED_LOOP_SKIP + 4, fleet_steps=CLOSED_LOOP_SKIP + 2, repeats=1, paths=paths)
    for problem in ("auv", "vehicle"):
        assert set(report[problem]) == set(paths)
        for r in report[problem].values():
            assert 0 < r["p50_ms"] <= r["p99_ms"] <= r["max_ms"]
            assert 0 < r["p50_after_skip_ms"] <= r["p99_after_skip_ms"] <= r["max_ms"]
        assert report[problem]["ipopt"]["p50_ratio"] == 1.0 and report[problem]["ipopt"]["max_abs_dev"] == 0.0
        # the SQP path reaches IPOPT's optimum on the same instances (torques [N], accelerations [m/s^2])
        assert report[problem]["sqp-piqp"]["max_abs_dev"] < (0.1 if problem == "auv" else 1e-5)


def test_a_recorded_vehicle_instance_replays_the_same_in_any_order() -> None:
    """Each instance carries the solve's memory (warm start, early-recovery flag): solved in
    reverse order it gives what it gives in the recorded order, bit for bit (IPOPT)."""
    from rrmpc.orchestrator.solver_bench import PATHS, record_vehicle_instances, solve_vehicle_instance, vehicle_mpcs

    instances = record_vehicle_instances(6)
    assert any(inst.memory["_last_hard_infeasible"] for lst in instances.values() for inst in lst)
    mpcs = vehicle_mpcs(PATHS["ipopt"])
    forward = {(i, k): solve_vehicle_instance(mpcs[i], inst) for i, lst in instances.items() for k, inst in enumerate(lst)}
    mpcs = vehicle_mpcs(PATHS["ipopt"])
    for (i, k) in reversed(list(forward)):
        r = solve_vehicle_instance(mpcs[i], instances[i][k])
        np.testing.assert_array_equal(r.inputs, forward[i, k].inputs)
        assert r.iterations == forward[i, k].iterations
