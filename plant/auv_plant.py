"""The true AUV (section 2.2.1 and 2.4.1): continuous-time physics, disturbances, saturation.

Pure core of the plant role: no transport. `rrmpc.plant.node` wraps it with Zenoh.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from rrmpc.models.auv import NF, NX, AuvParams, integrate_zoh


@dataclass(frozen=True)
class SineDisturbance:
    """w(t) = amplitude sin(omega t + phase), in m/s^2 on the surge or sway acceleration."""

    amplitude: float = 0.0
    omega: float = 0.0
    phase: float = 0.0

    def __call__(self, t: float) -> float:
        return self.amplitude * float(np.sin(self.omega * t + self.phase))


# Section 2.4.1: w_x = sin(t/20 + pi/4)/800, w_y = cos(t/25)/1000 = sin(t/25 + pi/2)/1000.
THESIS_WX = SineDisturbance(amplitude=1.0 / 800.0, omega=1.0 / 20.0, phase=np.pi / 4.0)
THESIS_WY = SineDisturbance(amplitude=1.0 / 1000.0, omega=1.0 / 25.0, phase=np.pi / 2.0)


@dataclass(frozen=True)
class AuvPlantConfig:
    params: AuvParams = field(default_factory=AuvParams)
    sample_period_s: float = 0.1  # delta
    substeps: int = 20  # RK4 substeps inside each delta
    disturbance_x: SineDisturbance = THESIS_WX
    disturbance_y: SineDisturbance = THESIS_WY


def saturate(F: np.ndarray, p: AuvParams) -> tuple[np.ndarray, bool]:
    """Clip the commanded torque to its bounds (2.19); report whether it had to."""
    lo, hi = p.force_bounds
    clipped = np.clip(F, lo, hi)
    return clipped, bool(np.any(clipped != F))


class AuvPlant:
    """The true vehicle: state x(k) at t_k = k delta, stepped under zero-order-hold torque."""

    def __init__(self, config: AuvPlantConfig, initial_state: np.ndarray) -> None:
        x0 = np.asarray(initial_state, dtype=float)
        if x0.shape != (NX,) or not np.all(np.isfinite(x0)):
            raise ValueError(f"initial_state must be {NX} finite numbers, got {initial_state!r}")
        self.config = config
        self.k = 0
        self.x = x0.copy()

    @property
    def t(self) -> float:
        return self.k * self.config.sample_period_s

    def disturbance(self, t: float) -> tuple[float, float]:
        return self.config.disturbance_x(t), self.config.disturbance_y(t)

    def measure(self) -> np.ndarray:
        """The sensor: the full state (the thesis assumes exact state measurement)."""
        return self.x.copy()

    def step(self, F_applied: np.ndarray) -> np.ndarray:
        """Integrate (2.1)-(2.4) with disturbances over [t_k, t_k + delta) holding F."""
        F = np.asarray(F_applied, dtype=float)
        if F.shape != (NF,):
            raise ValueError(f"torque must have shape ({NF},), got {F.shape}")
        c = self.config
        self.x = integrate_zoh(self.x, F, self.t, c.sample_period_s, c.substeps, c.params, self.disturbance)
        self.k += 1
        return self.measure()
