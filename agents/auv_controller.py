"""The remote AUV controller of chapter 2 (Algorithm 1, lines 2-5), as a pure class.

Per step k: receive x(k) (line 2), build e(k) (line 3), solve (2.18) (line 4), produce
the torque sequence F^a(.|k) (line 5). Sending it (line 6) and the buffer logic
(2.24)/(2.25) belong to the transport and the actuator (plant.actuator_buffer).

No transport here: `rrmpc.agents.node` (or a test) wraps it.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass

import numpy as np

from rrmpc.agents.auv_mpc import AuvMpc, AuvMpcConfig, Status
from rrmpc.models.auv import NF, NX, AuvParams
from rrmpc.models.reference import Reference


@dataclass(frozen=True)
class ControlOutput:
    """What the controller produced at step k (t_k = k delta)."""

    k: int
    torque_sequence: np.ndarray  # (N, 3) float64, F^a(k+n|k), n = 0..N-1 [N, N, N m]
    predicted_states: np.ndarray  # (N+1, 6) nominal model (2.5), x-hat(k+n|k)
    predicted_errors: np.ndarray  # (N+1, 6) e(k+n|k)
    status: Status  # "optimal" | "soft" | "shifted" | "zero"
    hard_infeasible: bool  # the hard NLP failed (infeasible or any IPOPT failure)
    iterations: int  # IPOPT iterations spent (hard + soft)
    cost: float  # objective of the NLP used; nan for "shifted"/"zero"
    solve_time_s: float  # wall clock, diagnostic only (never feeds back into the control)
    tau_sequence: np.ndarray  # (N, 3) tau(k+n|k); force formulation: tau_from_torque of the F decision
    hard_return_status: str = ""  # IPOPT return_status of the hard NLP
    solver_path: str = "none"  # what solved the hard NLP (MpcSolution.solver_path)


class AuvController:
    """Pure controller core: `step(k, x_measured) -> ControlOutput | None`.

    A missing measurement (None, e.g. the S-C link was jammed) or a non-finite one
    returns None and nothing is sent; the next solve shifts its warm start by the
    number of steps elapsed.
    """

    def __init__(self, config: AuvMpcConfig, params: AuvParams, reference: Reference) -> None:
        self.config = config
        self.params = params
        self.reference = reference
        self.mpc = AuvMpc(config, params, reference)
        self.status_counts: Counter[str] = Counter()
        self.infeasible_solves = 0  # hard NLP failures
        self.missing_measurements = 0
        self.rejected_measurements = 0  # non-finite

    @property
    def horizon_steps(self) -> int:
        return self.config.horizon_steps

    def t(self, k: int) -> float:
        return k * self.config.sample_period_s

    def step(self, k: int, x_measured: np.ndarray | None) -> ControlOutput | None:
        if x_measured is None:
            self.missing_measurements += 1
            return None
        x = np.asarray(x_measured, dtype=float)
        if x.shape != (NX,):
            raise ValueError(f"x_measured must have shape ({NX},), got {x.shape}")
        if not np.all(np.isfinite(x)):
            self.rejected_measurements += 1
            return None
        sol = self.mpc.solve(int(k), x)
        self.status_counts[sol.status] += 1
        if sol.hard_infeasible:
            self.infeasible_solves += 1
        seq = np.ascontiguousarray(sol.torque_sequence, dtype=np.float64)
        assert seq.shape == (self.config.horizon_steps, NF)
        return ControlOutput(
            k=int(k),
            torque_sequence=seq,
            predicted_states=np.ascontiguousarray(sol.predicted_states, dtype=np.float64),
            predicted_errors=np.ascontiguousarray(sol.predicted_errors, dtype=np.float64),
            status=sol.status,
            hard_infeasible=sol.hard_infeasible,
            iterations=sol.iterations,
            cost=sol.cost,
            solve_time_s=sol.solve_time_s,
            tau_sequence=np.ascontiguousarray(sol.tau_sequence, dtype=np.float64),
            hard_return_status=sol.hard_return_status,
            solver_path=sol.solver_path,
        )


__all__ = ["AuvController", "ControlOutput"]
