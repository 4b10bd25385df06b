"""Vehicle controller of chapter 3: buffer/lengthening (3.9)-(3.11), Remarks 5-6, dual mode, closed loop.

Closed loop in one process: FleetPlant (thesis vehicles, x(0), disturbances) + four
VehicleControllers exchanging lengthened sequences directly, with a seeded random DoS mask
on every edge (bursts <= N_a). Measured numbers: docs/fleet.md.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from rrmpc.agents.fleet_design import design_vehicle
from rrmpc.agents.solvers import SolverSettings
from rrmpc.agents.vehicle_controller import VehicleController, VehicleOutput, config_for_method
from rrmpc.agents.vehicle_mpc import VehicleMpcConfig
from rrmpc.models.fleet import THESIS_VEHICLES
from rrmpc.plant.fleet_plant import THESIS_COUPLING_WEIGHT, THESIS_NEIGHBOURS, FleetPlant, thesis_disturbances

N_A = 3
N_P = 10


@pytest.fixture(scope="module")
def designs():
    return [design_vehicle(p) for p in THESIS_VEHICLES]


def _pair(designs, policy_method: str, n_a: int = N_A):
    """Agent 1 (producer j) and agent 2 (receiver i, N_2 = {1}) of the thesis fleet."""
    cfg = config_for_method(policy_method, n_a, THESIS_COUPLING_WEIGHT)
    j = VehicleController(1, THESIS_VEHICLES[0], designs[0], cfg, [3])
    i = VehicleController(2, THESIS_VEHICLES[1], designs[1], cfg, [1])
    return j, i


def _run_pair(j: VehicleController, i: VehicleController, attacked: set[int], steps: int, check) -> None:
    plant = FleetPlant(THESIS_VEHICLES[:2], [[-0.95, -0.3], [-1.4, 0.1]], thesis_disturbances()[:2])
    sent: dict[int, np.ndarray] = {}
    k_s = None
    for k in range(steps):
        x = plant.measure()
        check(k, i, sent, k_s)
        out_j = j.step(k, x[0], False)
        out_i = i.step(k, x[1], False)
        sent[k] = out_j.lengthened_states
        if k not in attacked:  # the packet of step k reaches i before step k + 1
            assert i.receive(1, k, out_j.lengthened_states)
            k_s = k
        plant.step([out_j.u0, out_i.u0])


def test_lengthened_sequence_shape(designs) -> None:
    j, _ = _pair(designs, "proposed")
    out = j.step(0, np.array([-0.95, -0.3]))
    assert isinstance(out, VehicleOutput)
    assert out.lengthened_states.shape == (N_P + N_A + 1, 2) and out.lengthened_inputs.shape == (N_P + N_A,)
    np.testing.assert_array_equal(out.lengthened_states[: N_P + 1], out.predicted_states)
    np.testing.assert_array_equal(out.lengthened_states[0], [-0.95, -0.3])
    # the tail is (3.9): u = -K x on the nominal model
    d = designs[0]
    for n in range(N_P, N_P + N_A):
        assert out.lengthened_inputs[n] == pytest.approx(d.feedback(out.lengthened_states[n]), abs=1e-15)
    assert out.torque == pytest.approx(out.u0 * 1000.0 * 0.30)


def test_buffer_under_attack_of_at_most_n_a(designs) -> None:
    """x_i^a(k) = x_j^l(.|k_s) shifted by k - k_s, for every k during and after bursts of d <= N_a."""
    j, i = _pair(designs, "proposed")
    attacked = {3, 4, 5, 9, 14, 15, 20, 21, 22}  # bursts of 3, 1, 2, 3 <= N_a
    seen = []

    def check(k, ctrl, sent, k_s):
        a = ctrl.assumed(1, k)
        assert a.shape == (N_P, 2)
        if k_s is None:
            np.testing.assert_array_equal(a, 0.0)  # Remark 5
            return
        assert ctrl.k_s(1) == k_s  # Remark 6: k_s only moves on reception
        shift = k - k_s
        assert 1 <= shift <= N_A + 1
        np.testing.assert_array_equal(a, sent[k_s][shift : shift + N_P])
        seen.append(shift)

    _run_pair(j, i, attacked, 26, check)
    assert max(seen) == N_A + 1 and i.buffer_exhausted_steps == 0


def test_buffer_exhausted_beyond_n_a(designs) -> None:
    j, i = _pair(designs, "proposed")
    attacked = {3, 4, 5, 6, 7}  # d = 5 > N_a = 3: shifts 5, 6 run past the stored N_p + N_a + 1 states

    def check(k, ctrl, sent, k_s):
        if k_s is not None and k - k_s > N_A + 1:
            a = ctrl.assumed(1, k)
            shift = k - k_s
            stored = sent[k_s]
            np.testing.assert_array_equal(a[: stored.shape[0] - shift], stored[shift:])
            np.testing.assert_array_equal(a[stored.shape[0] - shift :], np.broadcast_to(stored[-1], (N_P - stored.shape[0] + shift, 2)))

    _run_pair(j, i, attacked, 12, check)
    assert i.buffer_exhausted_steps == 2  # k = 7 (shift 5) and k = 8 (shift 6)


def test_zero_policy(designs) -> None:
    j, i = _pair(designs, "standard")
    attacked = {3, 4, 9}

    def check(k, ctrl, sent, k_s):
        a = ctrl.assumed(1, k)
        if k_s is None or k_s != k - 1:
            np.testing.assert_array_equal(a, 0.0)
        else:
            np.testing.assert_array_equal(a, sent[k - 1][1 : N_P + 1])

    _run_pair(j, i, attacked, 12, check)
    assert i.config.n_a == 0 and j.step(12, np.zeros(2)).lengthened_states.shape == (N_P + 1, 2)


def test_receive_rejects_bad_packets(designs) -> None:
    _, i = _pair(designs, "proposed")
    good = np.zeros((N_P + N_A + 1, 2))
    assert not i.receive(3, 0, good)  # not a neighbour
    assert not i.receive(1, 0, np.zeros((5, 3)))
    assert not i.receive(1, 0, np.full((5, 2), np.nan))
    assert i.receive(1, 4, good)
    assert not i.receive(1, 4, good) and not i.receive(1, 2, good)  # stale
    assert i.k_s(1) == 4 and i.rejected_packets == 5


def test_dual_mode_rechecked_leaves_dual_mode_when_3_12_stops_holding(designs) -> None:
    """Algorithm 2 (line 3): (3.12) is checked at every step; when it stops holding for some
    agent, P_i is solved again."""
    cfg = config_for_method("proposed", N_A, THESIS_COUPLING_WEIGHT)
    assert cfg.dual_mode == "rechecked"
    c = VehicleController(1, THESIS_VEHICLES[0], designs[0], cfg, [3])
    x_in, x_out = np.array([0.1, -0.05]), np.array([1.2, 1.0])
    assert c.in_terminal(x_in) and not c.in_terminal(x_out)
    out = c.step(0, x_in, all_in_terminal=False)
    assert out.mode == "mpc" and out.status == "optimal"
    out = c.step(1, x_in, all_in_terminal=True)
    assert out.mode == "feedback" and out.u0 == pytest.approx(designs[0].feedback(x_in)) and out.iterations == 0
    out = c.step(2, x_out, all_in_terminal=False)  # (3.12) fails: back to P_i
    assert out.mode == "mpc" and out.status != "feedback" and out.iterations > 0 and not out.in_terminal
    assert c.dual_mode_step == 1 and c.dual_mode_exits == 1 and c.feedback_steps == 1
    assert c.step(3, x_in, all_in_terminal=True).mode == "feedback"  # and in again
    assert c.feedback_steps == 2


def test_dual_mode_latched_and_off(designs) -> None:
    cfg = config_for_method("proposed", N_A, THESIS_COUPLING_WEIGHT, dual_mode="latched")
    c = VehicleController(1, THESIS_VEHICLES[0], designs[0], cfg, [3])
    x = np.array([0.1, -0.05])
    assert c.step(0, x, all_in_terminal=False).mode == "mpc"
    assert c.step(1, x, all_in_terminal=True).mode == "feedback"
    out = c.step(2, np.array([1.2, 1.0]), all_in_terminal=False)  # latched
    assert out.mode == "feedback" and c.dual_mode_step == 1 and c.dual_mode_exits == 0
    assert abs(out.u0) <= THESIS_VEHICLES[0].input_limit
    # no dual mode for the baselines
    s = VehicleController(1, THESIS_VEHICLES[0], designs[0], config_for_method("standard", N_A), [3])
    assert s.step(0, x, all_in_terminal=True).mode == "mpc"


def test_config_for_method() -> None:
    p = config_for_method("proposed", 4, 0.022)
    assert (p.constraint, p.neighbour_policy, p.dual_mode, p.n_a) == ("robust", "lengthened", "rechecked", 4)
    f = config_for_method("fused", 4)
    assert (f.constraint, f.neighbour_policy, f.dual_mode, f.n_a) == ("fused", "lengthened", "rechecked", 4)
    r = config_for_method("robust-only", 4)
    assert (r.constraint, r.neighbour_policy, r.dual_mode, r.n_a) == ("robust", "zeros", "off", 0)
    lo = config_for_method("lengthening-only", 4)
    assert (lo.constraint, lo.neighbour_policy, lo.dual_mode, lo.n_a) == ("robust", "lengthened", "off", 4)
    do = config_for_method("dual-only", 4)
    assert (do.constraint, do.neighbour_policy, do.dual_mode, do.n_a) == ("robust", "zeros", "rechecked", 0)
    s = config_for_method("standard", 4, {1: 0.5}, horizon_steps=8)
    assert (s.constraint, s.neighbour_policy, s.dual_mode, s.n_a, s.horizon_steps) == (
        "untightened", "zeros", "off", 0, 8)
    assert s.coupling_weight(1) == 0.5 and s.coupling_weight(2) == 0.0
    with pytest.raises(ValueError):
        config_for_method("nope", 1)
    with pytest.raises(ValueError):
        VehicleMpcConfig(constraint="box")  # type: ignore[arg-type]
    with pytest.raises(ValueError):
        VehicleMpcConfig(dual_mode=True)  # type: ignore[arg-type]


def test_state_bounds_of_every_constraint(designs) -> None:
    """robust (3.3.1) tightens by zeta and xi; untightened is the same with zeta = 0, xi = 1."""
    from rrmpc.agents.vehicle_mpc import VehicleMpc

    d = designs[0]
    bounds = {c: VehicleMpc(THESIS_VEHICLES[0], d, VehicleMpcConfig(constraint=c)).state_bounds()  # type: ignore[arg-type]
              for c in ("robust", "untightened", "terminal-only", "fused")}
    assert bounds["terminal-only"] == [(N_P, "P", pytest.approx(d.eps))]
    assert [b for _, _, b in bounds["untightened"]] == pytest.approx([d.c] * (N_P - 1) + [d.eps])
    assert [b for _, _, b in bounds["robust"]] == pytest.approx(
        [(1 - n * 0.25 / N_P) * d.c for n in range(1, N_P)] + [0.91 * d.eps])
    assert [k for _, k, _ in bounds["untightened"]] == ["ball"] * (N_P - 1) + ["P"]
    assert len(bounds["fused"]) == N_P and {k for _, k, _ in bounds["fused"]} == {"P"}


# ---------------------------------------------------------------------------------------- closed loop
def attack_masks(steps: int, n_a: int, seed: int, p_start: float = 0.15) -> dict[tuple[int, int], np.ndarray]:
    """Seeded bursts on every edge j -> i: a burst starts with probability p_start, lasts 1..n_a, then >= 1 free step."""
    rng = np.random.default_rng(seed)
    masks = {}
    for i in sorted(THESIS_NEIGHBOURS):
        for j in THESIS_NEIGHBOURS[i]:
            m = np.zeros(steps, dtype=bool)
            k = 0
            while k < steps:
                if rng.random() < p_start:
                    d = int(rng.integers(1, n_a + 1))
                    m[k : k + d] = True
                    k += d + 1
                else:
                    k += 1
            masks[(j, i)] = m
    return masks


def closed_loop(designs, method: str, steps: int = 100, seed: int = 1, **overrides) -> dict:
    cfg = config_for_method(method, N_A, THESIS_COUPLING_WEIGHT, **overrides)
    ctrls = {i: VehicleController(i, THESIS_VEHICLES[i - 1], designs[i - 1], cfg, list(THESIS_NEIGHBOURS[i])) for i in range(1, 5)}
    plant = FleetPlant.thesis()
    masks = attack_masks(steps, N_A, seed)
    xs, us, dual_step = [], [], None
    for k in range(steps):
        x = plant.measure()
        all_in = all(ctrls[i].in_terminal(x[i - 1]) for i in ctrls)
        if all_in and dual_step is None:
            dual_step = k
        outs = {i: ctrls[i].step(k, x[i - 1], all_in) for i in ctrls}
        for (j, i), m in masks.items():
            if not m[k]:
                ctrls[i].receive(j, k, outs[j].lengthened_states)
        u = np.array([outs[i].u0 for i in range(1, 5)])
        xs.append(x)
        us.append(u)
        plant.step(u)
    xs.append(plant.measure())
    X = np.array(xs)
    s, v = X[:, :, 0], X[:, :, 1]
    return {
        "X": X,
        "U": np.array(us),
        "ds_mean": float(np.mean(np.abs(s - s.mean(axis=1, keepdims=True)))),
        "dv_mean": float(np.mean(np.abs(v - v.mean(axis=1, keepdims=True)))),
        "final_in_omega_star": [designs[i].in_omega_star(X[-1, i]) for i in range(4)],
        "state_violations": plant.state_violations.copy(),
        "input_saturations": plant.input_saturations.copy(),
        "infeasible": [ctrls[i].infeasible_solves for i in ctrls],
        "exhausted": [ctrls[i].buffer_exhausted_steps for i in ctrls],
        "dual_step": dual_step,
        "attacked_edge_steps": int(sum(m.sum() for m in masks.values())),
    }


@pytest.fixture(scope="module")
def runs(designs):
    return {m: closed_loop(designs, m) for m in ("proposed", "standard", "robust-only", "fused")}


def test_closed_loop_proposed(runs) -> None:
    r = runs["proposed"]
    print({k: v for k, v in r.items() if k not in ("X", "U")})
    assert r["attacked_edge_steps"] > 40
    assert all(r["final_in_omega_star"])
    assert r["input_saturations"].sum() == 0 and r["state_violations"].sum() == 0
    assert r["exhausted"] == [0, 0, 0, 0]  # bursts <= N_a never exhaust the lengthened buffer
    assert r["dual_step"] is not None
    assert r["infeasible"][2] >= 1  # agent 3 at k = 0: x3(0) lies outside the feasible set of the tightened P_3


def test_closed_loop_standard_vs_proposed(runs, designs) -> None:
    p, s = runs["proposed"], runs["standard"]
    print("ds_mean", {m: r["ds_mean"] for m, r in runs.items()}, "dv_mean", {m: r["dv_mean"] for m, r in runs.items()})
    assert s["input_saturations"].sum() == 0
    # the fair standard DMPC keeps its untightened state constraint: every vehicle stays in X
    assert s["state_violations"].sum() == 0 and all(s["final_in_omega_star"])
    assert p["ds_mean"] < s["ds_mean"]  # the tightening speeds up the transient
    # with the state constraint dropped (terminal only), x3 and x4 leave the box
    t = closed_loop(designs, "standard", constraint="terminal-only")
    assert t["state_violations"].tolist() == [0, 0, 2, 1]


def test_closed_loop_other_methods(runs) -> None:
    for m in ("robust-only", "fused"):
        r = runs[m]
        assert all(r["final_in_omega_star"]) and r["state_violations"].sum() == 0 and r["input_saturations"].sum() == 0


def test_closed_loop_deterministic(designs, runs) -> None:
    again = closed_loop(designs, "proposed")
    np.testing.assert_array_equal(again["X"], runs["proposed"]["X"])
    np.testing.assert_array_equal(again["U"], runs["proposed"]["U"])


@pytest.mark.parametrize("solver", [SolverSettings(), SolverSettings(path="sqp", qpsol="osqp")], ids=["ipopt", "sqp-osqp"])
def test_a_primed_step_0_is_the_step_0_of_a_run_without_it(designs, solver) -> None:
    """VehicleController.prime (a realtime controller's step-0 solve before ready): step 0 then
    does not solve, and a run with it equals one without it bit for bit, on IPOPT and on the
    fleet's SQP + OSQP default; a step 0 with other inputs solves, and equals a fresh
    controller's on IPOPT."""
    def controller() -> VehicleController:
        cfg = replace(config_for_method("proposed", N_A, THESIS_COUPLING_WEIGHT), solver=solver)
        return VehicleController(2, THESIS_VEHICLES[1], designs[1], cfg, [1])

    x0 = np.array([-0.95, -0.3])
    primed, fresh = controller(), controller()
    assert primed.prime(x0) > 0.0
    calls = primed.mpc._hard.solver.solves
    for k, x in enumerate((x0, np.array([-0.9, -0.25]), np.array([-0.8, -0.2]))):
        a, b = primed.step(k, x), fresh.step(k, x)
        if k == 0:
            assert primed.mpc._hard.solver.solves == calls  # step 0 took the solve done ahead
        np.testing.assert_array_equal(a.inputs, b.inputs)
        np.testing.assert_array_equal(a.lengthened_states, b.lengthened_states)
        assert a.iterations == b.iterations and a.status == b.status
    assert primed.mpc._primed is None
    if solver.path == "ipopt":  # another x(0): the primed solve is dropped and step 0 solved
        other, again = controller(), controller()
        other.prime(x0)
        calls = other.mpc._hard.solver.solves
        a, b = other.step(0, x0 + 1e-12), again.step(0, x0 + 1e-12)
        assert other.mpc._hard.solver.solves == calls + 1
        np.testing.assert_array_equal(a.inputs, b.inputs)
        assert other.mpc._primed is None
