"""``rrmpc bench``: the benchmark of solver paths, runtime overhead and process-per-agent scaling.

Reported, never asserted; every ratio is measured within the one invocation. Sections
(``--only`` picks some, in this order):

* ``solvers``: every solver path of `rrmpc.agents.solvers` (IPOPT, IPOPT from compiled C,
  SQP with qrqp or OSQP, the real-time mode) on the same recorded AUV (N = 8) and vehicle
  (N = 10) instances, interleaved in this process: p50/p99/max, the ratio to IPOPT, the
  fallbacks and the largest deviation from IPOPT's inputs (`solver_bench`). The first use
  of the compiled path compiles the AUV NLPs (1-2 min; cached afterwards). Then whole AUV
  closed loops in one process (auv-nominal, auv-long-dos; `proposed`) on the default path,
  IPOPT and the real-time mode: solve p50/p99 after the first 10 steps, as a controller sees
  them, and each path's tracking RMSE against the default's (`auv_closed_loops`).
* ``dompc``: do-mpc (the optional ``bench`` extra) configured for the identical AUV problem,
  timed on the same recorded instances beside the project's IPOPT (`dompc_peer`); skipped,
  with its reason, when do-mpc is not installed.
* ``overhead``: the runtime's cost per lockstep step, for the AUV (auv-nominal) and the
  4-vehicle fleet (fleet-thesis): over processes and Zenoh, each step's wall time minus its
  slowest solve (the controllers solve in parallel), p50/p99; in one process (the in-memory
  bus, nodes one after the other), the steps' wall time minus every solve, per step.
* ``realtime``: auv-nominal on the realtime clock (600 steps, delta = 0.1 s), on the idle
  machine and with two busy-loop processes beside it: deadline misses, clock overruns,
  budget overruns, stale measurements skipped, tick jitter, RMSE against lockstep.
* ``scaling``: generated rings of N vehicles, one process each (`fleet_scaling`): start-up,
  lockstep seconds per step, memory per vehicle process, CPU, then the same fleet on the
  realtime clock (deadline misses, overruns, tick jitter, ds_mean; against lockstep's when both
  ran as many steps), and the
  fitted growth exponent of the lockstep cost in N.

``--json FILE`` writes every figure, with the machine it ran on and the targets' verdicts;
``--figures DIR`` draws time per step against N and the solver paths' percentiles.
"""

from __future__ import annotations

import json
import os
import platform
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from rrmpc.orchestrator.events import STEPS_FILE
from rrmpc.orchestrator.harness import run_in_process
from rrmpc.orchestrator.runner import Orchestrator
from rrmpc.orchestrator.scenarios import load_scenario
from rrmpc.wire.errors import ConfigError

#: The sections of the benchmark, in the order they run.
SECTIONS = ("solvers", "dompc", "overhead", "realtime", "scaling")

#: The figures of a realtime run's metrics.json the ``realtime`` section reports.
REALTIME_FIGURES = ("deadline_misses", "deadline_loops", "clock_overruns", "budget_overruns",
                    "stale_measurements_skipped", "tick_jitter_ms", "realtime_degraded", "pos_rmse_m")


def machine() -> dict[str, Any]:
    """What the figures were measured on."""
    cpu = "unknown"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {"cpus": os.cpu_count(), "cpu": cpu, "python": platform.python_version(), "platform": platform.platform(),
            "load_average": [round(v, 2) for v in os.getloadavg()]}


def _percentiles(values: Any) -> dict[str, float] | None:
    a = np.asarray(values, float)
    a = a[np.isfinite(a)]
    if a.size == 0:
        return None
    return {"p50": float(np.percentile(a, 50)), "p99": float(np.percentile(a, 99)), "max": float(a.max()),
            "mean": float(a.mean())}


def step_overhead_ms(run_dir: Path) -> dict[str, Any]:
    """Wall time per step minus the slowest solve of the step [ms], from a run directory.

    The step walls are the differences of ``steps.jsonl``'s ``wall_s``; the solves are
    ``timing.npz``'s ``solve_ms`` (per step, or per step and vehicle: the largest is taken).
    """
    walls = [json.loads(line)["wall_s"] for line in (run_dir / STEPS_FILE).read_text().splitlines() if line.strip()]
    solve = np.load(run_dir / "timing.npz")["solve_ms"]
    slowest = solve.max(axis=1) if solve.ndim == 2 else solve
    dwall_ms = np.diff(np.asarray(walls, float)) * 1e3
    n = min(dwall_ms.size, slowest.size - 1)
    over = dwall_ms[:n] - slowest[1 : n + 1]  # step k+1's wall ends when step k+1 is recorded
    return {"steps": int(n), "wall_ms": _percentiles(dwall_ms[:n]), "overhead_ms": _percentiles(over)}


def overhead(steps_auv: int = 200, steps_fleet: int = 100) -> dict[str, Any]:
    """The runtime overhead per lockstep step, distributed and in one process, AUV and 4-vehicle fleet."""
    out: dict[str, Any] = {}
    for label, name, steps in (("auv", "auv-nominal", steps_auv), ("fleet", "fleet-thesis", steps_fleet)):
        scn = load_scenario(name).with_overrides(steps=steps, method="proposed")
        timings: dict[str, float] = {}
        t0 = time.perf_counter()
        rec = run_in_process(scn, timings)
        wall_in = time.perf_counter() - t0
        solve = np.asarray(rec.solve_ms(), float)
        # in one process the nodes run one after the other: every solve of a step adds up
        total = solve.sum(axis=1) if solve.ndim == 2 else solve
        in_proc = {"wall_s": wall_in, **timings,
                   "overhead_ms_per_step": (timings["steps_s"] * 1e3 - float(np.nansum(total))) / steps}
        with tempfile.TemporaryDirectory(prefix="rrmpc-bench-") as tmp:
            run_dir = Path(tmp) / "run"
            t0 = time.perf_counter()
            Orchestrator(scn, run_dir, f"bench-{label}", progress=False).run()
            wall = time.perf_counter() - t0
            dist = {"wall_s": wall, **step_overhead_ms(run_dir)}
        out[label] = {"scenario": name, "steps": steps, "distributed": dist, "in_process": in_proc,
                      "distributed_over_in_process_wall": wall / wall_in}
        o = dist["overhead_ms"] or {}
        print(f"overhead {label:5s} ({name}, {steps} steps): distributed wall {wall:6.1f} s, in one process "
              f"{wall_in:6.1f} s; per step beyond the slowest solve: p50 {o.get('p50', float('nan')):.2f} ms, "
              f"p99 {o.get('p99', float('nan')):.2f} ms over processes, "
              f"{in_proc['overhead_ms_per_step']:.2f} ms mean in one process", flush=True)
    return out


def _busy_loop() -> None:  # pragma: no cover - runs in a child process until terminated
    while True:
        pass


def realtime_auv(steps: int = 600, busy: tuple[int, ...] = (0, 2)) -> dict[str, Any]:
    """auv-nominal on the realtime clock (delta = 0.1 s), with 0 and then 2 busy-loop processes beside it.

    Reported per load: deadline misses, clock overruns, budget overruns, stale measurements
    skipped, tick jitter (metrics.json), and the RMSE against the lockstep run's.
    """
    import multiprocessing

    out: dict[str, Any] = {"scenario": "auv-nominal", "steps": steps}
    base = load_scenario("auv-nominal").with_overrides(steps=steps, method="proposed")
    lock = run_in_process(base)
    from rrmpc.orchestrator.auv.metrics import auv_metrics

    out["lockstep_pos_rmse_m"] = auv_metrics(base, lock.arrays(), lock.solve_ms(), 0.0)["pos_rmse_m"]
    for n in busy:
        ctx = multiprocessing.get_context("spawn")
        loops = [ctx.Process(target=_busy_loop, daemon=True) for _ in range(n)]
        for proc in loops:
            proc.start()
        try:
            with tempfile.TemporaryDirectory(prefix="rrmpc-bench-rt-") as tmp:
                run_dir = Path(tmp) / "run"
                Orchestrator(base.with_overrides(clock="realtime"), run_dir, f"bench-rt{n}", progress=False).run()
                metrics = json.loads((run_dir / "metrics.json").read_text())
        finally:
            for proc in loops:
                proc.terminate()
                proc.join()
        row = {key: metrics.get(key) for key in REALTIME_FIGURES}
        out[f"busy_{n}"] = row
        jitter = row.get("tick_jitter_ms") or {}
        print(f"realtime auv-nominal, {steps} steps, {n} busy loops beside it: {row['deadline_misses']} deadlines "
              f"missed of {row['deadline_loops']}, {row['clock_overruns']} clock overruns, {row['budget_overruns']} "
              f"budget overruns, {row['stale_measurements_skipped']} stale measurements skipped, tick jitter "
              f"p50/p99/max {jitter.get('p50')}/{jitter.get('p99')}/{jitter.get('max')} ms, RMSE "
              f"{row['pos_rmse_m']} m (lockstep {out['lockstep_pos_rmse_m']})", flush=True)
    return out


def scaling(agents: list[int], steps: int, realtime_steps: int) -> dict[str, Any]:
    """Lockstep (and, with ``realtime_steps``, realtime) runs of generated rings of each size."""
    from rrmpc.orchestrator.fleet_scaling import growth_exponent, measure, print_table

    rows = []
    with tempfile.TemporaryDirectory(prefix="rrmpc-bench-scaling-") as tmp:
        for n in agents:
            rows.append(measure(n, steps, Path(tmp)))
            if realtime_steps:
                rows.append(measure(n, realtime_steps, Path(tmp), clock="realtime"))
    lock = [r for r in rows if r["clock"] == "lockstep" and r["wall_per_step_s"]]
    exponent = growth_exponent([r["agents"] for r in lock], [r["wall_per_step_s"] for r in lock])
    for r in rows:
        if r["clock"] == "realtime":
            base = next((x for x in lock if x["agents"] == r["agents"] and x["steps"] == r["steps"]), None)
            if base and base.get("ds_mean_m") and r.get("ds_mean_m") is not None:  # only over as many steps
                r["ds_mean_vs_lockstep"] = r["ds_mean_m"] / base["ds_mean_m"]
    print_table(rows, "process-per-agent scaling (generated ring, coupling 0.1)")
    print(f"lockstep cost per step ~ N^{'-' if exponent is None else format(exponent, '.2f')}")
    return {"scenario": "generated ring, coupling 0.1, frequency-duration alpha 2 gamma 0.3, seed 1",
            "rows": rows, "growth_exponent": exponent}


def targets(report: dict[str, Any]) -> list[dict[str, Any]]:
    """The performance targets and what this run measured against each (None: not measured)."""
    def get(*path: str) -> Any:
        node: Any = report
        for p in path:
            if not isinstance(node, dict) or p not in node:
                return None
            node = node[p]
        return node

    from rrmpc.orchestrator.solver_bench import CLOSED_LOOP_SCENARIOS, CLOSED_LOOP_SKIP, default_path_name

    auv, vehicle = default_path_name("auv-nominal"), default_path_name("fleet-thesis")  # each system's default
    skip = CLOSED_LOOP_SKIP
    rows: list[tuple[str, Any, float, str]] = [
        # the recorded instances: all of them, and those of the steps the targets count (from step 10)
        ("AUV default path p50 [ms]", get("solvers", "auv", auv, "p50_ms"), 1.5, "<="),
        ("AUV default path p99 [ms]", get("solvers", "auv", auv, "p99_ms"), 3.0, "<="),
        (f"AUV default path p50 from step {skip} [ms]", get("solvers", "auv", auv, "p50_after_skip_ms"), 1.5, "<="),
        (f"AUV default path p99 from step {skip} [ms]", get("solvers", "auv", auv, "p99_after_skip_ms"), 3.0, "<="),
        ("AUV real-time mode p99 [ms]", get("solvers", "auv", "sqp-compiled-rti", "p99_ms"), 1.0, "<="),
        # the same targets on whole closed loops in one process (`auv_closed_loops`)
        *[row for name in CLOSED_LOOP_SCENARIOS for row in (
            (f"AUV default path p50, {name} closed loop [ms]", get("auv_closed_loops", name, "default", "p50_ms"),
             1.5, "<="),
            (f"AUV default path p99, {name} closed loop [ms]", get("auv_closed_loops", name, "default", "p99_ms"),
             3.0, "<="),
            (f"AUV real-time mode p99, {name} closed loop [ms]",
             get("auv_closed_loops", name, "sqp-compiled-rti", "p99_ms"), 1.0, "<="),
            (f"AUV real-time mode RMSE / default, {name}",
             get("auv_closed_loops", name, "sqp-compiled-rti", "rmse_ratio_to_default"), 1.1, "<="))],
        ("vehicle default path p50 [ms]", get("solvers", "vehicle", vehicle, "p50_ms"), 0.3, "<="),
        ("vehicle default path p99 [ms]", get("solvers", "vehicle", vehicle, "p99_ms"), 0.6, "<="),
        (f"vehicle default path p50 from step {skip} [ms]", get("solvers", "vehicle", vehicle, "p50_after_skip_ms"),
         0.3, "<="),
        (f"vehicle default path p99 from step {skip} [ms]", get("solvers", "vehicle", vehicle, "p99_after_skip_ms"),
         0.6, "<="),
        ("do-mpc / default AUV path at p50", get("dompc", "ratio_p50_default"), 5.0, ">="),
        ("AUV realtime, idle: deadline misses", get("realtime", "busy_0", "deadline_misses"), 0.0, "<="),
        ("AUV realtime, idle: clock overruns", get("realtime", "busy_0", "clock_overruns"), 0.0, "<="),
        ("AUV realtime, idle: tick jitter p99 [ms]", get("realtime", "busy_0", "tick_jitter_ms", "p99"), 2.0, "<="),
    ]
    for r in get("scaling", "rows") or []:
        if r["clock"] == "realtime":
            rows.append((f"N={r['agents']} realtime deadline misses", r.get("deadline_misses"), 0.0, "<="))
            rows.append((f"N={r['agents']} realtime clock overruns", r.get("clock_overruns"), 0.0, "<="))
        elif r["agents"] >= 128:
            rows.append((f"N={r['agents']} start-up [s]", r.get("startup_s"), 20.0, "<="))
            rows.append((f"N={r['agents']} RSS per vehicle process [MB]", r.get("vehicle_rss_mb_mean"), 60.0, "<="))
    rows.append(("lockstep growth exponent in N", get("scaling", "growth_exponent"), 1.0, "<="))
    out = []
    for name, value, bound, op in rows:
        met = None if value is None else (value <= bound if op == "<=" else value >= bound)
        out.append({"target": f"{name} {op} {bound:g}", "measured": value, "met": met})
    return out


def figures(report: dict[str, Any], out_dir: Path) -> list[Path]:
    """Time per step against N, and the solver paths' p50/p99; the PNG files written."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out_dir.mkdir(parents=True, exist_ok=True)
    written = []
    rows = [r for r in (report.get("scaling") or {}).get("rows", []) if r["clock"] == "lockstep" and r["wall_per_step_s"]]
    if rows:
        fig, ax = plt.subplots(figsize=(6, 4))
        n = [r["agents"] for r in rows]
        ax.loglog(n, [r["wall_per_step_s"] for r in rows], "o-", label="lockstep wall per step")
        ax.loglog(n, [rows[0]["wall_per_step_s"] * k / n[0] for k in n], "k--", lw=0.8, label="linear in N")
        ax.set_xlabel("vehicles N (one process each)")
        ax.set_ylabel("s per step")
        exp = report["scaling"].get("growth_exponent")
        ax.set_title(f"process-per-agent fleet, lockstep (fit N^{exp:.2f})" if exp else "process-per-agent fleet")
        ax.legend()
        fig.tight_layout()
        written.append(out_dir / "bench-scaling.png")
        fig.savefig(written[-1], dpi=120)
        plt.close(fig)
    solvers = report.get("solvers") or {}
    if solvers:
        fig, axes = plt.subplots(1, len(solvers), figsize=(5 * len(solvers), 4))
        for ax, (problem, paths) in zip(np.atleast_1d(axes), solvers.items(), strict=True):
            names = list(paths)
            x = np.arange(len(names))
            ax.bar(x - 0.2, [paths[k]["p50_ms"] for k in names], 0.4, label="p50")
            ax.bar(x + 0.2, [paths[k]["p99_ms"] for k in names], 0.4, label="p99")
            ax.set_xticks(x, names, rotation=30, ha="right")
            ax.set_ylabel("ms per solve")
            ax.set_title(f"{problem} MPC, recorded instances")
            ax.legend()
        fig.tight_layout()
        written.append(out_dir / "bench-solvers.png")
        fig.savefig(written[-1], dpi=120)
        plt.close(fig)
    return written


def parse_sizes(text: str) -> list[int]:
    """``--agents``: a comma-separated list of fleet sizes, each 1..128."""
    from rrmpc.scenario.fleet import MAX_VEHICLES

    try:
        sizes = [int(a) for a in text.split(",") if a.strip()]
    except ValueError:
        raise ConfigError(f"--agents: not a comma-separated list of integers: {text!r:.60}") from None
    if not sizes or min(sizes) < 1 or max(sizes) > MAX_VEHICLES:
        raise ConfigError(f"--agents: sizes must be in 1..{MAX_VEHICLES}, got {text!r:.60}")
    return sizes


def run_bench(only: tuple[str, ...] = SECTIONS, *, repeats: int = 3, agents: list[int] | None = None,
              scaling_steps: int = 20, realtime_steps: int = 200, json_path: Path | None = None,
              figures_dir: Path | None = None) -> dict[str, Any]:
    """Run the chosen sections; print each as it ends; write the JSON and figures if asked.

    Parameters
    ----------
    only : tuple of str
        The sections (`SECTIONS`) to run.
    repeats : int
        Timed passes over the recorded solver instances.
    agents : list of int, optional
        The fleet sizes of ``scaling`` (default 4 and 16).
    scaling_steps : int
        Lockstep steps per size.
    realtime_steps : int
        Realtime steps per size (0: no realtime runs).
    json_path : Path, optional
        Where to write the report (rewritten after every section: nothing is lost on a crash).
    figures_dir : Path, optional
        Where to draw the figures.

    Returns
    -------
    dict
        The report: ``machine``, one entry per section, ``targets``.
    """
    report: dict[str, Any] = {"machine": machine(), "sections": list(only)}

    def save() -> None:
        report["targets"] = targets(report)
        if json_path is not None:
            json_path.parent.mkdir(parents=True, exist_ok=True)
            tmp = json_path.with_name(json_path.name + ".tmp")
            tmp.write_text(json.dumps(report, indent=2, allow_nan=False, default=float) + "\n")
            tmp.replace(json_path)

    for section in only:
        t0 = time.monotonic()
        print(f"bench: {section} ...", flush=True)
        if section == "solvers":
            from rrmpc.orchestrator.solver_bench import auv_closed_loops, benchmark, ipopt_profile, record_auv_instances

            report["solvers"] = benchmark(repeats=repeats)
            report["auv_ipopt_profile"] = ipopt_profile(record_auv_instances(100))
            report["auv_closed_loops"] = auv_closed_loops()
        elif section == "dompc":
            report["dompc"] = _dompc(repeats)
        elif section == "overhead":
            report["overhead"] = overhead()
        elif section == "realtime":
            report["realtime"] = realtime_auv()
        elif section == "scaling":
            report["scaling"] = scaling(agents or [4, 16], scaling_steps, realtime_steps)
        report.setdefault("seconds", {})[section] = round(time.monotonic() - t0, 1)
        save()
    if figures_dir is not None:
        report["figures"] = [str(p) for p in figures(report, figures_dir)]
        save()
    print("targets:")
    for t in report["targets"]:
        verdict = {True: "met", False: "MISSED", None: "not measured"}[t["met"]]
        value = t["measured"]
        print(f"  {t['target']:48s} {'-' if value is None else format(value, '.3g'):>9s}  {verdict}")
    return report


def _dompc(repeats: int) -> dict[str, Any]:
    from rrmpc.orchestrator import dompc_peer

    reason = dompc_peer.dompc_available()
    if reason is not None:
        print(f"bench: dompc skipped: {reason}")
        return {"skipped": reason}
    from rrmpc.orchestrator.solver_bench import PATHS, default_path_name, record_auv_instances

    result: dict[str, Any] = dompc_peer.benchmark_dompc(record_auv_instances(100), repeats=repeats,
                                                        default_path=PATHS[default_path_name("auv-nominal")])
    return result
