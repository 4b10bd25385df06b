"""The per-step recording of a run, shared by the distributed runner and the in-process harness.

For the AUV both fill an `AuvRecorder` (the fleet: `fleet_recording.FleetRecorder`) with the
same per-step dictionaries, so `trajectory.npz` has one
layout whichever loop produced it. Everything in `trajectory.npz` is a pure function of
scenario and seed in lockstep; wall-clock diagnostics (solve times) go to `timing.npz`.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from rrmpc.orchestrator.sink import RecordSink
from rrmpc.scenario import Scenario
from rrmpc.wire.keys import AUV_CA, AUV_SC, ROLE_CONTROLLER_AUV, ROLE_PLANT
from rrmpc.wire.messages import AUV_CONTROL_STATUS, SOLVE_PATHS, AuvActuationRecord, AuvControlRecord, from_wire

#: Controller status codes in the recording (ControlOutput.status, or none sent).
CONTROL_STATUS = AUV_CONTROL_STATUS


class AuvRecorder:
    """Accumulates one record per step for the AUV system."""

    def __init__(self, steps: int, initial_state: np.ndarray, horizon: int) -> None:
        self.steps = steps
        self.horizon = horizon
        self.x = np.full((steps + 1, 6), np.nan)
        self.x[0] = initial_state
        self.F_commanded = np.full((steps, 3), np.nan)
        self.F_applied = np.full((steps, 3), np.nan)
        self.saturated = np.zeros(steps, dtype=bool)
        self.source = np.full(steps, -1, dtype=np.int8)
        self.ca_jammed = np.zeros(steps, dtype=bool)
        self.sc_jammed = np.zeros(steps, dtype=bool)
        self.ca_received = np.zeros(steps, dtype=bool)
        self.control_status = np.full(steps, CONTROL_STATUS["none"], dtype=np.int8)
        self.hard_infeasible = np.zeros(steps, dtype=bool)
        self.iterations = np.zeros(steps, dtype=np.int32)
        self.solver_path = np.zeros(steps, dtype=np.int8)  # index into SOLVE_PATHS ("none": nothing solved)
        self.cost = np.full(steps, np.nan)
        self.torque_sequence = np.full((steps, horizon, 3), np.nan)
        self.solve_ms = np.full(steps, np.nan)
        self.completed = 0  # steps fully recorded

    def add_control(self, k: int, out: AuvControlRecord | None) -> None:
        """The controller's output at step k (None: nothing was sent)."""
        if out is None:
            return
        self.control_status[k] = CONTROL_STATUS[out.status]
        self.hard_infeasible[k] = out.hard_infeasible
        self.iterations[k] = out.iterations
        self.solver_path[k] = SOLVE_PATHS.index(out.solver_path)
        self.cost[k] = np.nan if out.cost is None else out.cost
        seq = out.torque_sequence
        n = min(seq.shape[0], self.horizon)
        self.torque_sequence[k, :n] = seq[:n]
        self.solve_ms[k] = out.solve_ms

    def add_actuation(self, k: int, rec: AuvActuationRecord) -> None:
        """The plant's step k: commanded/applied torque, its source, and x(k+1)."""
        self.F_commanded[k] = rec.F_commanded
        self.F_applied[k] = rec.F_applied
        self.saturated[k] = rec.saturated
        self.source[k] = rec.source
        self.ca_received[k] = rec.fresh
        self.x[k + 1] = rec.x_next
        self.completed = k + 1

    def add_attacks(self, k: int, sc_jammed: bool, ca_jammed: bool) -> None:
        self.sc_jammed[k] = sc_jammed
        self.ca_jammed[k] = ca_jammed

    def arrays(self, sample_period_s: float) -> dict[str, np.ndarray]:
        n = self.completed
        return {
            "t": np.arange(n + 1) * sample_period_s,
            "x": self.x[: n + 1],
            "F_commanded": self.F_commanded[:n],
            "F_applied": self.F_applied[:n],
            "saturated": self.saturated[:n],
            "source": self.source[:n],
            "sc_jammed": self.sc_jammed[:n],
            "ca_jammed": self.ca_jammed[:n],
            "ca_received": self.ca_received[:n],
            "control_status": self.control_status[:n],
            "hard_infeasible": self.hard_infeasible[:n],
            "iterations": self.iterations[:n],
            "solver_path": self.solver_path[:n],
            "cost": self.cost[:n],
            "torque_sequence": self.torque_sequence[:n],
        }

    def save(self, out_dir: Path, sample_period_s: float) -> None:
        """Write trajectory.npz (deterministic) and timing.npz (wall clock)."""
        np.savez(out_dir / "trajectory.npz", **self.arrays(sample_period_s))  # type: ignore[arg-type]
        np.savez(out_dir / "timing.npz", solve_ms=self.solve_ms[: self.completed])


class AuvSink(RecordSink):
    """Turns the per-step reports of the AUV roles into the AuvRecorder (runner side).

    Parameters
    ----------
    scn : Scenario
        An AUV scenario.
    """

    actuation_record = AuvActuationRecord
    control_record = AuvControlRecord

    def __init__(self, scn: Scenario) -> None:
        auv = scn.auv_config
        super().__init__(scn, auv.sample_period_s,
                         AuvRecorder(scn.steps, np.array(auv.initial_state), auv.mpc.horizon_steps))

    def record(self, k: int, done: dict[tuple[str, str], dict[str, Any]], dropped: set[str]) -> dict[str, Any]:
        """Step k from the phase reports `done[(role, phase)]` and the channels dropped at k."""
        ctrl = done.get((ROLE_CONTROLLER_AUV, "control"))
        raw = ctrl.get("control") if ctrl else None
        control = None if raw is None else from_wire(AuvControlRecord, raw)
        act = from_wire(AuvActuationRecord, done[(ROLE_PLANT, "actuate")]["record"])
        self.rec.add_control(k, control)
        self.detection.add(k, ctrl)
        self.rec.add_attacks(k, AUV_SC in dropped, AUV_CA in dropped)
        self.rec.add_actuation(k, act)
        self.late_packets = act.late_packets
        self.stale_packets = act.stale_packets
        return {"x": self.rec.x[k + 1], "F_applied": act.F_applied, "source": act.source,
                "saturated": act.saturated, "sc_jammed": AUV_SC in dropped, "ca_jammed": AUV_CA in dropped,
                "control": {kk: v for kk, v in (raw or {}).items() if kk != "torque_sequence"}}

    def progress_fields(self) -> dict[str, int]:
        n = self.rec.completed
        return {"attacked": int(self.rec.ca_jammed[:n].sum() + self.rec.sc_jammed[:n].sum()),
                "infeasible": int(self.rec.hard_infeasible[:n].sum())}

    def finish(self, out_dir: Path, wall_s: float) -> dict[str, Any]:
        from rrmpc.orchestrator.auv.metrics import auv_metrics

        self.rec.save(out_dir, self.dt)
        metrics = auv_metrics(self.scn, self.rec.arrays(self.dt), self.rec.solve_ms[: self.rec.completed], wall_s)
        metrics["late_packets"] = self.late_packets
        metrics["stale_packets"] = self.stale_packets
        from rrmpc.orchestrator.auv.metrics import auv_deception_metrics

        metrics.update(auv_deception_metrics(self.scn, self.detection, self.rec.completed, self.links))
        return metrics
