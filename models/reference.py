"""Reference trajectories of section 2.4.2 and the reference body velocities (2.6)-(2.8).

A reference is a planar path (x_r(t), y_r(t)) with analytic derivatives up to third
order. The reference vehicle flies tangent to it, so (2.6)-(2.8) give

    psi_r = atan2(y_r', x_r')                                    (2.6)
    u_r   = sqrt(x_r'^2 + y_r'^2),  v_r = 0                        (2.7), (2.8)
    r_r   = (x_r' y_r'' - y_r' x_r'') / (x_r'^2 + y_r'^2)          (2.7), corrected
    u_r'  = (x_r' x_r'' + y_r' y_r'') / u_r,  v_r' = 0
    r_r'  = d/dt of r_r, from the third derivatives.

(2.7) as printed has r_r = -y_r'/(x_r'^2 + y_r'^2), which is not the derivative of
(2.6); docs/contracts.md section 6 records the correction used here.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

REFERENCE_FIELDS = ("x_r", "y_r", "psi_r", "u_r", "v_r", "r_r", "du_r", "dv_r", "dr_r")


@dataclass(frozen=True)
class SineReference:
    """x_r = speed t, y_r = amplitude sin(t / time_constant)  (section 2.4.2)."""

    speed_mps: float = 5.0
    amplitude_m: float = 1.0
    time_constant_s: float = 18.0

    def derivatives(self, t: np.ndarray) -> tuple[np.ndarray, ...]:
        """(x, x', x'', x''', y, y', y'', y''') at times t."""
        t = np.asarray(t, dtype=float)
        a, c = self.amplitude_m, self.time_constant_s
        s, co = np.sin(t / c), np.cos(t / c)
        zero = np.zeros_like(t)
        return (
            self.speed_mps * t,
            zero + self.speed_mps,
            zero,
            zero,
            a * s,
            a / c * co,
            -a / c**2 * s,
            -a / c**3 * co,
        )

    def heading(self, t: np.ndarray, dx: np.ndarray, dy: np.ndarray) -> np.ndarray:
        """psi_r (2.6); x_r' = speed > 0 keeps it inside (-pi/2, pi/2), so no wrapping."""
        return np.arctan2(dy, dx)


@dataclass(frozen=True)
class CircleReference:
    """A circle of radius R flown at constant speed, starting at the origin heading +x:
    x_r = R sin(w t), y_r = R (1 - cos(w t)), w = speed / R (counter-clockwise)."""

    radius_m: float = 20.0
    speed_mps: float = 2.0

    def derivatives(self, t: np.ndarray) -> tuple[np.ndarray, ...]:
        t = np.asarray(t, dtype=float)
        R = self.radius_m
        w = self.speed_mps / R
        s, co = np.sin(w * t), np.cos(w * t)
        return (
            R * s,
            R * w * co,
            -R * w**2 * s,
            -R * w**3 * co,
            R * (1.0 - co),
            R * w * s,
            R * w**2 * co,
            -R * w**3 * s,
        )

    def heading(self, t: np.ndarray, dx: np.ndarray, dy: np.ndarray) -> np.ndarray:
        """psi_r = w t: atan2 of (2.6), unwrapped so that psi_r is continuous in time."""
        return (self.speed_mps / self.radius_m) * np.asarray(t, dtype=float)


Reference = SineReference | CircleReference


def reference_states(ref: Reference, t: np.ndarray) -> dict[str, np.ndarray]:
    """Evaluate every reference quantity of REFERENCE_FIELDS at the times t (vectorised).

    psi_r is continuous in t (never wrapped), so differences along a horizon are exact.
    """
    t = np.asarray(t, dtype=float)
    x, dx, ddx, dddx, y, dy, ddy, dddy = ref.derivatives(t)
    s2 = dx**2 + dy**2
    if np.any(s2 <= 0.0):
        raise ValueError("reference speed must be positive everywhere (psi_r undefined)")
    speed = np.sqrt(s2)
    cross = dx * ddy - dy * ddx  # x' y'' - y' x''
    dot = dx * ddx + dy * ddy  # x' x'' + y' y''
    dcross = dx * dddy - dy * dddx  # d/dt (x' y'' - y' x'')
    zero = np.zeros_like(speed)
    return {
        "x_r": x,
        "y_r": y,
        "psi_r": ref.heading(t, dx, dy),
        "u_r": speed,
        "v_r": zero,
        "r_r": cross / s2,
        "du_r": dot / speed,
        "dv_r": zero,
        "dr_r": (dcross * s2 - cross * 2.0 * dot) / s2**2,
    }


def reference_matrix(ref: Reference, t: np.ndarray) -> np.ndarray:
    """REFERENCE_FIELDS stacked as rows: shape (9, len(t)), the NLP parameter layout."""
    values = reference_states(ref, np.atleast_1d(t))
    return np.vstack([values[name] for name in REFERENCE_FIELDS])
