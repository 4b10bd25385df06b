"""Tidy summary tables of the sweeps behind docs/experiments.md.

Reads each sweep's ``sweep.csv`` (``rrmpc sweep SPEC --out DIR``) and writes, per sweep,
``experiments/results/<name>.csv``: one row per (swept keys, method) with the number of
seeds, the median / min / max over seeds of each metric, the fraction of runs feasible and
ending in the terminal set; and, for the fleet maps, ``<name>-pairs.csv``: the same-seed
ratio of one method's ds_mean to another's (median / min / max over seeds), the
lengthened sequences' effect with and without the dual mode.

    python experiments/summarize_sweeps.py runs/exp          # the directory holding the sweeps' --out dirs
"""

from __future__ import annotations

import csv
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent
OUT = ROOT / "results"

METRICS = {
    "auv": ["pos_rmse_m", "pos_max_err_m", "attacked_steps", "buffer_exhausted_steps", "infeasible_solves",
            "torque_violations"],
    "fleet": ["ds_mean_m", "dv_mean_mps", "dual_mode_step", "attacked_edge_steps", "infeasible_solves",
              "state_violations", "final_V_max", "dual_mode_exits"],
}
#: (numerator, denominator) pairs of same-seed ds_mean ratios: the effect of one axis.
PAIRS = [("proposed", "dual-only"), ("lengthening-only", "robust-only"), ("proposed", "standard"),
         ("robust-only", "standard"), ("proposed", "lengthening-only"), ("proposed-na2", "proposed")]
FIXED = {"point", "key", "method", "seed", "error", "feasible", "in_terminal_set", "system", "scenario",
         "run_seed", "steps", "agents", "wall_s", "solve_ms_p50", "solve_ms_p99"}


def _num(s: str) -> float:
    try:
        return float(s)
    except ValueError:
        return float("nan")


def _keys(rows: list[dict[str, str]], metrics: list[str]) -> list[str]:
    """The swept key columns: everything between ``seed`` and ``error``."""
    cols = list(rows[0])
    return cols[cols.index("seed") + 1:cols.index("error")]


def summarize(sweep_dir: Path) -> None:
    rows = list(csv.DictReader((sweep_dir / "sweep.csv").open()))
    if not rows:
        return
    system = rows[0]["system"] or ("fleet" if "ds_mean_m" in rows[0] else "auv")
    metrics = METRICS[system]
    keys = _keys(rows, metrics)
    groups: dict[tuple[str, ...], list[dict[str, str]]] = defaultdict(list)
    for r in rows:
        groups[(*(r[k] for k in keys), r["method"])].append(r)
    name = sweep_dir.name
    OUT.mkdir(exist_ok=True)
    header = [*keys, "method", "seeds", "errors", "frac_feasible", "frac_in_terminal_set"]
    for m in metrics:
        header += [f"{m}_median", f"{m}_min", f"{m}_max"]
    if system == "auv":
        header += ["attacked_fraction_median"]
    with (OUT / f"{name}.csv").open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(header)
        for g, rs in groups.items():
            line: list[object] = [*g, len(rs), sum(bool(r["error"]) for r in rs),
                                  round(np.mean([r["feasible"] == "true" for r in rs]), 3),
                                  round(np.mean([r["in_terminal_set"] == "true" for r in rs]), 3)
                                  if system == "fleet" else ""]
            for m in metrics:
                v = np.array([_num(r.get(m, "")) for r in rs])
                v = v[np.isfinite(v)]
                line += ([f"{np.median(v):.6g}", f"{v.min():.6g}", f"{v.max():.6g}"] if v.size else ["", "", ""])
            if system == "auv":
                frac = [_num(r["attacked_steps"]) / _num(r["steps"]) for r in rs]
                line.append(f"{np.median(frac):.3f}")
            w.writerow(line)
    if system != "fleet":
        return
    by_seed: dict[tuple[str, ...], dict[str, float]] = defaultdict(dict)
    for r in rows:
        by_seed[(*(r[k] for k in keys), r["seed"])][r["method"]] = _num(r["ds_mean_m"])
    with (OUT / f"{name}-pairs.csv").open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow([*keys, "numerator", "denominator", "seeds", "ratio_median", "ratio_min", "ratio_max"])
        points = sorted({k[:-1] for k in by_seed}, key=lambda p: [_num(x) if np.isfinite(_num(x)) else 0 for x in p])
        for p in points:
            for a, b in PAIRS:
                ratios = [d[a] / d[b] for k, d in by_seed.items() if k[:-1] == p and a in d and b in d and d[b] > 0]
                if ratios:
                    w.writerow([*p, a, b, len(ratios), f"{np.median(ratios):.5f}", f"{min(ratios):.5f}",
                                f"{max(ratios):.5f}"])


def plot_auv(sweep_dir: Path, out: Path) -> None:
    """pos RMSE (log scale) per method against the measured attacked fraction and the burst
    length, median over seeds with a min-max band: the sweep's own figure plots against the
    raw rule keys, in linear scale."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = [r for r in csv.DictReader((sweep_dir / "sweep.csv").open()) if not r["error"]]
    burst = "attack.rules[1].min_duration"  # a swept key only in the burst-length sweep
    by_burst = burst in rows[0]
    fig, ax = plt.subplots(figsize=(7.5, 4.2))
    for method in dict.fromkeys(r["method"] for r in rows):
        pts: dict[str, list[tuple[float, float]]] = defaultdict(list)
        for r in rows:
            if r["method"] == method:
                x = float(r["attacked_steps"]) / float(r["steps"])
                pts[r[burst] if by_burst else r["attack.rules[1].rate"]].append((x, float(r["pos_rmse_m"])))
        xs, med, lo, hi = [], [], [], []
        for key, v in pts.items():
            a = np.array(v)
            xs.append(float(key) if by_burst else float(np.median(a[:, 0])) * 100)
            med.append(np.median(a[:, 1]))
            lo.append(a[:, 1].min())
            hi.append(a[:, 1].max())
        order = np.argsort(xs)
        xs_a, med_a, lo_a, hi_a = (np.asarray(z)[order] for z in (xs, med, lo, hi))
        ax.plot(xs_a, med_a, "o-", label=method)
        ax.fill_between(xs_a, lo_a, hi_a, alpha=0.2)
    ax.set_yscale("log")
    ax.set_ylabel("position RMSE [m]")
    if by_burst:
        ax.axvline(8, color="k", ls=":", lw=1)
        ax.text(8.1, ax.get_ylim()[1] * 0.5, "N = 8", fontsize=8)
        ax.set_xlabel("burst length [steps] (about 30 % of the steps attacked)")
    else:
        ax.set_xlabel("attacked steps [%] (median over seeds; bursts of 1-7 steps)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, title="proposed = force formulation; proposed-tau = the thesis's tau", title_fontsize=8)
    ax.set_title(f"{sweep_dir.name}: median and min-max over seeds")
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)


def main(argv: list[str]) -> int:
    base = Path(argv[1]) if len(argv) > 1 else Path("runs/exp")
    for d in sorted(base.iterdir()):
        if (d / "sweep.csv").is_file():
            summarize(d)
            print(f"summarized {d.name}")
            if d.name.startswith("auv-"):
                plot_auv(d, ROOT.parent / "docs" / "experiments" / f"{d.name}_rmse.png")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv))
