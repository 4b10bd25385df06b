"""The controller of one vehicle of chapter 3 (Algorithm 2 for agent i), as a pure class.

Per step k (the caller -- node or test -- owns transport and the fleet-wide flag):

1. `receive(j, k_generated, lengthened_states)` for every packet that arrived from a
   neighbour j (lines 5-7): the buffer keeps the newest sequence from j and
   k_s_ji = k_generated. k_s changes only on reception (Remark 6), so a lost packet is
   detected exactly as the thesis says: k_s_ji != k - 1.
2. `step(k, x_measured, all_in_terminal)`:
   * dual mode (3.12)-(3.13), `config.dual_mode`:
     - ``"rechecked"`` (Algorithm 2, line 3): at every step, if every agent is in its
       terminal region (`all_in_terminal`, the thesis's "detection mechanism"), apply
       u = -K x clipped to U (line 18); as soon as (3.12) fails for some agent, solve P_i
       again. Assumption 6 keeps Omega(eps) invariant for the nominal model only; a
       disturbance can push an agent out, and then the MPC takes over again;
     - ``"latched"``: the first time (3.12) holds for all agents, switch to the feedback
       law and stay there;
     - ``"off"``: solve P_i at every step;
   * otherwise build the assumed neighbour sequences (3.10)-(3.11) and solve P_i
     (line 13), apply u_i(k) = u*(k|k) (line 14);
   * lengthen the predicted sequence by N_a steps of u = -K x, (3.9) (line 15); the
     caller broadcasts `lengthened_states` stamped with k.

Assumed sequences (`assumed(j, k)`), policy "lengthened" (proposed/fused):
x_j^a(k_n|k) = x_j^l(k_s + (k - k_s) + n | k_s), n = 0..N_p-1, i.e. row (k - k_s) + n of the
stored sequence; when that runs past the stored length, the last stored state is held and
the step counts as buffer-exhausted (it cannot happen while the attack on j -> i lasts
<= N_a steps). Policy "zeros" (standard/robust-only, section 3.5.2): all zeros whenever the
packet of k-1 did not arrive (k_s != k-1). Both: all zeros before the first reception
(Remark 5).
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from rrmpc.agents.fleet_design import VehicleDesign
from rrmpc.agents.vehicle_mpc import (
    METHODS,
    MpcStatus,
    VehicleMpc,
    VehicleMpcConfig,
    config_for_composition,
    config_for_method,
)
from rrmpc.models.fleet import NX, VehicleParams, torque_from_input


@dataclass(frozen=True)
class VehicleOutput:
    """What agent i produced at step k."""

    k: int
    u0: float  # applied input u_i(k) = u*(k|k) (or -K x in feedback mode) [m/s^2], inside U
    torque: float  # M R u0 [N m]
    inputs: np.ndarray  # (N_p,) u(k_n|k)
    predicted_states: np.ndarray  # (N_p+1, 2) nominal prediction from x(k)
    lengthened_states: np.ndarray  # (N_p+N_a+1, 2) x^l(k_n|k), (3.9); what is broadcast
    lengthened_inputs: np.ndarray  # (N_p+N_a,) u^l(k_n|k)
    mode: str  # "mpc" | "feedback" (dual mode (3.13))
    status: MpcStatus | str  # MPC: "optimal" | "soft" | "shifted" | "feedback_fallback"; feedback mode: "feedback"
    hard_infeasible: bool  # the hard NLP failed this step
    iterations: int
    cost: float  # nan in feedback mode / fallbacks
    solve_time_s: float  # wall clock, diagnostic only
    buffer_exhausted: int  # neighbours whose assumed sequence ran past the stored one this step
    neighbour_ks: dict = field(default_factory=dict)  # j -> k_s_ji used (None: never received)
    in_terminal: bool = False  # (3.12) for this agent's x(k)
    solver_path: str = "none"  # what solved the hard NLP (MpcResult.solver_path); "none" in feedback mode


def neighbour_slots(config: VehicleMpcConfig, neighbours: Sequence[int]) -> int:
    """The neighbour sequence slots of P_i: ``config.max_neighbours``, else |N_i| (at least 1).

    Parameters
    ----------
    config : VehicleMpcConfig
        The method's configuration.
    neighbours : sequence of int
        N_i.

    Returns
    -------
    int
        The ``n_slots`` of agent i's `VehicleMpc`.
    """
    slots = config.max_neighbours if config.max_neighbours is not None else len(neighbours)
    return max(1, int(slots))


class VehicleController:
    """Pure controller core of agent i (1-based id); neighbours = N_i (agents it receives from)."""

    def __init__(
        self,
        agent_id: int,
        params: VehicleParams,
        design: VehicleDesign,
        config: VehicleMpcConfig,
        neighbours: list[int] | tuple[int, ...],
    ) -> None:
        self.agent_id = int(agent_id)
        self.params = params
        self.design = design
        self.config = config
        self.neighbours = tuple(int(j) for j in neighbours)
        if self.agent_id in self.neighbours:
            raise ValueError(f"agent {self.agent_id} lists itself as a neighbour")
        if len(set(self.neighbours)) != len(self.neighbours):
            raise ValueError(f"duplicate neighbours {self.neighbours}")
        slots = config.max_neighbours if config.max_neighbours is not None else len(self.neighbours)
        if slots < len(self.neighbours):
            raise ValueError(f"max_neighbours={slots} < {len(self.neighbours)} neighbours")
        self.N = int(config.horizon_steps)
        self.n_a = int(config.n_a)
        self.mpc = VehicleMpc(params, design, config, n_slots=neighbour_slots(config, self.neighbours))
        self._buf: dict[int, np.ndarray] = {}
        self._prev: dict[int, tuple[np.ndarray, int]] = {}  # the sequence the newest one replaced (held back if future)
        self._ks: dict[int, int] = {}
        self._dual_k: int | None = None  # first step in feedback mode
        self._in_feedback = False
        self.feedback_steps = 0  # steps in feedback mode (3.13)
        self.dual_mode_exits = 0  # steps at which (3.12) stopped holding and P_i was solved again
        # counters
        self.status_counts: Counter[str] = Counter()
        self.infeasible_solves = 0
        self.buffer_exhausted_steps = 0  # steps with at least one exhausted neighbour sequence
        self.buffer_exhausted_total = 0  # (step, neighbour) pairs
        self.received_packets = 0
        self.rejected_packets = 0  # wrong shape / non-finite / from an unknown agent / stale

    # ------------------------------------------------------------------ buffer (3.10)-(3.11)
    @property
    def dual_mode_step(self) -> int | None:
        """The first k at which the controller applied the feedback law (3.13), or None."""
        return self._dual_k

    def feedback_mode(self, all_in_terminal: bool) -> bool:
        """Whether this step applies (3.13): the dual-mode rule of `config.dual_mode`.

        Parameters
        ----------
        all_in_terminal : bool
            (3.12) holds for every agent at this step.

        Returns
        -------
        bool
            ``rechecked``: `all_in_terminal` (Algorithm 2, line 3); ``latched``: also once it
            held at an earlier step; ``off``: never.
        """
        mode = self.config.dual_mode
        if mode == "off":
            return False
        if mode == "latched":
            return self._dual_k is not None or bool(all_in_terminal)
        return bool(all_in_terminal)

    def k_s(self, j: int) -> int | None:
        """k_s_ji: the generation step of the newest sequence received from j (None: never)."""
        return self._ks.get(int(j))

    def receive(self, j: int, k_generated: int, lengthened_states: np.ndarray) -> bool:
        """Store the newest lengthened state sequence from neighbour j; True if accepted.

        Rejected (counted, never raised): unknown j, shape not (L, 2) with L >= 1,
        non-finite values, or not newer than what is stored.
        """
        j, kg = int(j), int(k_generated)
        seq = np.asarray(lengthened_states, dtype=float)
        if j not in self.neighbours or seq.ndim != 2 or seq.shape[1] != NX or seq.shape[0] < 1 or not np.all(np.isfinite(seq)):
            self.rejected_packets += 1
            return False
        if j in self._ks and kg <= self._ks[j]:
            self.rejected_packets += 1
            return False
        if j in self._ks:
            self._prev[j] = (self._buf[j], self._ks[j])
        self._buf[j] = seq.copy()
        self._ks[j] = kg
        self.received_packets += 1
        return True

    def _assumed(self, j: int, k: int) -> tuple[np.ndarray, bool]:
        N = self.N
        ks = self._ks.get(int(j))
        seq = self._buf.get(int(j))
        if ks is not None and ks > k:  # stamped in the future: held, never read at a negative age
            held = self._prev.get(int(j))
            seq, ks = held if held is not None and held[1] <= k else (None, None)
        if ks is None or seq is None:
            return np.zeros((N, NX)), False  # Remark 5
        if self.config.neighbour_policy == "zeros" and ks != k - 1:
            return np.zeros((N, NX)), False
        idx = (k - ks) + np.arange(N)
        idx = np.maximum(idx, 0)  # a packet stamped k (same step) starts at its own x(k)
        exhausted = bool(idx[-1] > seq.shape[0] - 1)
        return seq[np.minimum(idx, seq.shape[0] - 1)].copy(), exhausted

    def assumed(self, j: int, k: int) -> np.ndarray:
        """x_j^a(k_n|k), n = 0..N_p-1, shape (N_p, 2) (no counters touched)."""
        return self._assumed(j, k)[0]

    # ------------------------------------------------------------------ the step
    def in_terminal(self, x: np.ndarray) -> bool:
        """(3.12): ||x||_P^2 <= eps^2."""
        return self.design.in_terminal(x)

    def _lengthen(self, x_last: np.ndarray, inputs: np.ndarray, states: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        us, xs = self.mpc.feedback_extension(x_last, self.n_a)
        return np.concatenate([states, xs]), np.concatenate([inputs, us])

    def prime(self, x0: np.ndarray) -> float:
        """Solve step 0's P_i ahead from x_i(0), as step 0 will if nothing has arrived by then.

        A realtime controller calls it before it reports ready (`VehicleMpc.prime`): step 0
        then returns this solve when its measurement and assumed sequences (Remark 5's zeros:
        nothing received) are bit for bit these, and solves otherwise.

        Parameters
        ----------
        x0 : numpy.ndarray
            x_i(0) of the scenario.

        Returns
        -------
        float
            The solve's wall time, seconds.
        """
        seqs = [self._assumed(j, 0)[0] for j in self.neighbours]
        return self.mpc.prime(0, np.asarray(x0, float), seqs, [self.config.coupling_weight(j) for j in self.neighbours])

    def step(self, k: int, x_measured: np.ndarray, all_in_terminal: bool = False) -> VehicleOutput:
        k = int(k)
        x = np.asarray(x_measured, dtype=float).reshape(-1)
        if x.shape != (NX,) or not np.all(np.isfinite(x)):
            raise ValueError(f"x_measured must be a finite ({NX},) vector, got {x_measured!r}")
        feedback = self.feedback_mode(all_in_terminal)
        self.dual_mode_exits += int(self._in_feedback and not feedback)
        self._in_feedback = feedback
        if feedback:
            if self._dual_k is None:
                self._dual_k = k
            self.feedback_steps += 1
            inputs, xs = self.mpc.feedback_extension(x, self.N)
            pred = np.vstack([x, xs])
            mode, status, hard_inf, iters, cost, t_s, exhausted = "feedback", "feedback", False, 0, float("nan"), 0.0, 0
            solver_path = "none"
        else:
            seqs, wts, exhausted = [], [], 0
            for j in self.neighbours:
                a, ex = self._assumed(j, k)
                seqs.append(a)
                wts.append(self.config.coupling_weight(j))
                exhausted += int(ex)
            res = self.mpc.solve(k, x, seqs, wts)
            inputs, pred = res.inputs, res.predicted_states
            mode, status, hard_inf = "mpc", res.status, res.hard_infeasible
            iters, cost, t_s = res.iterations, res.cost, res.solve_time_s
            solver_path = res.solver_path
            self.infeasible_solves += int(hard_inf)
        self.status_counts[status] += 1
        self.buffer_exhausted_steps += int(exhausted > 0)
        self.buffer_exhausted_total += exhausted
        lx, lu = self._lengthen(pred[-1], inputs, pred)
        u0 = float(inputs[0])
        return VehicleOutput(
            k=k,
            u0=u0,
            torque=float(torque_from_input(u0, self.params)),
            inputs=np.ascontiguousarray(inputs, dtype=np.float64),
            predicted_states=np.ascontiguousarray(pred, dtype=np.float64),
            lengthened_states=np.ascontiguousarray(lx, dtype=np.float64),
            lengthened_inputs=np.ascontiguousarray(lu, dtype=np.float64),
            mode=mode,
            status=status,
            hard_infeasible=hard_inf,
            iterations=int(iters),
            cost=float(cost),
            solve_time_s=float(t_s),
            buffer_exhausted=int(exhausted),
            neighbour_ks={j: self._ks.get(j) for j in self.neighbours},
            in_terminal=self.in_terminal(x),
            solver_path=solver_path,
        )


__all__ = ["METHODS", "VehicleController", "VehicleMpcConfig", "VehicleOutput", "config_for_composition",
           "config_for_method"]
