"""Added latency of a router hop, measured on the data packets of realtime runs across networks.

    .venv/bin/python experiments/mesh_latency.py [--steps 100] [--repeats 2] [--out FILE]

Each repeat runs ``rrmpc run fleet-thesis --clock realtime --mesh 3`` (secure: mutual TLS and
the access control on every router), once with the routers fully linked and once in a line
(0 - 1 - 2), one after the other, through the real CLI. Reported, never asserted, per run:
the run's ``metrics.json`` ``mesh.latency_ms`` (`rrmpc.orchestrator.mesh.latency_figures`):

* ``hop``: per router hops h, the time from a data packet's first router to a router h links
  away (p50 / p99 / max / mean ms, and how many);
* ``pair``: the same per (first router, router);
* ``path``: from the sender's router (its ``tx`` put) to the receiver's router (the attacker
  proxy's ``rx`` put of the same bytes), by the router hops on that path (0: all behind one
  router: the proxy's own turn-around);

beside the run's realtime figures (deadline misses, clock overruns, ``realtime_degraded``) and
the 1-minute load average before and after (the machine is shared). The result goes to
``--out`` (default ``experiments/results/mesh-latency.json``).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

#: The realtime figures kept beside the latencies.
REALTIME_KEYS = ("deadline_misses", "deadline_loops", "clock_overruns", "steps", "realtime_degraded",
                 "tick_jitter_ms", "late_packets")


def one_run(topology: str, steps: int, out: Path) -> dict[str, Any]:
    """One realtime fleet-thesis run over a 3-router mesh of ``topology``; its figures."""
    load = os.getloadavg()[0]
    t0 = time.monotonic()
    cmd = [sys.executable, "-m", "rrmpc.orchestrator", "run", "fleet-thesis", "--clock", "realtime", "--steps",
           str(steps), "--mesh", "3", "--mesh-topology", topology, "--out", str(out), "--no-figures", "--quiet"]
    res = subprocess.run(cmd, capture_output=True, text=True, stdin=subprocess.DEVNULL, timeout=steps * 2 + 120)
    metrics = json.loads((out / "metrics.json").read_text()) if (out / "metrics.json").is_file() else {}
    mesh = metrics.get("mesh", {})
    return {"topology": topology, "steps": steps, "exit_code": res.returncode,
            "stderr_last": (res.stderr.strip().splitlines() or [""])[-1], "wall_s": round(time.monotonic() - t0, 2),
            "load_before": round(load, 2), "load_after": round(os.getloadavg()[0], 2),
            "networks": mesh.get("networks"), "links": mesh.get("links"), "latency_ms": mesh.get("latency_ms"),
            "realtime": {k: metrics.get(k) for k in REALTIME_KEYS}}


def main(argv: list[str] | None = None) -> int:
    """Run the repeats, print one line per figure, write the JSON.

    Parameters
    ----------
    argv : list of str or None
        The command line (default ``sys.argv[1:]``).

    Returns
    -------
    int
        0.
    """
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--steps", type=int, default=100)
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--out", type=Path, default=Path("experiments/results/mesh-latency.json"))
    args = ap.parse_args(argv)
    runs: list[dict[str, Any]] = []
    with tempfile.TemporaryDirectory(prefix="mesh-latency-") as tmp:
        for r in range(args.repeats):
            for topology in ("full", "line"):
                run = one_run(topology, args.steps, Path(tmp) / f"{topology}-{r}")
                runs.append(run)
                lat = run["latency_ms"] or {}
                for group in ("hop", "path"):
                    for h, s in (lat.get(group) or {}).items():
                        print(f"{topology:4s} #{r} {group:4s} {h}: p50 {s['p50']:.3f} ms  p99 {s['p99']:.3f} ms  "
                              f"(n {s['n']})  load {run['load_before']} -> {run['load_after']}")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps({"scenario": "fleet-thesis", "clock": "realtime", "routers": 3, "runs": runs},
                                   indent=1) + "\n")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
