"""Summary of a real-link jamming experiment (experiments/real_link_jamming.sh).

usage: python experiments/jam_summary.py OUT_DIR [--results FILE]

--results FILE also writes the compact per-run table and the aggregates (`aggregate`) there.

Reads every run directory of OUT_DIR (metrics.json, trajectory.npz, jamming.log), prints a
table and writes OUT_DIR/summary.json and OUT_DIR/summary.md. A run of a scenario with a
``[network]`` jam (``rrmpc run``, no jamming.log) is read from its attacks.json instead: the
applied windows and the first step's tick as the orchestrator recorded them.

Step k's actuation deadline is t0 + (k + deadline_fraction) delta in wall time. The jammer
logs, every 0.5 s, how many steps the orchestrator has recorded; that dates t0 (see
`clock_origin`), so every missed step can be placed against the logged jam bursts:
`during` a burst (deadline in [on, off]), `after` it (deadline in (off, next on)), or
`outside` any burst (before the first one, or after the last cycle). A burst's outage is
the run of consecutive missed steps that has a deadline inside it (outage med/max, in
steps), and its tail how long that run outlasted the burst (tail med, in s).

Per-edge precision and recall (`edge_scores`; `clock_origin` dates t0 from the log's
samples): defined in rrmpc.orchestrator.jam_scores, the same code that writes
``metrics.json``'s ``network`` in a run with a ``[network]`` section. Scored are every edge
the jammer's link carries (the log's ``edges=`` header; logs without it: the
controller->actuator edges ``*/ca``, the jammer's uplink) and every other edge of the attack
plan (nothing intended there).
"""

from __future__ import annotations

import json
import re
import sys
import time
from pathlib import Path

import numpy as np

from rrmpc.orchestrator.jam_scores import clock_origin, edge_scores
from rrmpc.orchestrator.netjam import applied_windows

SOURCE = {0: "fresh", 1: "buffered", 2: "exhausted", 3: "zero"}


def read_jam_log(path: Path) -> dict:
    first, windows, on, header, tbf, samples = None, [], None, {}, [], []
    for line in path.read_text().splitlines():
        if line.startswith("# mode="):
            header = dict(kv.split("=", 1) for kv in line[2:].split())
            continue
        if not line.strip() or line.startswith("#"):
            continue
        t, event, *rest = line.split()
        t = float(t)
        if rest and rest[0].isdigit() and int(rest[0]) >= 1:
            samples.append((t, int(rest[0])))
        if event == "first_step":
            first = t
        elif event == "on":
            on = t
        elif event == "off" and on is not None:
            windows.append((on, t))
            on = None
            counters = dict(kv.split("=", 1) for kv in rest[1:] if "=" in kv)
            tbf.append({k: int(v) for k, v in counters.items() if v.isdigit()})
    return {"first_step": first, "windows": windows, "header": header, "tbf": tbf, "samples": samples}


def network_jam(net: dict) -> dict:
    """What `read_jam_log` gives, from attacks.json's ``network`` (a run with a [network] jam): the
    first link's applied windows and edges, and the first step's tick as the orchestrator knew it."""
    link = net["links"][0]
    return {"first_step": net.get("t0_epoch_s"), "t0_known": net.get("t0_epoch_s") is not None,
            "windows": applied_windows(net.get("events", []), link["role"]), "tbf": [], "samples": [],
            "header": {"transport": net.get("transport", "tcp"), "jam_mode": link["schedule"]["mode"],
                       "edges": ",".join(link["edges"])}}


_LATE = re.compile(r"^(\S+ \S+),(\d+) \S+ WARNING dropped packet on auv/ca: (?:late packet: )?step (\d+) "
                   r"(?:is in the past|missed its deadline)")


def late_arrivals(log: Path, t0: float, delta: float, frac: float) -> dict[int, float]:
    """Step -> how late (s) its torque packet reached the plant, from the plant's drop lines
    (logging's local-time stamps, ms resolution; t0 is estimated, so +-20 ms)."""
    out: dict[int, float] = {}
    if not log.exists():
        return out
    for line in log.read_text(errors="replace").splitlines():
        m = _LATE.match(line)
        if m:
            t = time.mktime(time.strptime(m.group(1), "%Y-%m-%d %H:%M:%S")) + int(m.group(2)) / 1000
            k = int(m.group(3))
            out[k] = t - (t0 + (k + frac) * delta)
    return out


def summarise(run: Path) -> dict | None:
    if not (run / "metrics.json").exists():
        return None
    m = json.loads((run / "metrics.json").read_text())
    tr = np.load(run / "trajectory.npz")
    fresh = tr["ca_received"].astype(bool)
    source = tr["source"]
    n = len(fresh)
    attacks = json.loads((run / "attacks.json").read_text()) if (run / "attacks.json").exists() else {}
    if (run / "jamming.log").exists():
        jam = read_jam_log(run / "jamming.log")
    elif attacks.get("network"):  # a run with a [network] jam: the orchestrator's own record
        jam = network_jam(attacks["network"])
    else:
        jam = {"first_step": None, "windows": [], "header": {}}
    delta = float(jam["header"].get("delta_s", 0.1))
    frac = 0.9  # [realtime] deadline_fraction of auv-nominal
    applied = attacks.get("applied", [])
    method = m.get("method")
    row = {
        "run": run.name,
        "method": method.get("preset") if isinstance(method, dict) else method,
        "transport": jam["header"].get("transport", "tcp"),
        "jam_mode": jam["header"].get("jam_mode", "tbf"),
        "complete": m.get("complete"),
        "error": m.get("error"),
        "steps": n,
        "jam_bursts": len(jam["windows"]),
        "jammed_s": round(sum(b - a for a, b in jam["windows"]), 2),
        "late_packets": m.get("late_packets"),
        "missed_steps": int((~fresh).sum()),
        "buffered_steps": int((source == 1).sum()),
        "exhausted_steps": int((source == 2).sum()),
        "zero_steps": int((source == 3).sum()),
        "buffer_exhausted_steps": m.get("buffer_exhausted_steps"),
        "pos_rmse_m": m.get("pos_rmse_m"),
        "pos_max_err_m": m.get("pos_max_err_m"),
        "clock_overruns": m.get("clock_overruns"),
        "deadline_misses": m.get("deadline_misses"),
        "realtime_degraded": m.get("realtime_degraded"),
        "attacked_steps": m.get("attacked_steps"),
        "proxy_decisions": len(applied),
        "proxy_dropped": sum(1 for a in applied if not a["forwarded"]),
        "tbf_dropped_pkts": sum(c.get("dropped_pkts", 0) for c in jam.get("tbf", [])),
        "tbf_sent_pkts": sum(c.get("sent_pkts", 0) for c in jam.get("tbf", [])),
        "tbf_purged_pkts": sum(c.get("backlog_pkts", 0) for c in jam.get("tbf", [])),
        "controller_reports_missing": int((tr["control_status"] == -1).sum()),
        "infeasible_solves": m.get("infeasible_solves"),
        "solve_ms_p50": m.get("solve_ms_p50"),
        "wall_s": m.get("wall_s"),
    }
    # The first step's tick: the orchestrator's own (a [network] run), else dated from the log's samples.
    t0 = jam["first_step"] if jam.get("t0_known") else clock_origin(jam.get("samples", []), delta, frac)
    if t0 is not None:
        deadline = t0 + (np.arange(n) + frac) * delta
        missed = np.flatnonzero(~fresh)
        during = after = 0
        tails, outages, per_burst = [], [], []
        wins = jam["windows"]
        miss_set = set(int(k) for k in missed)
        for i, (on, off) in enumerate(wins):
            nxt = wins[i + 1][0] if i + 1 < len(wins) else off + 1.5
            d = missed[(deadline[missed] >= on) & (deadline[missed] <= off)]
            a = missed[(deadline[missed] > off) & (deadline[missed] < nxt)]
            during += len(d)
            after += len(a)
            # The outage of this burst: the run of consecutive missed steps that has a deadline
            # inside the burst; its tail is how long it outlasted the burst.
            outage, tail = 0, 0.0
            if len(d):
                first = last = int(d[0])
                while first - 1 in miss_set:
                    first -= 1
                while last + 1 in miss_set:
                    last += 1
                outage, tail = last - first + 1, max(0.0, float(deadline[last] - off))
            outages.append(outage)
            tails.append(tail)
            per_burst.append({"on_step": float((on - t0) / delta), "off_step": float((off - t0) / delta),
                              "missed_during": [int(k) for k in d], "missed_after": [int(k) for k in a],
                              "outage_steps": outage, "tail_s": round(tail, 3)})
        late = late_arrivals(run / "logs" / "plant.log", t0, delta, frac)
        lags = np.array(sorted(late.values()))
        if not wins:  # a control run: nothing to place the misses against
            outages = tails = []
        row.update({
            "late_ms_median": round(1e3 * float(np.median(lags)), 1) if lags.size else None,
            "late_ms_max": round(1e3 * float(lags.max()), 1) if lags.size else None,
            "missed_during_bursts": during,
            "missed_after_bursts": after,
            "missed_outside_bursts": int(len(missed) - during - after),
            "outage_steps_max": max(outages) if outages else None,
            "outage_steps_median": float(np.median(outages)) if outages else None,
            "recovery_tail_max_s": round(max(tails), 3) if tails else None,
            "recovery_tail_median_s": round(float(np.median(tails)), 3) if tails else None,
            "bursts_with_a_miss": int(sum(1 for b in per_burst if b["missed_during"] or b["missed_after"])),
            "missed_step_ids": [int(k) for k in missed],
        })
        row["bursts"] = per_burst
        plan_edges = list(attacks.get("plan", {}).get("edges", {}))
        jammed = jam["header"].get("edges")
        jammed_edges = jammed.split(",") if jammed else [e for e in plan_edges if e.endswith("/ca")]
        row["edges"] = edge_scores(tr, plan_edges, jammed_edges, wins, t0, delta, frac)
        for sc in row["edges"].values():
            if sc["jammed"]:  # the table's columns: the (first) jammed edge
                row.setdefault("precision", sc["precision"])
                row.setdefault("recall", sc["recall"])
                row.setdefault("intended_steps", sc["intended"])
    return row


def fmt(v) -> str:
    if v is None:
        return "n/a"
    if isinstance(v, float):
        return f"{v:.4f}" if abs(v) < 10 else f"{v:.1f}"
    return str(v)


COLUMNS = [
    ("run", "run"), ("method", "method"), ("transport", "transport"), ("jam_mode", "jam"),
    ("jam_bursts", "bursts"), ("jammed_s", "jammed s"),
    ("late_packets", "late pkts"), ("missed_steps", "no fresh pkt"), ("buffered_steps", "buffered"),
    ("exhausted_steps", "exhausted"), ("zero_steps", "zero torque"), ("missed_outside_bursts", "miss outside"),
    ("outage_steps_median", "outage med"), ("outage_steps_max", "outage max"), ("recovery_tail_median_s", "tail med s"),
    ("intended_steps", "intended"), ("precision", "precision"), ("recall", "recall"),
    ("late_ms_max", "late max ms"), ("tbf_dropped_pkts", "qdisc drops"),
    ("proxy_dropped", "proxy drops"), ("pos_rmse_m", "pos RMSE m"), ("pos_max_err_m", "pos max m"),
    ("clock_overruns", "overruns"), ("realtime_degraded", "degraded"), ("complete", "complete"),
]


RESULT_KEYS = ("run", "method", "transport", "jam_mode", "complete", "jam_bursts", "intended_steps", "missed_steps",
               "precision", "recall", "pos_rmse_m", "pos_max_err_m", "late_packets", "late_ms_median", "late_ms_max",
               "tbf_dropped_pkts")


def aggregate(rows: list[dict], good_rmse_m: float = 0.1) -> dict:
    """Over the jammed runs: precision/recall medians and ranges per method, how many runs
    of each method stay under ``good_rmse_m``, and the median standard/proposed RMSE ratio
    over the runs paired by repetition (the same jam phase, ``jam-<method>-NN``)."""
    jammed = [r for r in rows if r["run"].startswith("jam-") and r.get("complete")]
    out: dict = {"good_rmse_m": good_rmse_m, "methods": {}}
    for method in sorted({r["method"] for r in jammed}):
        rs = [r for r in jammed if r["method"] == method]
        rmse = [r["pos_rmse_m"] for r in rs if r.get("pos_rmse_m") is not None]
        entry = {"runs": len(rs), "rmse_below_good": sum(1 for v in rmse if v < good_rmse_m),
                 "rmse_median_m": round(float(np.median(rmse)), 4) if rmse else None,
                 "rmse_min_m": round(min(rmse), 4) if rmse else None, "rmse_max_m": round(max(rmse), 4) if rmse else None}
        for key in ("precision", "recall"):
            vals = [r[key] for r in rs if r.get(key) is not None]
            entry[f"{key}_median"] = round(float(np.median(vals)), 4) if vals else None
            entry[f"{key}_min"] = min(vals) if vals else None
        out["methods"][method] = entry
    by = {(r["method"], r["run"].rsplit("-", 1)[-1]): r for r in jammed}
    ratios = [by[("standard", rep)]["pos_rmse_m"] / r["pos_rmse_m"] for (m, rep), r in by.items()
              if m == "proposed" and ("standard", rep) in by and r.get("pos_rmse_m")]
    out["paired_runs"] = len(ratios)
    out["rmse_ratio_standard_over_proposed_median"] = round(float(np.median(ratios)), 2) if ratios else None
    return out


def main(argv: list[str]) -> int:
    results = None
    if "--results" in argv:
        i = argv.index("--results")
        if i + 1 >= len(argv):
            print("jam_summary: error: --results needs a file name", file=sys.stderr)
            return 2
        results = Path(argv[i + 1])
        argv = argv[:i] + argv[i + 2:]
    out = Path(argv[1]) if len(argv) > 1 else Path("runs/jam-demo")
    rows = [r for r in (summarise(d) for d in sorted(out.iterdir()) if d.is_dir()) if r is not None]
    order = {"nojam": 0, "jam": 1}
    rows.sort(key=lambda r: (order.get(r["run"].split("-")[0], 2), r["run"]))
    (out / "summary.json").write_text(json.dumps(rows, indent=1) + "\n")
    head = "| " + " | ".join(h for _, h in COLUMNS) + " |"
    sep = "|" + "|".join("---" for _ in COLUMNS) + "|"
    lines = [head, sep] + ["| " + " | ".join(fmt(r.get(k)) for k, _ in COLUMNS) + " |" for r in rows]
    (out / "summary.md").write_text("\n".join(lines) + "\n")
    widths = [max(len(h), *(len(fmt(r.get(k))) for r in rows)) for k, h in COLUMNS]
    print()
    print("  ".join(h.rjust(w) for (_, h), w in zip(COLUMNS, widths)))
    for r in rows:
        print("  ".join(fmt(r.get(k)).rjust(w) for (k, _), w in zip(COLUMNS, widths)))
    print(f"\n(no fresh pkt = steps whose torque packet missed its deadline; buffered/exhausted/zero = what the "
          f"actuator applied instead)\nsummary: {out / 'summary.md'}, {out / 'summary.json'}")
    agg = aggregate(rows)
    for method, e in agg["methods"].items():
        print(f"{method}: {e['runs']} jammed runs, RMSE < {agg['good_rmse_m']} m in {e['rmse_below_good']}, RMSE median "
              f"{fmt(e['rmse_median_m'])} m ({fmt(e['rmse_min_m'])}-{fmt(e['rmse_max_m'])}), precision median "
              f"{fmt(e['precision_median'])} (min {fmt(e['precision_min'])}), recall median {fmt(e['recall_median'])} "
              f"(min {fmt(e['recall_min'])})")
    if agg["paired_runs"]:
        print(f"median standard/proposed RMSE ratio over {agg['paired_runs']} paired runs: "
              f"{agg['rmse_ratio_standard_over_proposed_median']}")
    if results is not None:
        compact = [{k: r.get(k) for k in RESULT_KEYS} | {"edges": {e: {k: v for k, v in sc.items() if not k.endswith("_steps")}
                                                                   for e, sc in r.get("edges", {}).items()}}
                   for r in rows]
        results.write_text(json.dumps({"source": "experiments/real_link_jamming.sh + experiments/jam_summary.py",
                                       "runs": compact, "aggregate": agg}, indent=1) + "\n")
        print(f"results: {results}")
    bad = [r["run"] for r in rows if not r["complete"]]
    if bad:
        print(f"incomplete runs: {', '.join(bad)}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
