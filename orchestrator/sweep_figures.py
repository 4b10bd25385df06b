"""The figures of a sweep (matplotlib, Agg), drawn from its table rows.

* ``<metric>_vs_<axis>.png``: the metric against each swept axis, one line per method: the
  median over seeds and a band (min-max, or the spec's percentiles). On a grid with other
  axes, one panel per combination of their values (up to 9; past that, and for a random
  sample, the band also spans the other axes).
* ``ratio_<metric>_<a>_over_<b>.png``: a heat map of metric(a)/metric(b) over two swept axes
  (a grid of exactly two axes and at least two methods), each cell the median over seeds of
  the ratio of the runs with the same seed (so the same attack draw).
* ``outcome_vs_<axis>.png``: the fraction of runs that stay feasible (no error, metric
  ``infeasible_solves == 0``), that end in the terminal set (metric ``final_in_omega_star``:
  every agent in its Omega_i*; absent for systems without one) and both, per method.
* Without swept axes, ``<metric>_by_method.png`` and ``outcome_by_method.png``.
"""

from __future__ import annotations

import json
import math
import re
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from rrmpc.orchestrator.sweep_spec import Axis, SweepSpec

__all__ = ["draw", "slug"]

#: At most this many panels per figure (combinations of the other axes' values).
MAX_PANELS = 9


def slug(text: str) -> str:
    """A file-name fragment of a key path or label.

    Parameters
    ----------
    text : str
        E.g. ``attack.rules[1].rate``.

    Returns
    -------
    str
        E.g. ``attack.rules1.rate``.
    """
    s = text.replace("[*]", "_all").replace("+", "_and_").replace("[", "").replace("]", "")
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", s).strip("_") or "x"


def _canon(v: Any) -> str:
    return json.dumps(v, sort_keys=True)


def _show(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    return v if isinstance(v, str) else _canon(v)


def _number(v: Any) -> float | None:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        return None
    return float(v) if math.isfinite(v) else None


def _band(vals: Sequence[float], band: tuple[float, float]) -> tuple[float, float, float]:
    a = np.asarray(vals, dtype=float)
    return float(np.median(a)), float(np.percentile(a, band[0])), float(np.percentile(a, band[1]))


def _band_text(band: tuple[float, float]) -> str:
    return "min-max" if band == (0.0, 100.0) else f"p{band[0]:g}-p{band[1]:g}"


def _plt():  # noqa: ANN202
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _method_legend(spec: SweepSpec) -> dict[str, str]:
    out = {}
    for label, comp in spec.methods:
        keys = [f"{p.text}={_show(v)}" for p, v in comp if not (p.text == "scenario.method" and v == label)]
        out[label] = label + (f" ({', '.join(keys)})" if keys else "")
    return out


def draw(spec: SweepSpec, rows: Sequence[dict[str, Any]], out: Path) -> list[str]:
    """Draw every figure of the sweep into `out`.

    Parameters
    ----------
    spec : SweepSpec
        The sweep.
    rows : sequence of dict
        The table rows (`rrmpc.orchestrator.sweep.table_rows`).
    out : Path
        The output directory.

    Returns
    -------
    list of str
        The file names written.
    """
    from rrmpc.orchestrator.system import system_of

    metrics = list(spec.metrics) or [system_of(spec.base).headline]
    present = [m for m in metrics if any(_number(r.get(m)) is not None for r in rows)]
    for m in metrics:
        if m not in present:
            print(f"rrmpc: warning: sweep {spec.name}: no run has a numeric metric '{m}'; no figure of it",
                  file=sys.stderr)
    written: list[str] = []
    if not spec.axes:
        for m in present:
            written.append(_by_method(spec, rows, m, out))
        written.append(_outcome_by_method(spec, rows, out))
        return written
    for axis_i, axis in enumerate(spec.axes):
        for m in present:
            written.append(_versus(spec, rows, m, axis_i, out))
        written.append(_outcome(spec, rows, axis, out))
    if spec.mode == "grid" and len(spec.axes) == 2 and len(spec.methods) >= 2:
        a, b = spec.ratio or spec.method_labels[:2]
        for m in present:
            written.append(_ratio_map(spec, rows, m, a, b, out))
    return written


def _x(axis: Axis, row: dict[str, Any]) -> Any:
    return row.get(axis.paths[0].text) if len(axis.paths) == 1 else [row.get(p.text) for p in axis.paths]


def _positions(spec: SweepSpec, axis: Axis, rows: Sequence[dict[str, Any]]) -> tuple[dict[str, float], list, bool]:
    """x position of every value (numeric axis if every value is a number), tick values."""
    values = [v[0] if len(v) == 1 else list(v) for v in axis.values] if axis.values else []
    seen = {_canon(v): v for v in values}
    for r in rows:
        seen.setdefault(_canon(_x(axis, r)), _x(axis, r))
    if all(_number(v) is not None for v in seen.values()):
        return {k: float(_number(v) or 0.0) for k, v in seen.items()}, [], True
    return {k: float(i) for i, k in enumerate(seen)}, list(seen.values()), False


def _figure_legend(fig: Any, handles: list[Any], labels: list[str]) -> float:
    """A legend below the axes, in as many columns as the figure's width holds whole labels
    (a method's composition can be long); returns the figure fraction it takes at the bottom."""
    if not handles:
        return 0.03
    label_in = 0.075 * max(len(lab) for lab in labels) + 0.6  # at fontsize 9, with the handle
    ncol = max(1, min(4, len(labels), int(fig.get_figwidth() // label_in)))
    fig.legend(handles, labels, loc="lower center", ncol=ncol, frameon=False, fontsize=9)
    rows = -(-len(labels) // ncol)
    return min(0.45, (0.22 * rows + 0.15) / fig.get_figheight())


def _log_if_wide(ax: Any, values: list[float]) -> None:
    """A log y axis when positive values span more than two decades (tracking errors under DoS do)."""
    pos = [v for v in values if v > 0]
    if pos and len(pos) == len(values) and max(pos) / min(pos) > 100:
        ax.set_yscale("log")


def _versus(spec: SweepSpec, rows: Sequence[dict[str, Any]], metric: str, axis_i: int, out: Path) -> str:
    plt = _plt()
    axis = spec.axes[axis_i]
    others = [a for i, a in enumerate(spec.axes) if i != axis_i]
    pos, ticks, numeric = _positions(spec, axis, rows)
    combos: dict[str, str] = {}
    for r in rows:
        c = _canon([_x(a, r) for a in others])
        combos.setdefault(c, ", ".join(f"{a.label}={_show(_x(a, r))}" for a in others))
    panels = list(combos) if spec.mode == "grid" and others and len(combos) <= MAX_PANELS else [None]
    cols = min(3, len(panels))
    nrows = math.ceil(len(panels) / cols)
    fig, axes = plt.subplots(nrows, cols, figsize=(5.2 * cols, 3.8 * nrows), squeeze=False, sharey=True)
    legend = _method_legend(spec)
    plotted: list[float] = []
    for pi, panel in enumerate(panels):
        ax = axes[pi // cols][pi % cols]
        for mi, (label, _) in enumerate(spec.methods):
            groups: dict[str, list[float]] = {}
            for r in rows:
                if r["method"] != label or (panel is not None and _canon([_x(a, r) for a in others]) != panel):
                    continue
                y = _number(r.get(metric))
                if y is not None:
                    groups.setdefault(_canon(_x(axis, r)), []).append(y)
            if not groups:
                continue
            xs = sorted(groups, key=lambda k: pos[k])
            med, lo, hi = zip(*(_band(groups[k], spec.band) for k in xs))
            xv = [pos[k] for k in xs]
            plotted += [*lo, *hi]
            colour = f"C{mi % 10}"
            if spec.mode == "sample":
                ax.errorbar(xv, med, yerr=[np.subtract(med, lo), np.subtract(hi, med)], fmt="o", ms=3, color=colour,
                            alpha=0.8, label=legend[label])
            else:
                ax.plot(xv, med, "-o", ms=4, color=colour, label=legend[label])
                ax.fill_between(xv, lo, hi, color=colour, alpha=0.2, lw=0)
        if panel is not None:
            ax.set_title(combos[panel], fontsize=9)
        ax.set_xlabel(axis.label)
        if not numeric:
            ax.set_xticks(range(len(ticks)), [_show(t) for t in ticks], rotation=30, fontsize=8)
        if pi % cols == 0:
            ax.set_ylabel(metric)
        ax.grid(alpha=0.3)
    for pi in range(len(panels), nrows * cols):
        axes[pi // cols][pi % cols].axis("off")
    _log_if_wide(axes[0][0], plotted)  # the y axis is shared
    handles, labels = axes[0][0].get_legend_handles_labels()
    bottom = _figure_legend(fig, handles, labels)
    spread = "seeds" if panels != [None] or not others else "seeds and the other swept keys"
    shape = "point: median, bar" if spec.mode == "sample" else "line: median, band"
    fig.suptitle(f"{spec.name}: {metric} vs {axis.label}\n{shape}: {_band_text(spec.band)} over {spread} "
                 f"({len(spec.seeds)} seed(s))", fontsize=10)
    fig.tight_layout(rect=(0, bottom, 1, 0.92))
    name = f"{slug(metric)}_vs_{slug(axis.label)}.png"
    fig.savefig(out / name, dpi=110)
    plt.close(fig)
    return name


def _fractions(rows: Sequence[dict[str, Any]]) -> tuple[float, float | None, float | None]:
    n = len(rows)
    feas = sum(r.get("feasible") is True for r in rows) / n
    has_terminal = any(r.get("in_terminal_set") is not None for r in rows if r.get("error") is None)
    if not has_terminal:
        return feas, None, None
    term = sum(r.get("in_terminal_set") is True for r in rows) / n
    both = sum(r.get("feasible") is True and r.get("in_terminal_set") is True for r in rows) / n
    return feas, term, both


_OUTCOME_TITLES = ("stays feasible (no error, infeasible_solves == 0)",
                   "ends in the terminal set (all final_in_omega_star)", "feasible and in the terminal set")


def _outcome(spec: SweepSpec, rows: Sequence[dict[str, Any]], axis: Axis, out: Path) -> str:
    plt = _plt()
    pos, ticks, numeric = _positions(spec, axis, rows)
    terminal = any(r.get("in_terminal_set") is not None for r in rows if r.get("error") is None)
    n_panels = 3 if terminal else 1
    fig, axes = plt.subplots(1, n_panels, figsize=(5.0 * n_panels, 3.8), squeeze=False, sharey=True)
    legend = _method_legend(spec)
    for mi, (label, _) in enumerate(spec.methods):
        groups: dict[str, list[dict[str, Any]]] = {}
        for r in rows:
            if r["method"] == label:
                groups.setdefault(_canon(_x(axis, r)), []).append(r)
        xs = sorted(groups, key=lambda k: pos[k])
        fr = [_fractions(groups[k]) for k in xs]
        for pi in range(n_panels):
            axes[0][pi].plot([pos[k] for k in xs], [f[pi] for f in fr], "-o", ms=4, color=f"C{mi % 10}",
                             label=legend[label])
    for pi in range(n_panels):
        ax = axes[0][pi]
        ax.set_title(_OUTCOME_TITLES[pi], fontsize=9)
        ax.set_xlabel(axis.label)
        ax.set_ylim(-0.05, 1.05)
        ax.grid(alpha=0.3)
        if not numeric:
            ax.set_xticks(range(len(ticks)), [_show(t) for t in ticks], rotation=30, fontsize=8)
    axes[0][0].set_ylabel("fraction of runs")
    handles, labels = axes[0][0].get_legend_handles_labels()
    bottom = _figure_legend(fig, handles, labels)
    note = "" if terminal else "; the system reports no terminal-set membership"
    fig.suptitle(f"{spec.name}: outcome vs {axis.label} (over seeds and the other swept keys{note})", fontsize=10)
    fig.tight_layout(rect=(0, bottom, 1, 0.93))
    name = f"outcome_vs_{slug(axis.label)}.png"
    fig.savefig(out / name, dpi=110)
    plt.close(fig)
    return name


def _ratio_map(spec: SweepSpec, rows: Sequence[dict[str, Any]], metric: str, a: str, b: str, out: Path) -> str:
    plt = _plt()
    ax0, ax1 = spec.axes
    v0 = [_canon(v[0] if len(v) == 1 else list(v)) for v in ax0.values]
    v1 = [_canon(v[0] if len(v) == 1 else list(v)) for v in ax1.values]
    by: dict[tuple[str, str, str, int], float | None] = {}
    for r in rows:
        by[(r["method"], _canon(_x(ax0, r)), _canon(_x(ax1, r)), r["seed"])] = _number(r.get(metric))
    grid = np.full((len(v0), len(v1)), np.nan)
    for i, x0 in enumerate(v0):
        for j, x1 in enumerate(v1):
            ratios = []
            for s in spec.seeds:
                na, nb = by.get((a, x0, x1, s)), by.get((b, x0, x1, s))
                if na is not None and nb is not None and nb != 0:
                    ratios.append(na / nb)
            if ratios:
                grid[i, j] = float(np.median(ratios))
    fig, ax = plt.subplots(figsize=(1.2 * len(v1) + 3.5, 0.7 * len(v0) + 2.5))
    with np.errstate(divide="ignore", invalid="ignore"):
        lg = np.where(grid > 0, np.log2(grid), np.nan)
    lim = float(np.nanmax(np.abs(lg))) if np.isfinite(lg).any() else 1.0
    lim = lim if lim > 0 else 1.0
    im = ax.imshow(lg, cmap="RdBu_r", vmin=-lim, vmax=lim, aspect="auto", origin="lower")
    for i in range(len(v0)):
        for j in range(len(v1)):
            dark = bool(np.isfinite(lg[i, j]) and abs(lg[i, j]) > 0.6 * lim)
            ax.text(j, i, "n/a" if not math.isfinite(grid[i, j]) else f"{grid[i, j]:.3g}", ha="center", va="center",
                    fontsize=8, color="white" if dark else "black")
    ax.set_xticks(range(len(v1)), [_show(json.loads(v)) for v in v1], rotation=30, fontsize=8)
    ax.set_yticks(range(len(v0)), [_show(json.loads(v)) for v in v0], fontsize=8)
    ax.set_xlabel(ax1.label)
    ax.set_ylabel(ax0.label)
    cb = fig.colorbar(im, ax=ax)
    cb.set_label(f"log2 of {metric}({a}) / {metric}({b})")
    ax.set_title(f"{spec.name}: {metric} {a} / {b}\n(median over {len(spec.seeds)} seed(s) of same-seed ratios; "
                 f"< 1: {a} lower)", fontsize=9)
    fig.tight_layout()
    name = f"ratio_{slug(metric)}_{slug(a)}_over_{slug(b)}.png"
    fig.savefig(out / name, dpi=110)
    plt.close(fig)
    return name


def _by_method(spec: SweepSpec, rows: Sequence[dict[str, Any]], metric: str, out: Path) -> str:
    plt = _plt()
    fig, ax = plt.subplots(figsize=(1.3 * len(spec.methods) + 3, 3.8))
    for mi, (label, _) in enumerate(spec.methods):
        ys = [y for r in rows if r["method"] == label and (y := _number(r.get(metric))) is not None]
        if not ys:
            continue
        med, lo, hi = _band(ys, spec.band)
        ax.errorbar([mi], [med], yerr=[[med - lo], [hi - med]], fmt="o", color=f"C{mi % 10}", capsize=4)
        ax.plot([mi] * len(ys), ys, ".", color=f"C{mi % 10}", alpha=0.4)
    ax.set_xticks(range(len(spec.methods)), list(_method_legend(spec).values()), rotation=20, fontsize=8)
    ax.set_ylabel(metric)
    ax.grid(alpha=0.3)
    ax.set_title(f"{spec.name}: {metric} per method (median, {_band_text(spec.band)} over {len(spec.seeds)} seed(s))",
                 fontsize=9)
    fig.tight_layout()
    name = f"{slug(metric)}_by_method.png"
    fig.savefig(out / name, dpi=110)
    plt.close(fig)
    return name


def _outcome_by_method(spec: SweepSpec, rows: Sequence[dict[str, Any]], out: Path) -> str:
    plt = _plt()
    labels = list(spec.method_labels)
    fr = [_fractions([r for r in rows if r["method"] == m]) for m in labels]
    fig, ax = plt.subplots(figsize=(1.6 * len(labels) + 3, 3.8))
    width = 0.27
    for k, title in enumerate(_OUTCOME_TITLES):
        vals = [f[k] for f in fr]
        if all(v is None for v in vals):
            continue
        ax.bar(np.arange(len(labels)) + (k - 1) * width, [v or 0.0 for v in vals], width, label=title)
    ax.set_xticks(range(len(labels)), list(_method_legend(spec).values()), rotation=20, fontsize=8)
    ax.set_ylim(0, 1.05)
    ax.set_ylabel("fraction of runs")
    ax.legend(fontsize=7, loc="lower right")
    ax.set_title(f"{spec.name}: outcome per method ({len(spec.seeds)} seed(s))", fontsize=9)
    fig.tight_layout()
    name = "outcome_by_method.png"
    fig.savefig(out / name, dpi=110)
    plt.close(fig)
    return name
