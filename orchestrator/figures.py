"""What every system's figures share: reading a run's recording, the methods' legends, writing a PNG."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from rrmpc.scenario import Scenario  # noqa: E402


def load_trajectory(run_dir: Path) -> dict[str, np.ndarray]:
    """The arrays of ``run_dir/trajectory.npz``."""
    with np.load(run_dir / "trajectory.npz") as z:
        return {k: z[k] for k in z.files}


def save_figure(fig: Any, path: Path, rect: tuple[float, float, float, float] | None = None) -> Path:
    """Lay out (inside ``rect`` of the figure, leaving room for a figure legend), write as PNG, free the figure."""
    fig.tight_layout(rect=rect)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def method_labels(scn: Scenario, methods: list[str] | tuple[str, ...] | Any) -> dict[str, str]:
    """The legend of each method: its preset and full composition (`Composition.label`).

    Parameters
    ----------
    scn : Scenario
        The scenario the methods ran on (its explicit axis keys apply to every preset).
    methods : iterable of str
        Presets of the scenario's system.

    Returns
    -------
    dict of str to str
        ``{method: "proposed: robust, lengthened, dual mode rechecked, actuator buffer"}``.
    """
    section = scn.data[scn.schema.section]
    return {m: scn.schema.compose(m, section).label for m in methods}
