"""The true fleet plant of chapter 3: M vehicles (3.1), their disturbances, the actuator saturation.

Pure and transport-free (`rrmpc.plant.node` or a test wraps it). Per step k:

    x_i(k+1) = f_i(x_i(k), sat_i(u_i(k))) + [0, w_i(k)],   w_i(k) = a_i sin(omega_i k + phase_i)

The actuator saturates the torque, |T_i| <= torque_limit (equivalently |u_i| <= u_max);
every saturation is counted per agent. State-constraint violations (|s| > 1.5 or
|v| > 1.5) are counted per agent on every new state x(k+1), k >= 0 (x(0) is given, and
the thesis's x_3(0), x_4(0) have ||x|| > 1.5 but are inside the box).

Thesis setup (section 3.5.1): `thesis_disturbances()`, `THESIS_INITIAL_STATES`,
`THESIS_NEIGHBOURS` (N_1 = {3}, N_2 = {1}, N_3 = {1}, N_4 = {2}, 1-based),
`THESIS_COUPLING_WEIGHT` (Q_ji = 0.022 I).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from rrmpc.models.fleet import NX, THESIS_VEHICLES, VehicleParams, vehicle_step


@dataclass(frozen=True)
class Disturbance:
    """w(k) = amplitude sin(omega k + phase), added to the velocity (k is the step index)."""

    amplitude: float = 0.0
    omega: float = 0.0  # rad per step
    phase: float = 0.0  # rad

    def __call__(self, k: int) -> float:
        return float(self.amplitude * math.sin(self.omega * k + self.phase))


THESIS_INITIAL_STATES: tuple[tuple[float, float], ...] = ((-0.95, -0.3), (-1.4, 0.1), (-1.1, -1.2), (-1.0, -1.3))
THESIS_NEIGHBOURS: dict[int, tuple[int, ...]] = {1: (3,), 2: (1,), 3: (1,), 4: (2,)}  # N_i, 1-based ids
THESIS_COUPLING_WEIGHT = 0.022  # Q_ji = 0.022 I
THESIS_DISTURBANCE_AMPLITUDE = 0.0015


def thesis_disturbances() -> tuple[Disturbance, ...]:
    """w1 = a sin(pi k/15), w2 = a cos(pi k/10), w3 = a cos(pi k/5), w4 = a cos(pi k/5 - pi/4); cos(z) = sin(z + pi/2)."""
    a = THESIS_DISTURBANCE_AMPLITUDE
    h = math.pi / 2.0
    return (
        Disturbance(a, math.pi / 15.0, 0.0),
        Disturbance(a, math.pi / 10.0, h),
        Disturbance(a, math.pi / 5.0, h),
        Disturbance(a, math.pi / 5.0, h - math.pi / 4.0),
    )


class FleetPlant:
    """M vehicles with additive velocity disturbances and torque saturation at the actuators."""

    def __init__(
        self,
        params: Sequence[VehicleParams],
        initial_states: Sequence[Sequence[float]] | np.ndarray,
        disturbances: Sequence[Disturbance | tuple[float, float, float]] | None = None,
    ) -> None:
        self.params = tuple(params)
        m = len(self.params)
        x0 = np.array(initial_states, dtype=float)
        if x0.shape != (m, NX):
            raise ValueError(f"initial_states must have shape ({m}, {NX}), got {x0.shape}")
        if not np.all(np.isfinite(x0)):
            raise ValueError("initial_states must be finite")
        if disturbances is None:
            dist = tuple(Disturbance() for _ in range(m))
        else:
            dist = tuple(d if isinstance(d, Disturbance) else Disturbance(*map(float, d)) for d in disturbances)
        if len(dist) != m:
            raise ValueError(f"need {m} disturbances, got {len(dist)}")
        self.disturbances = dist
        self.x = x0
        self.k = 0
        self.input_saturations = np.zeros(m, dtype=int)  # steps whose commanded |T| exceeded the limit
        self.state_violations = np.zeros(m, dtype=int)  # new states x(k+1) outside the box

    @classmethod
    def thesis(cls) -> FleetPlant:
        return cls(THESIS_VEHICLES, THESIS_INITIAL_STATES, thesis_disturbances())

    @property
    def n_agents(self) -> int:
        return len(self.params)

    def measure(self) -> np.ndarray:
        """x(k), shape (M, 2), a copy."""
        return self.x.copy()

    def disturbance(self, k: int) -> np.ndarray:
        return np.array([d(k) for d in self.disturbances])

    def step(self, u: Sequence[float] | np.ndarray) -> np.ndarray:
        """Apply u(k) (shape (M,), u = T/(M R)), saturated at each actuator; return x(k+1), (M, 2).

        A non-finite command is treated as 0 (and counted as a saturation): the actuator
        never applies garbage.
        """
        u = np.array(u, dtype=float).reshape(-1)
        if u.shape != (self.n_agents,):
            raise ValueError(f"u must have shape ({self.n_agents},), got {u.shape}")
        x_next = np.empty_like(self.x)
        for i, p in enumerate(self.params):
            ui = u[i]
            umax = p.input_limit
            if not np.isfinite(ui):
                ui, sat = 0.0, True
            else:
                # exact comparison in torque units, with 1e-9 N m of numerical slack
                sat = abs(ui) * p.mass_kg * p.tire_radius_m > p.torque_limit_nm + 1e-9
                ui = float(np.clip(ui, -umax, umax))
            self.input_saturations[i] += int(sat)
            x_next[i] = vehicle_step(self.x[i], ui, p, self.disturbances[i](self.k))
            if abs(x_next[i, 0]) > p.position_limit_m or abs(x_next[i, 1]) > p.velocity_limit_mps:
                self.state_violations[i] += 1
        self.x = x_next
        self.k += 1
        return self.x.copy()


__all__ = [
    "Disturbance",
    "FleetPlant",
    "THESIS_COUPLING_WEIGHT",
    "THESIS_DISTURBANCE_AMPLITUDE",
    "THESIS_INITIAL_STATES",
    "THESIS_NEIGHBOURS",
    "thesis_disturbances",
]
