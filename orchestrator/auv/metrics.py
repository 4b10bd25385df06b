"""metrics.json of a run (docs/contracts.md section 5), computed from the recording alone."""

from __future__ import annotations

from typing import Any

import numpy as np

from rrmpc.agents.build import reference_from_config
from rrmpc.models.reference import reference_matrix
from rrmpc.orchestrator.sink import solver_path_counts
from rrmpc.plant.actuator_buffer import SOURCE_EXHAUSTED
from rrmpc.scenario import Scenario


def position_errors(scn: Scenario, t: np.ndarray, x: np.ndarray) -> np.ndarray:
    """|| (x, y)(t_k) - (x_r, y_r)(t_k) || for every recorded state."""
    ref = reference_matrix(reference_from_config(scn.auv_config.reference), t)
    return np.hypot(x[:, 0] - ref[0], x[:, 1] - ref[1])


def _percentile(values: np.ndarray, q: float) -> float | None:
    values = values[np.isfinite(values)]
    return float(np.percentile(values, q)) if values.size else None


def auv_metrics(scn: Scenario, arrays: dict[str, np.ndarray], solve_ms: np.ndarray, wall_s: float) -> dict[str, Any]:
    t, x = arrays["t"], arrays["x"]
    err = position_errors(scn, t, x) if len(t) else np.zeros(0)
    attacked = arrays["sc_jammed"] | arrays["ca_jammed"]
    return {
        "system": "auv",
        "scenario": scn.name,
        "method": scn.composition.to_json(),
        "solver": scn.solver.to_json(),
        "formulation": scn.composition["formulation"],
        "seed": scn.seed,
        "steps": int(len(arrays["source"])),
        "attacked_steps": int(attacked.sum()),
        "attacked_steps_ca": int(arrays["ca_jammed"].sum()),
        "attacked_steps_sc": int(arrays["sc_jammed"].sum()),
        "pos_rmse_m": float(np.sqrt(np.mean(err**2))) if err.size else None,
        "pos_max_err_m": float(err.max()) if err.size else None,
        "pos_final_err_m": float(err[-1]) if err.size else None,
        "torque_violations": int(arrays["saturated"].sum()),
        "buffer_exhausted_steps": int((arrays["source"] == SOURCE_EXHAUSTED).sum()),
        # Steps whose torque packet did not arrive in time, attacked or not (realtime: the
        # true count of missed deadlines plus the attacked steps).
        "steps_without_fresh_packet": int((~arrays["ca_received"]).sum()),
        "infeasible_solves": int(arrays["hard_infeasible"].sum()),
        "fallback_solves": int((arrays["control_status"] > 0).sum()),
        "solver_paths": solver_path_counts(arrays),
        "solve_ms_p50": _percentile(solve_ms, 50),
        "solve_ms_p99": _percentile(solve_ms, 99),
        "wall_s": float(wall_s),
    }


def auv_deception_metrics(scn: Scenario, log: Any, n: int, links: Any = None) -> dict[str, Any]:
    """Attacked steps per kind and edge, the detector's score (`orchestrator.detection_metrics`)."""
    from rrmpc.orchestrator.detection_metrics import deception_metrics

    return deception_metrics(scn.attack_plan(), log, n, links)
