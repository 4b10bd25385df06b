"""Figures of chapter 2 as PNG: the equivalents of Figures 2.6-2.12.

* xy.png          XoY path against the reference, the stretches flown under DoS drawn
                  over grey (Figures 2.6, 2.7, 2.10)
* velocities.png  surge, sway and yaw rate against the reference's, DoS spans shaded
                  (Figures 2.8, 2.11)
* torques.png     applied F_u, F_v, F_r against their bounds, DoS spans shaded
                  (Figures 2.9, 2.12)
* errors.png      position error over time
`compare_figures` overlays several methods of one scenario on the same axes.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from rrmpc.agents.build import reference_from_config  # noqa: E402
from rrmpc.models.auv import AuvParams  # noqa: E402
from rrmpc.models.reference import reference_states  # noqa: E402
from rrmpc.orchestrator.auv.metrics import position_errors  # noqa: E402
from rrmpc.orchestrator.figures import load_trajectory, method_labels, save_figure  # noqa: E402
from rrmpc.scenario import Scenario  # noqa: E402

COLOURS = {"proposed": "tab:blue", "proposed-tau": "tab:green", "standard": "tab:red"}


def _spans(mask: np.ndarray) -> list[tuple[int, int]]:
    """Runs of True in mask as (start, stop) index pairs."""
    spans, start = [], None
    for i, m in enumerate(mask):
        if m and start is None:
            start = i
        elif not m and start is not None:
            spans.append((start, i))
            start = None
    if start is not None:
        spans.append((start, len(mask)))
    return spans


def _shade(ax: Any, t: np.ndarray, attacked: np.ndarray, dt: float, label: bool = True) -> None:
    for n, (a, b) in enumerate(_spans(attacked)):
        ax.axvspan(t[a], t[a] + (b - a) * dt, color="0.85", lw=0, label="DoS" if (label and n == 0) else None)


def run_figures(scn: Scenario, run_dir: Path) -> list[Path]:
    """Figures of one run into run_dir; returns the files written."""
    return _draw(scn, {scn.method: load_trajectory(run_dir)}, run_dir)


def compare_figures(scn: Scenario, runs: dict[str, Path], out_dir: Path) -> list[Path]:
    """One figure set with every method of a comparison overlaid."""
    return _draw(scn, {m: load_trajectory(d) for m, d in runs.items()}, out_dir)


def _draw(scn: Scenario, data: dict[str, dict[str, np.ndarray]], out_dir: Path) -> list[Path]:
    dt = scn.auv_config.sample_period_s
    first = next(iter(data.values()))
    t_all = max((d["t"] for d in data.values()), key=len)
    ref = reference_states(reference_from_config(scn.auv_config.reference), t_all)
    attacked = first["sc_jammed"] | first["ca_jammed"]
    labels = method_labels(scn, list(data))
    title = f"{scn.name}: " + ", ".join(data)
    files = []

    # XoY path (Figures 2.6, 2.7, 2.10).
    fig, ax = plt.subplots(figsize=(10, 4.5))
    ax.plot(ref["x_r"], ref["y_r"], "k--", lw=1.2, label="reference")
    for method, d in data.items():
        x = d["x"]
        ax.plot(x[:, 0], x[:, 1], color=COLOURS.get(method), lw=1.4, label=labels[method])
        att = d["sc_jammed"] | d["ca_jammed"]
        for a, b in _spans(att):
            ax.plot(x[a : b + 1, 0], x[a : b + 1, 1], color="0.6", lw=6, alpha=0.5, zorder=0,
                    label="flown under DoS" if (a, b) == _spans(att)[0] and method == next(iter(data)) else None)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(f"XoY tracking — {title}")
    ax.legend(loc="best", fontsize=8)
    ax.grid(alpha=0.3)
    files.append(save_figure(fig, out_dir / "xy.png"))

    # Velocities (Figures 2.8, 2.11).
    fig, axes = plt.subplots(3, 1, figsize=(10, 7), sharex=True)
    refs = (ref["u_r"], ref["v_r"], ref["r_r"])
    for ax, idx, name, unit, r in zip(axes, (3, 4, 5), ("surge u", "sway v", "yaw rate r"), ("m/s", "m/s", "rad/s"), refs):
        _shade(ax, t_all, attacked, dt)
        ax.plot(t_all, r, "k--", lw=1.0, label="reference")
        for method, d in data.items():
            ax.plot(d["t"], d["x"][:, idx], color=COLOURS.get(method), lw=1.0, label=labels[method])
        ax.set_ylabel(f"{name} [{unit}]")
        ax.grid(alpha=0.3)
    axes[0].legend(loc="upper right", fontsize=7, ncol=2)
    axes[0].set_title(f"Velocities — {title}")
    axes[-1].set_xlabel("t [s]")
    files.append(save_figure(fig, out_dir / "velocities.png"))

    # Torques against bounds (Figures 2.9, 2.12).
    p = AuvParams()
    fig, axes = plt.subplots(3, 1, figsize=(10, 7), sharex=True)
    for i, (ax, name) in enumerate(zip(axes, ("F_u [N]", "F_v [N]", "F_r [N m]"))):
        _shade(ax, t_all[:-1], attacked, dt)
        for method, d in data.items():
            ax.step(d["t"][:-1], d["F_applied"][:, i], where="post", color=COLOURS.get(method), lw=0.9,
                    label=labels[method])
        ax.axhline(p.force_max_n, color="k", ls=":", lw=1, label="bounds")
        ax.axhline(p.force_min_n, color="k", ls=":", lw=1)
        ax.set_ylabel(name)
        ax.grid(alpha=0.3)
    axes[0].legend(loc="upper right", fontsize=7, ncol=2)
    axes[0].set_title(f"Applied torques — {title}")
    axes[-1].set_xlabel("t [s]")
    files.append(save_figure(fig, out_dir / "torques.png"))

    # Position error.
    fig, ax = plt.subplots(figsize=(10, 3.5))
    _shade(ax, t_all, attacked, dt)
    for method, d in data.items():
        ax.semilogy(d["t"], np.maximum(position_errors(scn, d["t"], d["x"]), 1e-6), color=COLOURS.get(method), lw=1.0,
                    label=labels[method])
    ax.set_xlabel("t [s]")
    ax.set_ylabel("position error [m]")
    ax.set_title(f"Position error — {title}")
    ax.legend(loc="best", fontsize=8)
    ax.grid(alpha=0.3, which="both")
    files.append(save_figure(fig, out_dir / "errors.png"))
    return files
