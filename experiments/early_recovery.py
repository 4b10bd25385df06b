"""The AUV controller's early recovery, measured: soft NLP first after an infeasible step.

For each case (scenario, method, seed), the same closed loop runs twice in this process,
interleaved: with the early recovery (the default: after a step whose hard NLP failed, the
soft NLP is solved first and the hard NLP only when the soft optimum needs no slack) and
without it (the hard NLP always first). Reported: whether every recorded array is
bit-identical, the steps whose hard NLP failed, the IPOPT iterations and the solve times
(p50, p99, total) of both, and their ratio.

    python experiments/early_recovery.py [--out experiments/results/early-recovery.json]
"""

from __future__ import annotations

import argparse
import copy
import dataclasses
import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

import rrmpc.agents.build as build
from rrmpc.orchestrator.harness import run_in_process
from rrmpc.orchestrator.scenarios import load_scenario
from rrmpc.orchestrator.sweep_spec import apply_path, parse_path
from rrmpc.scenario import scenario_from_dict

#: (label, built-in scenario, method, overrides): the standard baseline's failure regime
#: (long DoS; the attacked-fraction family at its highest launch rate) and its neighbours.
CASES: list[tuple[str, str, str, dict[str, Any]]] = [
    ("auv-long-dos/standard", "auv-long-dos", "standard", {}),
    ("auv-long-dos/proposed", "auv-long-dos", "proposed", {}),
    ("auv-long-dos/proposed-tau", "auv-long-dos", "proposed-tau", {}),
    ("auv-nominal/standard", "auv-nominal", "standard", {}),
]
#: The attacked-fraction family's 61 % point (experiments/sweeps/auv-fraction.toml).
FRACTION_61 = {"steps": 200, "attack.rules[1].rate": 0.38, "attack.rules[1].max_duration": 7,
               "attack.rules[1].min_duration": 1}


def _closed_loop(scn: Any, early: bool) -> tuple[dict[str, np.ndarray], float]:
    original = build.auv_mpc_config

    def config(*args: Any, **kwargs: Any) -> Any:
        return dataclasses.replace(original(*args, **kwargs), soft_first_after_infeasible=early)

    build.auv_mpc_config = config  # type: ignore[assignment]
    try:
        t0 = time.perf_counter()
        rec = run_in_process(scn)
        wall = time.perf_counter() - t0
    finally:
        build.auv_mpc_config = original  # type: ignore[assignment]
    return {**rec.arrays(), "solve_ms": rec.solve_ms()}, wall


def _summary(arrays: dict[str, np.ndarray], wall: float) -> dict[str, float]:
    ms = np.asarray(arrays["solve_ms"], float)
    ms = ms[np.isfinite(ms)]
    return {"hard_failed_steps": int(np.sum(arrays["hard_infeasible"])), "iterations": int(np.sum(arrays["iterations"])),
            "solve_ms_p50": float(np.percentile(ms, 50)), "solve_ms_p99": float(np.percentile(ms, 99)),
            "solve_s_total": float(np.sum(ms) / 1e3), "wall_s": wall}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=Path, help="write the table as JSON here")
    ap.add_argument("--seeds", type=int, default=3, help="seeds of the 61 %% attacked-fraction point")
    args = ap.parse_args(argv)
    cases = list(CASES) + [(f"auv-fraction-61%/standard/seed{s}", "auv-short-dos", "standard",
                            {**FRACTION_61, "seed": s}) for s in range(1, args.seeds + 1)]
    rows = []
    for label, name, method, overrides in cases:
        data = copy.deepcopy(load_scenario(name).data)
        data["scenario"]["method"] = method
        for key, value in overrides.items():
            apply_path(data, parse_path(key if "." in key else f"scenario.{key}"), value)
        scn = scenario_from_dict(data, source=label)
        late, wall_late = _closed_loop(scn, early=False)
        early, wall_early = _closed_loop(scn, early=True)
        timing = {"solve_ms", "iterations"}
        same = all(np.array_equal(late[k], early[k], equal_nan=True) for k in late if k not in timing)
        row = {"case": label, "identical": same, "hard_first": _summary(late, wall_late),
               "soft_first": _summary(early, wall_early)}
        row["solve_time_ratio"] = row["soft_first"]["solve_s_total"] / row["hard_first"]["solve_s_total"]
        rows.append(row)
        print(f"{label:34s} identical={same!s:5s} hard failed {row['hard_first']['hard_failed_steps']:4d} "
              f"iterations {row['hard_first']['iterations']:6d} -> {row['soft_first']['iterations']:6d}  "
              f"solve p50 {row['hard_first']['solve_ms_p50']:6.2f} -> {row['soft_first']['solve_ms_p50']:6.2f} ms  "
              f"total {row['hard_first']['solve_s_total']:6.2f} -> {row['soft_first']['solve_s_total']:6.2f} s "
              f"({row['solve_time_ratio']:.2f}x)", flush=True)
    if args.out:
        args.out.write_text(json.dumps({"cases": rows}, indent=2) + "\n")
    return 0 if all(r["identical"] for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
