"""Benchmarks (reported, never asserted): `make bench` or `python -m rrmpc.orchestrator.bench`.

* per-step solve time p50/p99 of each AUV formulation, in-process, same scenario and seed;
* wall time of a 600-step distributed lockstep run against the same loop in one process,
  reported as a ratio measured in this one invocation (the Zenoh/process overhead);
* `--solvers`: instead, every solver path (agents.solvers) timed on the same recorded AUV
  (N=8) and vehicle (N=10) instances, interleaved in this one process: p50/p99/max and
  the ratio to IPOPT of this run (orchestrator.solver_bench). The first build of the
  "ipopt-compiled" path compiles the NLPs (minutes for the AUV; cached afterwards).
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from rrmpc.orchestrator.harness import run_in_process
from rrmpc.orchestrator.runner import Orchestrator
from rrmpc.orchestrator.scenarios import load_scenario


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="rrmpc-bench", description=__doc__)
    ap.add_argument("--scenario", default="auv-long-dos")
    ap.add_argument("--steps", type=int, default=600)
    ap.add_argument("--json", type=Path, help="also write the results here")
    ap.add_argument("--solvers", action="store_true", help="benchmark the solver paths instead")
    ap.add_argument("--repeats", type=int, default=3, help="--solvers: timed passes over the instances")
    args = ap.parse_args(argv)
    if args.solvers:
        from rrmpc.orchestrator.solver_bench import benchmark

        report = benchmark(auv_steps=min(args.steps, 100), fleet_steps=min(args.steps, 40), repeats=args.repeats)
        if args.json:
            args.json.write_text(json.dumps(report, indent=2))
        return 0
    base = load_scenario(args.scenario).with_overrides(steps=args.steps)
    results: dict[str, dict[str, float]] = {}
    for method in ("proposed", "proposed-tau", "standard"):
        scn = base.with_overrides(method=method)
        t0 = time.monotonic()
        solve_ms = run_in_process(scn).solve_ms()
        wall = time.monotonic() - t0
        ms = solve_ms[np.isfinite(solve_ms)]
        results[f"in-process/{method}"] = {"wall_s": wall, "solve_ms_p50": float(np.percentile(ms, 50)),
                                           "solve_ms_p99": float(np.percentile(ms, 99))}
    with tempfile.TemporaryDirectory() as tmp:
        scn = base.with_overrides(method="proposed")
        t0 = time.monotonic()
        Orchestrator(scn, Path(tmp) / "run", "bench", progress=False).run()
        wall = time.monotonic() - t0
        solve = json.loads((Path(tmp) / "run" / "metrics.json").read_text())
    results["distributed/proposed"] = {"wall_s": wall, "solve_ms_p50": solve["solve_ms_p50"],
                                       "solve_ms_p99": solve["solve_ms_p99"]}
    ratio = wall / results["in-process/proposed"]["wall_s"]
    print(f"{'run':28s} {'wall [s]':>9s} {'solve p50 [ms]':>15s} {'solve p99 [ms]':>15s}")
    for name, r in results.items():
        print(f"{name:28s} {r['wall_s']:9.2f} {r['solve_ms_p50']:15.2f} {r['solve_ms_p99']:15.2f}")
    print(f"distributed / in-process wall-time ratio (proposed, {args.steps} steps): {ratio:.2f}")
    if args.json:
        args.json.write_text(json.dumps({"results": results, "distributed_over_in_process": ratio}, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
