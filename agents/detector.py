r"""Model-based residual detector of false measurements (a lying sensor whose key is compromised).

With packet MACs, a measurement rewritten or replayed by the network fails its MAC and is
a loss. A compromised sender can sign anything, so the controller checks what it receives
against its own model. At step k it predicts the measurement from the last accepted one,
:math:`y(k_a)`, and the inputs it believes were applied since (its own sequences, mirrored
as the actuator buffer applies them):

.. math::

    \hat x(j+1) = f(\hat x(j), u(j)), \quad \hat x(k_a) = y(k_a), \quad j = k_a .. k-1,

with :math:`f` the nominal model: the AUV's (2.1)-(2.5) integrated over :math:`\delta`
(``rrmpc.models.auv.integrate_zoh`` without disturbance), a vehicle's (3.3)
(``rrmpc.models.fleet.vehicle_step`` with :math:`w = 0`). At the last step every input the
actuator may have applied (the first row of the sequence sent at k-1, or a buffered row of
an earlier one when that packet was lost, or zero) is tried, and the smallest statistic
counts. The residual :math:`r = y(k) - \hat x(k)` gives the chi-square statistic

.. math::

    g(k) = \sum_i r_i^2 / \sigma_i^2(n), \qquad n = k - k_a,

and the measurement is rejected (an alarm, then treated exactly as a lost packet: the
controller sends nothing and the actuator's buffer acts) iff :math:`g(k) > \chi^2_{d,1-\alpha}`,
d the state dimension and :math:`\alpha` the stated false-alarm rate.

Residual covariance, from the disturbance bounds (stated, not fitted). Each disturbance
channel c is bounded, :math:`|w_c| \le a_c` (AUV: :math:`a_x, a_y` on the surge and sway
accelerations of (2.4); vehicle i: :math:`\rho_i` on the velocity of (3.1)). The detector
runs the same prediction with :math:`w = m a_c e_c` held constant over the n open-loop
steps (m the margin, default 2) and takes the box

.. math::

    b_i(n) = \sum_c |\hat x_i(k; w = m a_c e_c) - \hat x_i(k; w = 0)|,

which contains the effect of every disturbance within the bounds that is (nearly)
constant over the prediction -- the thesis's disturbances are slow sines -- with the
nonlinear couplings included (for the AUV the disturbance reaches psi and r through the
Munk moment (M_u - M_v) u v, and the open-loop yaw is unstable, so b grows fast with n).
A uniform distribution on the box has variance :math:`b_i^2/3`, hence
:math:`\sigma_i(n) = \max(b_i(n)/\sqrt{3}, \sigma_{min})`. A residual inside its box has
:math:`g \le 3d`; with :math:`3d < \chi^2_{d,1-\alpha}` (d = 6: :math:`\alpha \le 3\cdot10^{-3}`;
d = 2: :math:`\alpha \le 0.05`) a clean run has no false alarm at all while the bounds
hold; under the Gaussian reading of the same covariance the rate is :math:`\alpha`.
Calibration (clean in-process runs of the built-in scenarios, alpha = 1e-3): the largest
statistic is 3.98 on auv-nominal (600 steps; threshold 22.46) and 0.75 on fleet-thesis
(threshold 13.82): no false alarm.

Prediction instead of loss. After ``max_open_loop`` steps without an accepted measurement
(the length N of the sequence the actuator buffers, beyond which it runs out) an alarm
hands the controller its prediction :math:`\hat x(k)` instead of nothing, so fresh
sequences keep the actuator fed; the reference stays the last accepted measurement, so
the genuine measurements after an attack match the prediction and are accepted at once.

Limits. While measurements are rejected the prediction runs open loop and the box grows;
a constant bias smaller than b(n) is eventually accepted, the detector then follows the
attacker, and when the attack stops the genuine measurements raise alarms until it
re-locks (counted as false alarms in the metrics).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = [
    "chi2_quantile",
    "chi2_sf",
    "InputLog",
    "Verdict",
    "ResidualDetector",
    "auv_detector",
    "vehicle_detector",
    "auv_detector_from_scenario",
    "vehicle_detector_from_scenario",
]

Predict = Callable[[np.ndarray, np.ndarray, int, np.ndarray], np.ndarray]


# ----------------------------------------------------------------------------- chi-square
def _gammainc_lower_reg(a: float, x: float) -> float:
    """P(a, x), the regularized lower incomplete gamma function (series / continued fraction)."""
    if x <= 0.0:
        return 0.0
    lg = math.lgamma(a)
    if x < a + 1.0:
        term = total = 1.0 / a
        n = a
        for _ in range(10_000):
            n += 1.0
            term *= x / n
            total += term
            if abs(term) < abs(total) * 1e-15:
                break
        return total * math.exp(-x + a * math.log(x) - lg)
    # Lentz's continued fraction for Q(a, x)
    tiny = 1e-300
    b = x + 1.0 - a
    c = 1.0 / tiny
    d = 1.0 / b
    h = d
    for i in range(1, 10_000):
        an = -i * (i - a)
        b += 2.0
        d = an * d + b
        d = tiny if abs(d) < tiny else d
        c = b + an / c
        c = tiny if abs(c) < tiny else c
        d = 1.0 / d
        delta = d * c
        h *= delta
        if abs(delta - 1.0) < 1e-15:
            break
    return 1.0 - math.exp(-x + a * math.log(x) - lg) * h


def chi2_sf(x: float, dof: int) -> float:
    """P(X > x) for X chi-square with ``dof`` degrees of freedom.

    Parameters
    ----------
    x : float
        The value.
    dof : int
        Degrees of freedom (>= 1).

    Returns
    -------
    float
        The survival function.
    """
    return 1.0 - _gammainc_lower_reg(dof / 2.0, x / 2.0)


def chi2_quantile(p: float, dof: int) -> float:
    """The x with P(X <= x) = p for X chi-square with ``dof`` degrees of freedom (bisection).

    Parameters
    ----------
    p : float
        Probability in (0, 1), e.g. 1 - alpha.
    dof : int
        Degrees of freedom (>= 1).

    Returns
    -------
    float
        The quantile (relative accuracy 1e-12).
    """
    if not 0.0 < p < 1.0 or dof < 1:
        raise ValueError(f"need 0 < p < 1 and dof >= 1, got p={p}, dof={dof}")
    lo, hi = 0.0, max(1.0, 2.0 * dof)
    while 1.0 - chi2_sf(hi, dof) < p:
        hi *= 2.0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if 1.0 - chi2_sf(mid, dof) < p:
            lo = mid
        else:
            hi = mid
        if hi - lo <= 1e-12 * hi:
            break
    return 0.5 * (lo + hi)


# ----------------------------------------------------------------------------- inputs
class InputLog:
    """The controller's own sequences, replayed as the actuator buffer would apply them.

    Parameters
    ----------
    n_inputs : int
        Width of one input row.
    buffered : bool
        The actuator keeps the sequence (2.25) (False: method ``standard``, zero under DoS).
    exhausted : str
        "hold-last" or "zero": the buffer's fallback past the end of a sequence.
    """

    def __init__(self, n_inputs: int, buffered: bool = True, exhausted: str = "hold-last") -> None:
        self.n, self.buffered, self.exhausted = n_inputs, buffered, exhausted
        self.sent: dict[int, np.ndarray] = {}

    def record(self, k: int, sequence: np.ndarray) -> None:
        """The controller sent ``sequence`` (rows = steps k, k+1, ...) at step k."""
        self.sent[int(k)] = np.asarray(sequence, dtype=float).reshape(-1, self.n)
        for old in [t for t in self.sent if t < k - 64]:
            del self.sent[old]

    def _row(self, t: int, j: int) -> np.ndarray:
        seq = self.sent[t]
        age = j - t
        if age == 0:
            return seq[0]
        if not self.buffered:
            return np.zeros(self.n)
        if age < seq.shape[0]:
            return seq[age]
        return seq[-1] if self.exhausted == "hold-last" else np.zeros(self.n)

    def belief(self, j: int) -> np.ndarray:
        """The input at step j if every sequence sent arrived: the newest one sent at or before j."""
        ts = [t for t in self.sent if t <= j]
        return self._row(max(ts), j) if ts else np.zeros(self.n)

    def candidates(self, j: int) -> list[np.ndarray]:
        """Every input the actuator may have applied at step j (whichever packets were lost):
        the row (or the fallback) of each of the last 32 sequences sent, and zero."""
        ts = sorted((t for t in self.sent if t <= j), reverse=True)[:32]
        out = [self._row(t, j) for t in ts]
        out.append(np.zeros(self.n))
        unique: list[np.ndarray] = []
        for u in out:
            if not any(np.array_equal(u, v) for v in unique):
                unique.append(u)
        return unique


# ----------------------------------------------------------------------------- detector
@dataclass(frozen=True)
class Verdict:
    """The detector's decision on one measurement.

    Attributes
    ----------
    k : int
        The step.
    alarm : bool
        True: the measurement is rejected (treated as lost).
    statistic : float
        g(k) (nan for the first measurement, which is accepted).
    threshold : float
        chi^2_{d, 1-alpha}.
    steps_open_loop : int
        n = k - k_a.
    forced : bool
        An alarm at n >= max_open_loop: the controller uses its prediction `substitute`
        instead (the actuator's sequence would run out otherwise).
    substitute : numpy.ndarray or None
        The predicted state x-hat(k) a forced verdict hands to the controller.
    """

    k: int
    alarm: bool
    statistic: float
    threshold: float
    steps_open_loop: int
    forced: bool = False
    substitute: np.ndarray | None = None

    @property
    def used(self) -> bool:
        """The controller gets a state at k: the measurement (no alarm) or its prediction (forced)."""
        return not self.alarm or self.forced


class ResidualDetector:
    """The chi-square residual test of the module docstring.

    Parameters
    ----------
    predict : callable
        ``predict(x, u, j, w) -> x(j+1)``: the model's one step with a constant disturbance
        vector ``w`` (zeros: the nominal model).
    bounds : sequence of float
        a: the bound of each disturbance channel, ``|w_c| <= a_c``.
    inputs : InputLog
        The controller's sequences.
    false_alarm_rate : float
        alpha in (0, 1).
    margin : float
        Factor (>= 1) on the bounds.
    sigma_min : float
        Floor of every sigma_i.
    max_open_loop : int or None
        After this many steps without an accepted measurement (the length N of the
        actuator's sequence, beyond which the buffer runs out) an alarm hands the controller
        its prediction x-hat(k) instead of nothing; None: never.
    """

    def __init__(self, predict: Predict, bounds: Sequence[float], inputs: InputLog, false_alarm_rate: float,
                 margin: float = 2.0, sigma_min: float = 1e-9, max_open_loop: int | None = None) -> None:
        self.predict, self.inputs = predict, inputs
        self.max_open_loop = max_open_loop
        self.bounds = np.abs(np.asarray(bounds, dtype=float)).reshape(-1)
        self.alpha, self.margin, self.sigma_min = float(false_alarm_rate), float(margin), float(sigma_min)
        self.y_acc: np.ndarray | None = None
        self.k_acc = -1
        self.alarms = 0
        self.checked = 0
        self.dof = 0
        self.threshold = math.nan

    def _chain(self, k: int, w: np.ndarray) -> np.ndarray:
        """x(k-1) predicted from the last accepted measurement with the believed inputs and disturbance w."""
        assert self.y_acc is not None
        x = self.y_acc
        for j in range(self.k_acc, k - 1):
            x = self.predict(x, self.inputs.belief(j), j, w)
        return x

    def sigma(self, k: int) -> np.ndarray:
        """sigma_i(n) at step k: the residual box of the bounded disturbance, / sqrt(3), floored.

        b = sum_c |x(k; w = margin a_c e_c) - x(k; w = 0)| over the disturbance channels c, each
        held constant over the n = k - k_a open-loop steps (the nonlinear couplings included).
        """
        zero = np.zeros(self.bounds.size)
        x0 = self.predict(self._chain(k, zero), self.inputs.belief(k - 1), k - 1, zero)
        b = np.zeros_like(x0)
        for c, a in enumerate(self.bounds):
            w = zero.copy()
            w[c] = self.margin * a
            b = b + np.abs(self.predict(self._chain(k, w), self.inputs.belief(k - 1), k - 1, w) - x0)
        return np.maximum(b / math.sqrt(3.0), self.sigma_min)

    def statistic(self, k: int, y: np.ndarray) -> float:
        """g(k) of measurement ``y`` at step ``k`` (the last accepted one must be older)."""
        assert self.y_acc is not None and k > self.k_acc
        zero = np.zeros(self.bounds.size)
        x = self._chain(k, zero)
        s2 = self.sigma(k) ** 2
        return min(float(np.sum((y - self.predict(x, u, k - 1, zero)) ** 2 / s2))
                   for u in self.inputs.candidates(k - 1))

    def check(self, k: int, y: np.ndarray) -> Verdict:
        """Test measurement ``y`` of step ``k``; accepted ones become the new reference.

        Parameters
        ----------
        k : int
            The measurement's step.
        y : numpy.ndarray
            The measured state.

        Returns
        -------
        Verdict
            ``alarm`` True means: treat the measurement as lost.
        """
        y = np.asarray(y, dtype=float)
        if not self.dof:
            self.dof = int(y.size)
            self.threshold = chi2_quantile(1.0 - self.alpha, self.dof)
        self.checked += 1
        if self.y_acc is None or k <= self.k_acc:
            self.y_acc, self.k_acc = y.copy(), int(k)  # the first packet (Remark 2: k = 0 is clean)
            return Verdict(int(k), False, math.nan, self.threshold, 0)
        n = int(k) - self.k_acc
        g = self.statistic(int(k), y)
        alarm = not (g <= self.threshold)  # nan counts as an alarm
        forced = alarm and self.max_open_loop is not None and n >= self.max_open_loop
        substitute = None
        if alarm:
            self.alarms += 1
            if forced:
                zero = np.zeros(self.bounds.size)
                substitute = self.predict(self._chain(int(k), zero), self.inputs.belief(int(k) - 1), int(k) - 1, zero)
        else:
            self.y_acc, self.k_acc = y.copy(), int(k)
        return Verdict(int(k), alarm, g, self.threshold, n, forced, substitute)


# ----------------------------------------------------------------------------- builders
def auv_detector(auv: Any, buffered: bool, false_alarm_rate: float, margin: float = 2.0,
                 sigma_min: float = 1e-9) -> ResidualDetector:
    """The detector of the AUV controller for a typed ``[auv]`` config (`rrmpc.scenario.AuvConfig`).

    Parameters
    ----------
    auv : AuvConfig
        The AUV section (sample period, plant substeps, disturbance bounds a_x, a_y).
    buffered : bool
        The actuator buffers the torque sequence (the method's ``actuator`` axis is ``buffer``).
    false_alarm_rate : float
        alpha.
    margin : float
        Factor on the disturbance bounds.
    sigma_min : float
        Floor of every sigma_i.

    Returns
    -------
    ResidualDetector
        With the model (2.1)-(2.5) integrated as the plant does (same substeps).
    """
    from rrmpc.models.auv import NF, AuvParams, integrate_zoh

    p = AuvParams()
    dt, sub = float(auv.sample_period_s), int(auv.plant_substeps)

    lo, hi = p.force_bounds

    def predict(x: np.ndarray, u: np.ndarray, j: int, w: np.ndarray) -> np.ndarray:
        dist = None if not np.any(w) else (lambda _t: (float(w[0]), float(w[1])))
        applied = np.clip(np.asarray(u, dtype=float), lo, hi)  # the actuator saturates as (2.19) says
        return np.asarray(integrate_zoh(np.asarray(x, dtype=float), applied, j * dt, dt, sub, p, dist))

    bounds = (auv.disturbance.x.amplitude_mps2, auv.disturbance.y.amplitude_mps2)
    inputs = InputLog(NF, buffered=buffered, exhausted=auv.buffer_exhausted)
    return ResidualDetector(predict, bounds, inputs, false_alarm_rate, margin, sigma_min,
                            max_open_loop=int(auv.mpc.horizon_steps))


def vehicle_detector(params: Any, rho: float, buffered: bool, false_alarm_rate: float, margin: float = 2.0,
                     sigma_min: float = 1e-9, max_open_loop: int | None = None) -> ResidualDetector:
    """The detector of vehicle i's controller (inputs logged as torques, as sent on veh/i/ca).

    Parameters
    ----------
    params : VehicleParams
        Vehicle i (T_c, M, R, C, torque limit).
    rho : float
        The disturbance bound |w_i| <= rho (m/s per step).
    buffered : bool
        The actuator buffers the torque sequence (the method's ``actuator`` axis is ``buffer``).
    false_alarm_rate : float
        alpha.
    margin, sigma_min : float
        As for `auv_detector`.
    max_open_loop : int or None
        As for `ResidualDetector` (the fleet builder passes N_p).

    Returns
    -------
    ResidualDetector
        With the model (3.1) (w = 0: (3.3)) and the actuator's saturation u = clip(T)/(M R).
    """
    from rrmpc.models.fleet import vehicle_step

    mr = params.mass_kg * params.tire_radius_m
    lim = params.torque_limit_nm

    def predict(x: np.ndarray, T: np.ndarray, j: int, w: np.ndarray) -> np.ndarray:
        u = float(np.clip(float(np.asarray(T).reshape(-1)[0]), -lim, lim)) / mr
        return np.asarray(vehicle_step(np.asarray(x, dtype=float), u, params, float(w[0])))

    inputs = InputLog(1, buffered=buffered)
    return ResidualDetector(predict, (rho,), inputs, false_alarm_rate, margin, sigma_min, max_open_loop)


def detector_counts(verdicts: Sequence[Verdict]) -> dict[str, int]:
    """``{"checked", "alarms"}`` of a list of verdicts."""
    return {"checked": len(verdicts), "alarms": sum(v.alarm for v in verdicts)}


def auv_detector_from_scenario(scn: Any) -> ResidualDetector | None:
    """The AUV controller's detector of a `rrmpc.scenario.Scenario`, or None when ``[detection]`` is off."""
    det = scn.detection
    if not det.residual:
        return None
    return auv_detector(scn.auv_config, scn.composition["actuator"] == "buffer", det.false_alarm_rate, det.margin)


def vehicle_detector_from_scenario(scn: Any, agent: int) -> ResidualDetector | None:
    """Vehicle ``agent``'s (1-based) detector of a fleet `Scenario`, or None when ``[detection]`` is off."""
    det = scn.detection
    if not det.residual:
        return None
    from rrmpc.models.fleet import vehicle_params

    fleet = scn.fleet_config
    params = vehicle_params(fleet)[agent - 1]
    rho = fleet.vehicles[agent - 1].disturbance.amplitude_mps
    return vehicle_detector(params, rho, scn.composition["actuator"] == "buffer", det.false_alarm_rate, det.margin,
                            max_open_loop=int(fleet.horizon_steps))
