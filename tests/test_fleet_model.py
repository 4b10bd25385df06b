"""Vehicle model (3.1)/section 3.5.1 and the fleet plant: reference numbers, drag sign, counters."""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest

from rrmpc.models.fleet import THESIS_VEHICLES, VehicleParams, input_from_torque, torque_from_input, vehicle_step
from rrmpc.plant.fleet_plant import (
    THESIS_INITIAL_STATES,
    THESIS_NEIGHBOURS,
    Disturbance,
    FleetPlant,
    thesis_disturbances,
)

P1 = THESIS_VEHICLES[0]  # M = 1000 kg, C = 0.99, R = 0.30 m, |T| <= 1300 N m


def test_thesis_table() -> None:
    got = [(p.mass_kg, p.drag_coeff, p.tire_radius_m, p.torque_limit_nm) for p in THESIS_VEHICLES]
    assert got == [(1000.0, 0.99, 0.30, 1300.0), (1200.0, 1.1, 0.38, 2000.0), (1500.0, 1.3, 0.39, 2500.0), (1400.0, 1.2, 0.37, 2300.0)]
    u_max = [p.input_limit for p in THESIS_VEHICLES]
    np.testing.assert_allclose(u_max, [1300 / 300, 2000 / 456, 2500 / 585, 2300 / 518], rtol=1e-12)
    assert all(p.sample_period_s == 0.3 and p.position_limit_m == 1.5 and p.velocity_limit_mps == 1.5 for p in THESIS_VEHICLES)


def test_params_validated() -> None:
    with pytest.raises(ValueError):
        VehicleParams(mass_kg=-1.0, drag_coeff=1.0, tire_radius_m=0.3, torque_limit_nm=1000.0)
    with pytest.raises(ValueError):
        VehicleParams(mass_kg=1.0, drag_coeff=-1.0, tire_radius_m=0.3, torque_limit_nm=1000.0)


@pytest.mark.parametrize(
    "x, u, w, expected",
    [
        # s+ = s + 0.3 v;  v+ = v + 0.3 (u - 0.00099 v|v|) + w
        ((0.0, 0.0), 0.0, 0.0, (0.0, 0.0)),
        ((-0.95, -0.3), 1.0, 0.0, (-0.95 - 0.09, -0.3 + 0.3 * (1.0 + 0.00099 * 0.09))),
        ((0.5, 1.2), -2.0, 0.001, (0.5 + 0.36, 1.2 + 0.3 * (-2.0 - 0.00099 * 1.44) + 0.001)),
    ],
)
def test_step_values(x, u, w, expected) -> None:
    np.testing.assert_allclose(vehicle_step(np.array(x), u, P1, w), expected, rtol=0, atol=1e-15)


@pytest.mark.parametrize("v", [-1.5, -0.7, -0.01, 0.01, 0.7, 1.5])
def test_drag_opposes_motion(v: float) -> None:
    """Coasting (u = 0, w = 0): speed decreases in magnitude, never flips sign (C v|v|, not C v^2)."""
    for p in THESIS_VEHICLES:
        v_next = vehicle_step(np.array([0.0, v]), 0.0, p)[1]
        assert abs(v_next) < abs(v)
        assert math.copysign(1.0, v_next) == math.copysign(1.0, v)
        np.testing.assert_allclose(v - v_next, p.sample_period_s * p.drag_coeff / p.mass_kg * v * abs(v), rtol=1e-9, atol=1e-17)


def test_numpy_and_casadi_agree() -> None:
    x = ca.SX.sym("x", 2)
    u = ca.SX.sym("u")
    f = ca.Function("f", [x, u], [vehicle_step(x, u, P1)])
    rng = np.random.default_rng(3)
    for _ in range(20):
        xv, uv = rng.uniform(-1.5, 1.5, 2), float(rng.uniform(-4, 4))
        np.testing.assert_allclose(np.array(f(xv, uv)).ravel(), vehicle_step(xv, uv, P1), rtol=1e-14, atol=1e-15)


def test_torque_transform() -> None:
    for p in THESIS_VEHICLES:
        assert torque_from_input(p.input_limit, p) == pytest.approx(p.torque_limit_nm, rel=1e-12)
        assert input_from_torque(torque_from_input(0.37, p), p) == pytest.approx(0.37, rel=1e-12)


def test_thesis_disturbances() -> None:
    a = 0.0015
    w = thesis_disturbances()
    for k in (0, 1, 7, 30):
        np.testing.assert_allclose(
            [d(k) for d in w],
            [a * math.sin(math.pi * k / 15), a * math.cos(math.pi * k / 10), a * math.cos(math.pi * k / 5),
             a * math.cos(math.pi * k / 5 - math.pi / 4)],
            atol=1e-15,
        )


def test_plant_saturation_and_violation_counters() -> None:
    plant = FleetPlant([P1, P1], [[0.0, 0.0], [1.45, 1.0]], [Disturbance(), (0.001, 0.0, math.pi / 2)])
    u_max = P1.input_limit
    x1 = plant.step([2.0 * u_max, 0.0])  # agent 1 saturates; agent 2's s goes to 1.75 > 1.5
    np.testing.assert_allclose(x1[0], vehicle_step(np.zeros(2), u_max, P1), atol=1e-15)
    np.testing.assert_allclose(x1[1], vehicle_step(np.array([1.45, 1.0]), 0.0, P1, 0.001), atol=1e-15)
    assert plant.input_saturations.tolist() == [1, 0]
    assert plant.state_violations.tolist() == [0, 1]
    plant.step([u_max, -u_max])  # exactly at the limit: not a saturation
    assert plant.input_saturations.tolist() == [1, 0]
    plant.step([np.nan, 0.0])  # garbage is never applied
    assert plant.input_saturations.tolist() == [2, 0]
    assert plant.measure().shape == (2, 2) and plant.k == 3


def test_thesis_plant_setup() -> None:
    plant = FleetPlant.thesis()
    np.testing.assert_array_equal(plant.measure(), np.array(THESIS_INITIAL_STATES))
    assert THESIS_NEIGHBOURS == {1: (3,), 2: (1,), 3: (1,), 4: (2,)}
    # x3(0), x4(0) lie outside the ball c = 1.5 but inside the box (docs/contracts.md section 6)
    norms = np.linalg.norm(plant.measure(), axis=1)
    assert norms[2] > 1.5 and norms[3] > 1.5 and np.all(np.abs(plant.measure()) <= 1.5)
