"""Recording and metrics of a fleet run (chapter 3), shared by the runner and the harness.

`trajectory.npz` of a fleet run (M agents, K steps, E edges):
  t (K+1,), x (K+1, M, 2), T_commanded / T_applied (K, M) [N m], saturated (K, M),
  state_violation (K, M) (x(k+1) outside X), source (K, M) (actuator buffer source),
  mode (K, M) (-1 nothing sent, 0 MPC, 1 feedback (3.13)), control_status (K, M),
  hard_infeasible (K, M), iterations (K, M), cost (K, M), in_terminal (K, M) (3.12),
  buffer_exhausted (K, M), edges (E,) names, edge_jammed (K, E).
Solve times (wall clock) go to timing.npz.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from rrmpc.orchestrator.sink import RecordSink, solver_path_counts
from rrmpc.scenario import Scenario
from rrmpc.wire.keys import ROLE_PLANT, vehicle_controller_role
from rrmpc.wire.messages import SOLVE_PATHS, FleetActuationRecord, VehicleControlRecord, from_wire

FLEET_STATUS = {"none": -1, "optimal": 0, "soft": 1, "shifted": 2, "feedback_fallback": 3, "feedback": 4}
MODES = {"mpc": 0, "feedback": 1}


class FleetRecorder:
    def __init__(self, steps: int, initial_states: np.ndarray, edges: list[str]) -> None:
        m = initial_states.shape[0]
        self.steps, self.m, self.edges = steps, m, list(edges)
        self.x = np.full((steps + 1, m, 2), np.nan)
        self.x[0] = initial_states
        shape = (steps, m)
        self.T_commanded = np.full(shape, np.nan)
        self.T_applied = np.full(shape, np.nan)
        self.saturated = np.zeros(shape, dtype=bool)
        self.state_violation = np.zeros(shape, dtype=bool)
        self.source = np.full(shape, -1, dtype=np.int8)
        self.mode = np.full(shape, -1, dtype=np.int8)
        self.control_status = np.full(shape, FLEET_STATUS["none"], dtype=np.int8)
        self.hard_infeasible = np.zeros(shape, dtype=bool)
        self.iterations = np.zeros(shape, dtype=np.int32)
        self.solver_path = np.zeros(shape, dtype=np.int8)  # index into SOLVE_PATHS ("none": nothing solved)
        self.cost = np.full(shape, np.nan)
        self.in_terminal = np.zeros(shape, dtype=bool)
        self.buffer_exhausted = np.zeros(shape, dtype=np.int32)
        self.edge_jammed = np.zeros((steps, len(self.edges)), dtype=bool)
        self.solve_ms = np.full(shape, np.nan)
        self.completed = 0

    def add_control(self, k: int, i: int, rec: VehicleControlRecord | None) -> None:
        """Agent i's (0-based) control record of step k; None: it sent nothing."""
        if rec is None:
            return
        self.mode[k, i] = MODES[rec.mode]
        self.control_status[k, i] = FLEET_STATUS.get(rec.status, FLEET_STATUS["optimal"])
        self.hard_infeasible[k, i] = rec.hard_infeasible
        self.iterations[k, i] = rec.iterations
        self.solver_path[k, i] = SOLVE_PATHS.index(rec.solver_path)
        self.cost[k, i] = np.nan if rec.cost is None else rec.cost
        self.in_terminal[k, i] = rec.in_terminal
        self.buffer_exhausted[k, i] = rec.buffer_exhausted
        self.solve_ms[k, i] = rec.solve_ms if rec.mode == "mpc" else np.nan

    def add_actuation(self, k: int, rec: FleetActuationRecord) -> None:
        self.T_commanded[k] = rec.T_commanded
        self.T_applied[k] = rec.T_applied
        self.saturated[k] = rec.saturated
        self.state_violation[k] = rec.state_violation
        self.source[k] = rec.source
        self.x[k + 1] = rec.x_next.reshape(self.m, 2)
        self.completed = k + 1

    def add_attacks(self, k: int, dropped: set[str]) -> None:
        self.edge_jammed[k] = [e in dropped for e in self.edges]

    def arrays(self, sample_period_s: float) -> dict[str, np.ndarray]:
        n = self.completed
        out = {"t": np.arange(n + 1) * sample_period_s, "x": self.x[: n + 1], "edges": np.array(self.edges)}
        for name in ("T_commanded", "T_applied", "saturated", "state_violation", "source", "mode", "control_status",
                     "hard_infeasible", "iterations", "solver_path", "cost", "in_terminal", "buffer_exhausted",
                     "edge_jammed"):
            out[name] = getattr(self, name)[:n]
        return out

    def save(self, out_dir: Path, sample_period_s: float) -> None:
        np.savez(out_dir / "trajectory.npz", **self.arrays(sample_period_s))  # type: ignore[arg-type]
        np.savez(out_dir / "timing.npz", solve_ms=self.solve_ms[: self.completed])


def fleet_metrics(scn: Any, arrays: dict[str, np.ndarray], solve_ms: np.ndarray, wall_s: float,
                  designs: list[Any]) -> dict[str, Any]:
    """docs/contracts.md section 5 fleet metrics; d_s,i and d_v,i as in section 3.5.2."""
    x = arrays["x"]
    s, v = x[..., 0], x[..., 1]
    ds = np.abs(s - s.mean(axis=1, keepdims=True))
    dv = np.abs(v - v.mean(axis=1, keepdims=True))
    V = np.einsum("kmi,mij,kmj->km", x, np.array([d.P for d in designs]), x)
    eps2 = np.array([d.eps**2 for d in designs])
    all_in = np.all(V <= eps2, axis=1)
    first = int(np.argmax(all_in)) if all_in.any() else None
    omega = np.array([d.omega_star_level for d in designs])
    final = V[-1] <= omega
    ms = solve_ms[np.isfinite(solve_ms)]
    per_agent = {}
    for i in range(x.shape[1]):
        col = solve_ms[:, i][np.isfinite(solve_ms[:, i])]
        per_agent[str(i + 1)] = {"solve_ms_p50": float(np.percentile(col, 50)) if col.size else None,
                                 "solve_ms_p99": float(np.percentile(col, 99)) if col.size else None,
                                 "solves": int(col.size)}
    feedback = arrays["mode"] == MODES["feedback"]
    return {
        "system": "fleet",
        "scenario": scn.name,
        "method": scn.composition.to_json(),
        "solver": scn.solver.to_json(),
        "seed": scn.seed,
        "steps": int(len(arrays["source"])),
        "agents": int(x.shape[1]),
        "attacked_edge_steps": int(arrays["edge_jammed"].sum()),
        "attacked_edge_steps_by_edge": {str(e): int(n) for e, n in zip(arrays["edges"], arrays["edge_jammed"].sum(0))},
        "ds_mean_m": float(ds.mean()),
        "dv_mean_mps": float(dv.mean()),
        "dual_mode_step": first,
        "feedback_mode_from_step": int(np.argmax(feedback.all(axis=1))) if feedback.all(axis=1).any() else None,
        "feedback_steps": int(feedback.all(axis=1).sum()),
        "dual_mode_exits": int((feedback.all(axis=1)[:-1] & ~feedback.all(axis=1)[1:]).sum()),
        "final_in_omega_star": [bool(b) for b in final],
        "final_V": [float(val) for val in V[-1]],
        "omega_star_level": [float(o) for o in omega],
        "terminal_eps": [float(d.eps) for d in designs],
        "state_violations": int(arrays["state_violation"].sum()),
        "input_violations": int(arrays["saturated"].sum()),
        "infeasible_solves": int(arrays["hard_infeasible"].sum()),
        "fallback_solves": int(np.isin(arrays["control_status"], (1, 2, 3)).sum()),
        "solver_paths": solver_path_counts(arrays),
        "buffer_exhausted": int(arrays["buffer_exhausted"].sum()),
        "solve_ms_p50": float(np.percentile(ms, 50)) if ms.size else None,
        "solve_ms_p99": float(np.percentile(ms, 99)) if ms.size else None,
        "per_agent": per_agent,
        "wall_s": float(wall_s),
    }


class FleetSink(RecordSink):
    """Turns the per-step reports of the fleet roles into the FleetRecorder (runner side).

    Parameters
    ----------
    scn : Scenario
        A fleet scenario.
    """

    actuation_record = FleetActuationRecord
    control_record = VehicleControlRecord

    def __init__(self, scn: Scenario) -> None:
        from rrmpc.agents.build import fleet_designs

        fleet = scn.fleet_config
        x0 = np.array([v.initial_state for v in fleet.vehicles], dtype=float)
        super().__init__(scn, fleet.sample_period_s, FleetRecorder(scn.steps, x0, list(scn.edges)))
        self.designs = fleet_designs(fleet)

    def sizes(self) -> dict[str, int]:
        return {"m": self.rec.m}

    def record(self, k: int, done: dict[tuple[str, str], dict[str, Any]], dropped: set[str]) -> dict[str, Any]:
        act = from_wire(FleetActuationRecord, done[(ROLE_PLANT, "actuate")]["record"], {"m": self.rec.m})
        for i in range(self.rec.m):
            body = done.get((vehicle_controller_role(i + 1), "control"))
            raw = body.get("control") if body else None
            self.detection.add(k, body)
            self.rec.add_control(k, i, None if raw is None else from_wire(VehicleControlRecord, raw))
        self.rec.add_attacks(k, dropped)
        self.rec.add_actuation(k, act)
        self.late_packets = act.late_packets
        self.stale_packets = act.stale_packets
        return {"x": self.rec.x[k + 1], "T_applied": act.T_applied, "mode": self.rec.mode[k],
                "dropped": sorted(dropped)}

    def progress_fields(self) -> dict[str, int]:
        n = self.rec.completed
        return {"attacked": int(self.rec.edge_jammed[:n].sum()), "infeasible": int(self.rec.hard_infeasible[:n].sum()),
                "feedback": int((self.rec.mode[n - 1] == 1).sum()) if n else 0}

    def finish(self, out_dir: Path, wall_s: float) -> dict[str, Any]:
        self.rec.save(out_dir, self.dt)
        metrics = fleet_metrics(self.scn, self.rec.arrays(self.dt), self.rec.solve_ms[: self.rec.completed], wall_s,
                                self.designs)
        metrics["late_packets"] = self.late_packets
        metrics["stale_packets"] = self.stale_packets
        from rrmpc.orchestrator.detection_metrics import deception_metrics

        metrics.update(deception_metrics(self.scn.attack_plan(), self.detection, self.rec.completed,
                                         self.links))
        return metrics
