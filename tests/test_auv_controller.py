"""Closed loop in one process: AuvPlant (truth, thesis disturbances) + ActuatorBuffer + AuvController.

Reference numbers (300 steps = 30 s of the thesis scenario, sine reference, thesis x(0)):
see docs/auv_controller.md for the 600-step measurements.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from rrmpc.agents.auv_controller import AuvController, ControlOutput
from rrmpc.agents.auv_mpc import AuvMpcConfig
from rrmpc.models.auv import AuvParams
from rrmpc.models.reference import SineReference, reference_matrix
from rrmpc.plant.actuator_buffer import ActuatorBuffer
from rrmpc.plant.auv_plant import AuvPlant, AuvPlantConfig, saturate

X0 = np.array([-0.1, 0.1, 0.0349, 5.0, np.cos(np.pi / 18.0), 0.0])
STEPS = 300
# C-A DoS: explicit (start, length) bursts, <= 8 steps each, >= 1 free step between; 100/300 steps.
ATTACKS = [
    (10, 4), (16, 8), (30, 3), (36, 6), (50, 8), (60, 2), (66, 5), (80, 8), (92, 1), (95, 7),
    (110, 3), (120, 8), (131, 2), (140, 6), (150, 4), (160, 8), (175, 5), (190, 2), (200, 6),
    (230, 4),
]
ROOT = Path(__file__).resolve().parents[1]


def attacked_mask(steps: int) -> np.ndarray:
    mask = np.zeros(steps, dtype=bool)
    for start, length in ATTACKS:
        mask[start : start + length] = True
    return mask


def closed_loop(config: AuvMpcConfig, buffer_mode: str, attacked: np.ndarray, steps: int = STEPS) -> dict:
    params = AuvParams()
    ref = SineReference()
    ctrl = AuvController(config, params, ref)
    plant = AuvPlant(AuvPlantConfig(params=params), X0)
    buf = ActuatorBuffer(mode=buffer_mode)
    xs, commanded_violations, statuses = [], 0, []
    for k in range(steps):
        x = plant.measure()
        out = ctrl.step(k, x)
        assert isinstance(out, ControlOutput)
        statuses.append(out.status)
        if not attacked[k]:
            buf.receive(k, out.torque_sequence)
        F, _ = buf.command(k)
        F_applied, saturated = saturate(F, params)
        commanded_violations += int(saturated)
        xs.append(x)
        plant.step(F_applied)
    xs = np.array(xs)
    R = reference_matrix(ref, np.arange(steps) * config.sample_period_s)
    err = np.hypot(xs[:, 0] - R[0], xs[:, 1] - R[1])
    return {
        "rmse": float(np.sqrt(np.mean(err**2))),
        "max": float(err.max()),
        "violations": commanded_violations,
        "infeasible": ctrl.infeasible_solves,
        "statuses": statuses,
    }


def test_attack_schedule_shape() -> None:
    mask = attacked_mask(STEPS)
    assert 0.3 <= mask.mean() <= 0.36
    for (s0, l0), (s1, _) in zip(ATTACKS, ATTACKS[1:]):
        assert 1 <= l0 <= 8 and s1 >= s0 + l0 + 1


def test_output_contract_and_missing_measurement() -> None:
    cfg = AuvMpcConfig()
    ctrl = AuvController(cfg, AuvParams(), SineReference())
    assert ctrl.step(0, None) is None
    out = ctrl.step(0, X0)
    assert out is not None and out.k == 0 and out.status == "optimal" and not out.hard_infeasible
    N = cfg.horizon_steps
    assert out.torque_sequence.shape == (N, 3) and out.torque_sequence.dtype == np.float64
    assert out.predicted_states.shape == (N + 1, 6) and out.predicted_errors.shape == (N + 1, 6)
    assert np.allclose(out.predicted_states[0], X0)
    lo, hi = AuvParams().force_bounds
    assert np.all(out.torque_sequence >= lo) and np.all(out.torque_sequence <= hi)
    assert out.iterations > 0 and np.isfinite(out.cost) and out.solve_time_s > 0
    # a gap in measurements (S-C DoS): the next solve still works, warm start shifted by 3
    assert ctrl.step(1, None) is None and ctrl.step(2, None) is None
    out3 = ctrl.step(3, X0 + np.array([0.5 * 3 * 0.1 * 10, 0, 0, 0, 0, 0]))
    assert out3 is not None and out3.k == 3
    assert ctrl.step(4, np.full(6, np.nan)) is None and ctrl.rejected_measurements == 1


def test_heading_alignment_ignores_2pi() -> None:
    """A measured yaw off by 2 pi gives the same torques (align_heading before the error)."""
    a = AuvController(AuvMpcConfig(), AuvParams(), SineReference()).step(0, X0)
    x = X0.copy()
    x[2] += 2.0 * np.pi
    b = AuvController(AuvMpcConfig(), AuvParams(), SineReference()).step(0, x)
    assert a is not None and b is not None
    np.testing.assert_allclose(a.torque_sequence, b.torque_sequence, atol=1e-6)


def test_infeasible_falls_back_never_crashes() -> None:
    """Far off the reference the hard NLP is infeasible; the soft NLP is used and counted."""
    ctrl = AuvController(AuvMpcConfig(), AuvParams(), SineReference())
    x = np.array([-5.0, 3.0, 1.0, 0.0, 0.0, 0.0])
    out = ctrl.step(0, x)
    assert out is not None and out.hard_infeasible and out.status == "soft"
    assert ctrl.infeasible_solves == 1
    lo, hi = AuvParams().force_bounds
    assert np.all(out.torque_sequence >= lo) and np.all(out.torque_sequence <= hi)


def test_shifted_and_zero_fallbacks(monkeypatch: pytest.MonkeyPatch) -> None:
    """Both NLPs failing: zeros at the first step, then the shifted previous sequence."""
    ctrl = AuvController(AuvMpcConfig(), AuvParams(), SineReference())
    mpc = ctrl.mpc
    real_run = mpc._run
    fail = {"on": True}

    def run(nlp, *args):
        if fail["on"]:
            return False, "forced failure", 0, None, None, None, float("nan")
        return real_run(nlp, *args)

    monkeypatch.setattr(mpc, "_run", run)
    out0 = ctrl.step(0, X0)
    assert out0 is not None and out0.status == "zero" and np.all(out0.torque_sequence == 0.0)
    fail["on"] = False
    out1 = ctrl.step(1, X0)
    assert out1 is not None and out1.status == "optimal"
    fail["on"] = True
    out3 = ctrl.step(3, X0)
    assert out3 is not None and out3.status == "shifted"
    expected = out1.torque_sequence[np.minimum(np.arange(8) + 2, 7)]
    np.testing.assert_array_equal(out3.torque_sequence, expected)
    assert ctrl.infeasible_solves == 2 and ctrl.status_counts["shifted"] == 1


_DETERMINISM_SNIPPET = """
import hashlib, numpy as np
from rrmpc.agents.auv_controller import AuvController
from rrmpc.agents.auv_mpc import AuvMpcConfig
from rrmpc.models.auv import AuvParams
from rrmpc.models.reference import SineReference
from rrmpc.plant.auv_plant import AuvPlant, AuvPlantConfig, saturate
ctrl = AuvController(AuvMpcConfig(formulation={form!r}), AuvParams(), SineReference())
plant = AuvPlant(AuvPlantConfig(), np.array([-0.1, 0.1, 0.0349, 5.0, np.cos(np.pi / 18.0), 0.0]))
h = hashlib.sha256()
for k in range(15):
    out = ctrl.step(k, plant.measure())
    h.update(out.torque_sequence.tobytes()); h.update(out.predicted_states.tobytes())
    plant.step(saturate(out.torque_sequence[0], AuvParams())[0])
print(h.hexdigest())
"""


@pytest.mark.parametrize("formulation", ["force", "tau"])
def test_bit_identical_across_processes(formulation: str) -> None:
    code = _DETERMINISM_SNIPPET.format(form=formulation)
    env = {"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"}
    digests = [
        subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=env, capture_output=True, text=True, check=True).stdout
        for _ in range(2)
    ]
    assert digests[0] == digests[1] and len(digests[0].strip()) == 64


def test_force_tracks_without_attack() -> None:
    """Measured: RMS 0.027 m over 30 s (max 0.21 m = the initial offset), no violation, no infeasible."""
    res = closed_loop(AuvMpcConfig(formulation="force"), "sequence", np.zeros(STEPS, bool))
    assert res["rmse"] < 0.15
    assert res["violations"] == 0
    assert res["infeasible"] == 0


@pytest.mark.slow
def test_proposed_vs_standard_under_dos() -> None:
    """Proposed (force, robust, buffer) vs standard (robust=False, zero torque under DoS).

    Measured over the first 150 steps (71 attacked): proposed RMS 0.118 m (max 0.34 m,
    0 violations, 0 infeasible); standard RMS 6.86 m (max 10.9 m, 137 hard-infeasible
    solves), 58x worse. (All 300 steps, 100 attacked: 0.091 vs 7.75 m, 85x.)
    """
    steps = 150
    mask = attacked_mask(steps)
    proposed = closed_loop(AuvMpcConfig(formulation="force", robust=True), "sequence", mask, steps=steps)
    assert proposed["rmse"] < 0.5, proposed["rmse"]
    assert proposed["violations"] == 0
    standard = closed_loop(AuvMpcConfig(formulation="force", robust=False), "none", mask, steps=steps)
    assert standard["rmse"] > 20.0 * proposed["rmse"], (standard["rmse"], proposed["rmse"])


@pytest.mark.parametrize("elapsed", [1, 3, 8, 12])
def test_the_warm_start_continues_the_shifted_plan_through_the_model(elapsed: int) -> None:
    """After a shift by d steps the last d state nodes are the model's steps under the repeated
    last torque (force formulation): every continuity defect of the warm start is zero but the
    first, the measured state's; the pinned node is the measurement, the rest the shifted plan."""
    from rrmpc.agents.auv_mpc import NF, NX, AuvMpc

    params, ref = AuvParams(), SineReference()
    mpc = AuvMpc(AuvMpcConfig(), params, ref)
    sol = mpc.solve(0, X0)
    assert sol.status == "optimal"
    x_meas = sol.predicted_states[min(elapsed, mpc.N)] + 1e-3  # near the plan: the hard NLP stays feasible
    _, x0, d, w0, _, _ = mpc.warm_start(elapsed, x_meas)
    assert d == elapsed
    N = mpc.N
    Z = w0[: NX * (N + 1)].reshape(NX, N + 1, order="F")
    U = w0[NX * (N + 1) : mpc._n_w_hard].reshape(NF, N, order="F")
    np.testing.assert_array_equal(Z[:, 0], x0)
    prev = mpc._prev_w
    Zp = prev[: NX * (N + 1)].reshape(NX, N + 1, order="F")
    kept = N + 1 - elapsed  # nodes 1 .. kept-1 are the previous plan's nodes elapsed .. N-1
    for n in range(1, max(kept, 1)):
        np.testing.assert_array_equal(Z[:, n], Zp[:, n + elapsed])
    for n in range(max(kept, 1), N + 1):
        step = np.asarray(mpc._node_step(Z[:, n - 1], U[:, n - 1]), float).reshape(-1)
        np.testing.assert_allclose(Z[:, n], step, rtol=0, atol=1e-12)
    if elapsed <= N:  # near the plan's state at that time: the next solve reaches the optimum from it
        assert mpc.solve(elapsed, x_meas).status == "optimal"
