"""The actuator-side buffer of the packet transmission strategy (section 2.3.2).

Every step k the controller sends the whole predicted torque sequence F^a(.|k)
(N rows of [F_u, F_v, F_r]). The buffer keeps the newest sequence that arrived and
the step t_s it was generated at (Remark 2: t_s is updated only on reception).

* packet for step k arrived:   F(k) = F^a(k|k)          (2.24), t_s = k
* nothing arrived (DoS):       F(k) = F^a(k|t_s)        (2.25), row k - t_s
* row k - t_s is past the end: the buffer is exhausted; the fallback applies and
  the step is counted (the thesis leaves this case undefined).

A sequence is never applied at a negative age (k < t_s, a packet stamped in the future):
the buffer holds it until its step comes and applies meanwhile the sequence it replaced.

The `standard` method of section 2.4.2 has no buffer: under DoS the actuator
receives nothing and applies zero torque (eq. 2.16). That is mode "none".
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

BufferMode = Literal["sequence", "none"]
ExhaustedFallback = Literal["hold-last", "zero"]

# Where the applied torque of a step came from; recorded per step.
SOURCE_FRESH = 0  # F^a(k|k), packet of this step
SOURCE_BUFFERED = 1  # F^a(k|t_s), t_s < k
SOURCE_EXHAUSTED = 2  # fallback after the sequence ran out
SOURCE_ZERO = 3  # no buffer, or nothing ever received


@dataclass
class ActuatorBuffer:
    n_inputs: int = 3
    mode: BufferMode = "sequence"
    exhausted_fallback: ExhaustedFallback = "hold-last"

    def __post_init__(self) -> None:
        self.sequence: np.ndarray | None = None
        self.t_s: int | None = None
        self.exhausted_steps = 0
        self.held_steps = 0  # steps at which the newest sequence was from the future (held back)
        self._previous: tuple[np.ndarray, int] | None = None  # the sequence the newest one replaced

    def receive(self, k_generated: int, sequence: np.ndarray) -> None:
        """Store the sequence F^a(.|k_generated) if it is newer than the stored one."""
        seq = np.asarray(sequence, dtype=float)
        if seq.ndim != 2 or seq.shape[1] != self.n_inputs or seq.shape[0] < 1:
            raise ValueError(f"torque sequence must have shape (N, {self.n_inputs}), got {seq.shape}")
        if self.t_s is None or k_generated > self.t_s:
            if self.sequence is not None and self.t_s is not None:
                self._previous = (self.sequence, self.t_s)
            self.sequence, self.t_s = seq.copy(), int(k_generated)

    def command(self, k: int) -> tuple[np.ndarray, int]:
        """The torque to apply at step k, and its SOURCE_* code (never a row of negative age)."""
        zero = np.zeros(self.n_inputs)
        if self.sequence is None or self.t_s is None:
            return zero, SOURCE_ZERO
        sequence, t_s = self.sequence, self.t_s
        if k < t_s:  # stamped in the future: hold it, use what it replaced (if that is not future too)
            self.held_steps += 1
            if self._previous is None or k < self._previous[1]:
                return zero, SOURCE_ZERO
            sequence, t_s = self._previous
        age = k - t_s
        if age == 0:
            return sequence[0].copy(), SOURCE_FRESH
        if self.mode == "none":
            return zero, SOURCE_ZERO
        if age < sequence.shape[0]:
            return sequence[age].copy(), SOURCE_BUFFERED
        self.exhausted_steps += 1
        if self.exhausted_fallback == "hold-last":
            return sequence[-1].copy(), SOURCE_EXHAUSTED
        return zero, SOURCE_EXHAUSTED
