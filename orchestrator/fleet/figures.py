"""Figures of chapter 3 as PNG: the equivalents of Figures 3.4-3.7.

* attacks.png     launching times of DoS per edge (Figure 3.4)
* states.png      s_i(k), v_i(k) of every vehicle, and the phase plane with each
                  Omega_i* (Theorem 2) and terminal region Omega(eps_i) (Figure 3.5)
* torques.png     applied torques T_i against their limits (Figure 3.6)
* deviation.png   d_s,i and d_v,i of section 3.5.2 over time; with several methods,
                  every method on the same axes (Figure 3.7)
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402

from rrmpc.orchestrator.figures import load_trajectory, method_labels, save_figure  # noqa: E402
from rrmpc.scenario import Scenario  # noqa: E402

METHOD_STYLE = {"proposed": "-", "fused": "-.", "robust-only": "--", "standard": ":",
                "lengthening-only": (0, (8, 2, 2, 2)), "dual-only": (0, (4, 1, 1, 1, 1, 1))}


def _method_handles(labels: dict[str, str]) -> list[Line2D]:
    """One legend entry per method: its line style and its composition."""
    return [Line2D([], [], color="k", ls=METHOD_STYLE.get(m, "-"), lw=1.2, label=lab) for m, lab in labels.items()]


#: Up to this many vehicles, each gets a legend entry; past it a colour bar names them.
LEGEND_VEHICLES = 10


def _vehicle_colours(m: int) -> list[Any]:
    """One distinct colour per vehicle: the default cycle up to 10, tab20 up to 20, then a
    perceptually ordered map (neighbouring indices get neighbouring hues)."""
    if m <= 10:
        cycle = plt.rcParams["axes.prop_cycle"].by_key()["color"]
        return [cycle[i % len(cycle)] for i in range(m)]
    cmap = plt.get_cmap("tab20" if m <= 20 else "turbo")
    return [cmap(i / max(m - 1, 1)) if m > 20 else cmap(i) for i in range(m)]


def _vehicle_key(fig: Any, ax: Any, colours: list[Any], loc: str = "upper right", bar_axes: Any = None) -> None:
    """Say which colour is which vehicle: a legend on `ax` up to `LEGEND_VEHICLES`, else a
    colour bar beside `bar_axes` (default `ax`)."""
    m = len(colours)
    if m <= LEGEND_VEHICLES:
        ax.legend(handles=[Line2D([], [], color=c, lw=1.2, label=f"vehicle {i + 1}") for i, c in enumerate(colours)],
                  fontsize=7, ncol=min(m, 5), loc=loc, title="colour", title_fontsize=7)
        return
    from matplotlib.colors import BoundaryNorm, ListedColormap

    cmap = ListedColormap(colours)
    norm = BoundaryNorm(np.arange(0.5, m + 1.5), m)
    bar = fig.colorbar(plt.cm.ScalarMappable(norm=norm, cmap=cmap), ax=ax if bar_axes is None else bar_axes,
                       pad=0.01, fraction=0.03)
    bar.set_label("vehicle (colour)")
    bar.set_ticks(np.unique(np.linspace(1, m, min(m, 9)).round().astype(int)))


def _grid(m: int) -> tuple[int, int]:
    """Rows and columns of small multiples for m vehicles (at most 8 columns)."""
    cols = min(m, 8, max(1, int(np.ceil(np.sqrt(m)))))
    return int(np.ceil(m / cols)), cols


def _ellipse(P: np.ndarray, level: float, n: int = 200) -> np.ndarray:
    """Boundary of {x : x^T P x <= level}."""
    th = np.linspace(0, 2 * np.pi, n)
    circle = np.vstack([np.cos(th), np.sin(th)])
    L = np.linalg.cholesky(np.linalg.inv(P))
    return (np.sqrt(level) * L @ circle).T


def fleet_run_figures(scn: Scenario, run_dir: Path) -> list[Path]:
    return _draw(scn, {scn.method: load_trajectory(run_dir)}, run_dir)


def fleet_compare_figures(scn: Scenario, runs: dict[str, Path], out_dir: Path) -> list[Path]:
    return _draw(scn, {m: load_trajectory(d) for m, d in runs.items()}, out_dir)


def _draw(scn: Scenario, data: dict[str, dict[str, np.ndarray]], out_dir: Path) -> list[Path]:
    from rrmpc.agents.build import fleet_designs

    designs = fleet_designs(scn.data)
    vehicles = scn.data["fleet"]["vehicles"]
    m = len(vehicles)
    colours = _vehicle_colours(m)
    first = next(iter(data.values()))
    labels = method_labels(scn, list(data))
    t = first["t"]
    files = []

    # Figure 3.4: attack timeline per edge.
    edges = [str(e) for e in first["edges"]]
    attacked = [i for i, _ in enumerate(edges) if first["edge_jammed"][:, i].any()] or list(range(len(edges)))
    fig, ax = plt.subplots(figsize=(10, 0.45 * len(attacked) + 1.5))
    for row, i in enumerate(attacked):
        ks = np.flatnonzero(first["edge_jammed"][:, i])
        ax.scatter(t[ks], np.full(ks.size, row), marker="|", s=120, color="tab:red")
    ax.set_yticks(range(len(attacked)), [edges[i] for i in attacked])
    ax.set_xlabel("t [s]")
    ax.set_xlim(t[0], t[-1])
    ax.set_title(f"DoS launching times per edge — {scn.name} (seed {scn.seed})")
    ax.grid(alpha=0.3, axis="x")
    files.append(save_figure(fig, out_dir / "attacks.png"))

    # Figure 3.5: states, with Omega_i* bounds in the phase plane.
    fig = plt.figure(figsize=(12, 7))
    ax_s, ax_v = fig.add_subplot(2, 2, 1), fig.add_subplot(2, 2, 3)
    ax_p = fig.add_subplot(1, 2, 2)
    for method, d in data.items():
        ls = METHOD_STYLE.get(method, "-")
        for i in range(m):
            c = colours[i]
            ax_s.plot(d["t"], d["x"][:, i, 0], ls=ls, color=c, lw=1.1)
            ax_v.plot(d["t"], d["x"][:, i, 1], ls=ls, color=c, lw=1.1)
            ax_p.plot(d["x"][:, i, 0], d["x"][:, i, 1], ls=ls, color=c, lw=1.0)
            ax_p.plot(*d["x"][0, i], "o", color=c, ms=4)
    for i, des in enumerate(designs):
        c = colours[i]
        e = _ellipse(des.P, des.omega_star_level)
        ax_p.plot(e[:, 0], e[:, 1], color=c, lw=1.6, alpha=0.8)
        if i == 0:
            tr = _ellipse(des.P, des.eps**2)
            ax_p.plot(tr[:, 0], tr[:, 1], "k:", lw=0.8, label="Omega(eps) (terminal)")
    lim = scn.data["fleet"]["position_limit_m"], scn.data["fleet"]["velocity_limit_mps"]
    ax_p.add_patch(plt.Rectangle((-lim[0], -lim[1]), 2 * lim[0], 2 * lim[1], fill=False, ls="--", color="0.5",
                                 label="X (state constraint)"))
    ax_s.set_ylabel("s [m]")
    ax_v.set_ylabel("v [m/s]")
    ax_v.set_xlabel("t [s]")
    _vehicle_key(fig, ax_s, colours, bar_axes=[ax_s, ax_v])
    ax_v.legend(handles=_method_handles(labels), fontsize=7, loc="lower right")
    ax_s.set_title("states of every vehicle (colour: vehicle; line style: method)")
    ax_p.set_xlabel("s [m]")
    ax_p.set_ylabel("v [m/s]")
    ax_p.set_title("phase plane; o: x_i(0); solid ellipses: Omega_i* (Theorem 2)")
    ax_p.legend(fontsize=8, loc="upper right")
    for ax in (ax_s, ax_v, ax_p):
        ax.grid(alpha=0.3)
    files.append(save_figure(fig, out_dir / "states.png"))

    # Inset-scale view of the end: is every vehicle inside its Omega_i*?
    rows, cols = _grid(m)
    size = 3.2 if m <= 8 else 2.2
    fig, axes = plt.subplots(rows, cols, figsize=(size * cols, size * rows + 0.9), squeeze=False)
    n_tail = max(10, len(t) // 5)
    for i, des in enumerate(designs):
        ax = axes.flat[i]
        e = _ellipse(des.P, des.omega_star_level)
        ax.plot(e[:, 0], e[:, 1], "k", lw=1.2)
        for method, d in data.items():
            tail = d["x"][-n_tail:, i]
            ax.plot(tail[:, 0], tail[:, 1], ls=METHOD_STYLE.get(method, "-"), color=colours[i], lw=1)
            ax.plot(*d["x"][-1, i], "x", color="k", ms=5)
        ax.set_title(f"vehicle {i + 1}", fontsize=8 if m > 8 else 10)
        ax.set_aspect("equal", adjustable="datalim")
        ax.tick_params(labelsize=7)
        ax.grid(alpha=0.3)
        if i % cols == 0:
            ax.set_ylabel("v [m/s]")
        if i // cols == rows - 1 or i + cols >= m:
            ax.set_xlabel("s [m]")
    for ax in axes.flat[m:]:
        ax.set_visible(False)
    key = [Line2D([], [], color="k", lw=1.2, label="Omega_i* (Theorem 2)"),
           Line2D([], [], color="k", marker="x", ls="none", label="x_i at the last step"),
           *[Line2D([], [], color="0.3", ls=METHOD_STYLE.get(meth, "-"), lw=1, label=f"last {n_tail} steps, {lab}")
             for meth, lab in labels.items()]]
    ncol = max(1, min(3, len(key), int(fig.get_figwidth() // 4.5)))  # a method's label is ~4.5 in long
    fig.legend(handles=key, loc="lower center", ncol=ncol, fontsize=7, frameon=False)
    fig.suptitle(f"the last steps against each Omega_i* — {scn.name}", fontsize=10)
    legend_rows = -(-len(key) // ncol)
    files.append(save_figure(fig, out_dir / "omega_star.png", rect=(0, (0.35 * legend_rows + 0.1) / fig.get_figheight(),
                                                                    1, 1 - 0.35 / fig.get_figheight())))

    # Figure 3.6: torques against limits.
    if m <= 8:
        fig, axes = plt.subplots(m, 1, figsize=(10, 1.6 * m + 1), sharex=True, squeeze=False)
        for i, ax in enumerate(axes[:, 0]):
            lim_t = vehicles[i]["torque_limit_nm"]
            for method, d in data.items():
                ax.step(d["t"][:-1], d["T_applied"][:, i], where="post", ls=METHOD_STYLE.get(method, "-"), lw=1,
                        label=labels[method])
            ax.axhline(lim_t, color="k", ls=":", lw=1)
            ax.axhline(-lim_t, color="k", ls=":", lw=1)
            ax.set_ylabel(f"T_{i + 1} [N m]")
            ax.grid(alpha=0.3)
        axes[0, 0].legend(fontsize=7, ncol=2, loc="upper right")
        axes[0, 0].set_title(f"applied torques against their limits (dotted) — {scn.name}")
        axes[-1, 0].set_xlabel("t [s]")
    else:  # one axes: every torque as a fraction of its own limit
        fig, ax = plt.subplots(figsize=(11, 5))
        for method, d in data.items():
            for i in range(m):
                ax.step(d["t"][:-1], d["T_applied"][:, i] / vehicles[i]["torque_limit_nm"], where="post",
                        ls=METHOD_STYLE.get(method, "-"), color=colours[i], lw=0.8)
        ax.axhline(1.0, color="k", ls=":", lw=1)
        ax.axhline(-1.0, color="k", ls=":", lw=1)
        ax.set_ylabel("T_i / T_i,max [-]")
        ax.set_xlabel("t [s]")
        ax.set_title(f"applied torques as a fraction of their limits (dotted: ±1) — {scn.name}")
        ax.grid(alpha=0.3)
        _vehicle_key(fig, ax, colours)
        ax.legend(handles=_method_handles(labels), fontsize=7, loc="lower right")
    files.append(save_figure(fig, out_dir / "torques.png"))

    # Figure 3.7: d_s,i and d_v,i for every method on one plot.
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(10, 6), sharex=True)
    for method, d in data.items():
        s, v = d["x"][..., 0], d["x"][..., 1]
        ds = np.abs(s - s.mean(axis=1, keepdims=True))
        dv = np.abs(v - v.mean(axis=1, keepdims=True))
        for i in range(m):
            c = colours[i]
            ax1.plot(d["t"], ds[:, i], ls=METHOD_STYLE.get(method, "-"), color=c, lw=1)
            ax2.plot(d["t"], dv[:, i], ls=METHOD_STYLE.get(method, "-"), color=c, lw=1)
    ax1.set_ylabel("d_s,i [m]")
    ax2.set_ylabel("d_v,i [m/s]")
    ax2.set_xlabel("t [s]")
    ax1.set_title("deviation from the fleet centre (section 3.5.2); colour: vehicle, line style: method")
    _vehicle_key(fig, ax1, colours, bar_axes=[ax1, ax2])
    ax2.legend(handles=_method_handles(labels), fontsize=7, loc="upper right")
    for ax in (ax1, ax2):
        ax.grid(alpha=0.3)
    files.append(save_figure(fig, out_dir / "deviation.png"))
    return files
