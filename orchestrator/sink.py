"""What every system's recording shares: the phase records checked against their declarations.

A system's `Sink` (see `rrmpc.orchestrator.system`) derives from `RecordSink`, names the
declarations of its actuation and control records (`rrmpc.wire.messages`) and holds a
recorder with ``completed``, ``solve_ms`` and ``arrays(dt)``; the checks, the arrays of
``trajectory.npz`` and the diagnostic solve times then come from here.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from rrmpc.orchestrator.detection_metrics import DetectionLog, LinkLog
from rrmpc.scenario import Scenario
from rrmpc.wire.messages import SOLVE_PATHS, from_wire


class RecordSink:
    """Base of a system's recording.

    Parameters
    ----------
    scn : Scenario
        The run's scenario.
    dt : float
        The recording's sampling period (s).
    rec : Any
        The system's recorder (``completed``, ``solve_ms``, ``arrays(dt)``).
    """

    #: The declarations of the plant's actuation record and a controller's control record.
    actuation_record: type
    control_record: type

    def __init__(self, scn: Scenario, dt: float, rec: Any) -> None:
        self.scn, self.dt, self.rec = scn, dt, rec
        self.late_packets = 0
        self.stale_packets = 0
        self.detection = DetectionLog(scn.steps)  # the controllers' residual verdicts (metrics only)
        self.links = LinkLog(scn.steps)  # the receivers' verdicts per edge and step (metrics only)

    @property
    def completed(self) -> int:
        """Steps fully recorded so far."""
        return int(self.rec.completed)

    def sizes(self) -> dict[str, int]:
        """The named dimensions of the records (e.g. ``{"m": 4}`` vehicles)."""
        return {}

    def check(self, phase: str, body: dict[str, Any]) -> None:
        """Raise ``PacketError`` unless the phase report's records match their declarations."""
        if phase == "actuate":
            from_wire(self.actuation_record, body.get("record"), self.sizes())
        elif phase == "control" and body.get("control") is not None:
            from_wire(self.control_record, body["control"], self.sizes())

    def arrays(self) -> dict[str, np.ndarray]:
        """The recording so far, as the arrays of ``trajectory.npz``."""
        return dict(self.rec.arrays(self.dt))

    def solve_ms(self) -> np.ndarray:
        """Wall-clock solve times of the steps recorded so far (a diagnostic)."""
        return np.asarray(self.rec.solve_ms[: self.rec.completed])


def solver_path_counts(arrays: dict[str, np.ndarray]) -> dict[str, int]:
    """How many solves each solver path produced (``solver_path`` codes; "none" left out).

    ``sqp-rti`` counts the real-time mode's accepted iterates, ``sqp->ipopt`` the solves it
    (or the full SQP) handed to IPOPT.
    """
    codes = np.asarray(arrays.get("solver_path", np.zeros(0, np.int8))).ravel()
    counts = np.bincount(codes.astype(np.int64), minlength=len(SOLVE_PATHS)) if codes.size else np.zeros(0, int)
    return {SOLVE_PATHS[i]: int(n) for i, n in enumerate(counts) if n and SOLVE_PATHS[i] != "none"}

