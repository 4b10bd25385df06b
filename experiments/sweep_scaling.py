"""Wall time per closed loop of one sweep on 1 and on 2 Dask workers, measured in one invocation.

    .venv/bin/python experiments/sweep_scaling.py [--steps 10] [--seeds 5] [--workers 1,2] [--out DIR]

The sweep (500 closed loops by default: fleet-thesis, 5 coupling weights x 5 attack
frequencies x 4 methods x 5 seeds, 10 steps each) runs once per entry of ``--workers``
(default ``1,2,2,1``: the ABBA order cancels a drift of the machine's load), each time into
a fresh output directory (no cache hit), with the progress line on stderr. Reported, never
asserted: per run the wall time per loop (cluster start-up included), the CPU seconds the
workers used per loop, their CPU share (CPU / (wall x workers): below 1 when other
processes take the cores) and the concurrency (the sum of the loops' own wall times over
the run's wall time); per worker count the mean wall time per loop and its ratio to the
first count's; whether every table is identical (their digests); and the load average
before and after each run. The result goes to ``DIR/scaling.json``.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

from rrmpc.orchestrator.sweep import Executor, run_sweep
from rrmpc.orchestrator.sweep_spec import load_spec

SPEC = """
[sweep]
base = "fleet-thesis"
name = "scaling"
methods = ["proposed", "robust-only", "standard", "fused"]
seeds = {seeds}

[set]
"scenario.steps" = {steps}

[grid]
"fleet.coupling_weight" = [0.0, 0.01, 0.022, 0.05, 0.1]
"attack.rules[1].alpha" = [0.5, 1.0, 1.5, 2.0, 2.5]
"""


def _load() -> str:
    try:
        one, five, fifteen = os.getloadavg()
    except OSError:
        return "n/a"
    return f"{one:.2f} {five:.2f} {fifteen:.2f}"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=10, help="steps per closed loop (default 10)")
    ap.add_argument("--seeds", type=int, default=5, help="seeds per point (default 5: 500 loops)")
    ap.add_argument("--workers", default="1,2,2,1", help="worker counts, in order (default 1,2,2,1)")
    ap.add_argument("--out", type=Path, default=Path("runs/sweep-scaling"), help="where scaling.json goes")
    args = ap.parse_args()
    counts = [int(w) for w in args.workers.split(",")]
    args.out.mkdir(parents=True, exist_ok=True)
    spec_path = args.out / "spec.toml"
    spec_path.write_text(SPEC.format(seeds=args.seeds, steps=args.steps))
    spec = load_spec(spec_path)
    n = spec.size()
    result: dict = {"loops": n, "steps_per_loop": args.steps, "cpus": os.cpu_count(), "load_before": _load(),
                    "runs": []}
    print(f"{n} closed loops per run, load average {result['load_before']}", file=sys.stderr)
    for w in counts:
        load_before = _load()
        with tempfile.TemporaryDirectory(prefix="rrmpc-scaling-") as tmp:
            c0 = os.times()
            t0 = time.monotonic()
            summary = run_sweep(spec, Path(tmp) / "out", Executor(workers=w), figures=False)
            wall = time.monotonic() - t0
            c1 = os.times()  # the worker processes are this process's children, reaped at cluster close
            with open(Path(tmp) / "out" / "sweep.csv", newline="") as f:
                loop_wall = sum(float(r["wall_s"]) for r in csv.DictReader(f))
        cpu = (c1.children_user - c0.children_user) + (c1.children_system - c0.children_system)
        run = {"workers": w, "wall_s": wall, "wall_per_loop_s": wall / n, "worker_cpu_per_loop_s": cpu / n,
               "worker_cpu_share": cpu / (wall * w), "concurrency": loop_wall / wall, "failed": summary["failed"],
               "digest": summary["table_digest"], "load_before": load_before, "load_after": _load()}
        result["runs"].append(run)
        print(f"{w} worker(s): {wall:.1f} s, {wall / n * 1000:.0f} ms per loop, worker CPU {cpu / n * 1000:.0f} ms "
              f"per loop, CPU share {run['worker_cpu_share']:.2f}, concurrency {run['concurrency']:.2f}, "
              f"load {load_before} -> {run['load_after']}", file=sys.stderr)
    means = {w: statistics.mean(r["wall_per_loop_s"] for r in result["runs"] if r["workers"] == w)
             for w in dict.fromkeys(counts)}
    first = means[counts[0]]
    result["mean_wall_per_loop_s"] = {str(w): m for w, m in means.items()}
    result["ratio_to_first"] = {str(w): m / first for w, m in means.items()}
    result["identical_tables"] = len({r["digest"] for r in result["runs"]}) == 1
    (args.out / "scaling.json").write_text(json.dumps(result, indent=1) + "\n")
    print("mean wall per loop [ms]:", {w: round(m * 1000) for w, m in means.items()}, "ratio:",
          {w: round(m / first, 3) for w, m in means.items()}, "identical tables:", result["identical_tables"])
    return 0


if __name__ == "__main__":
    sys.exit(main())
