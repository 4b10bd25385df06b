"""Chapter 3's theorem conditions (agents.theory) and regions of attraction (agents.region).

Reference numbers for fleet-thesis (eps = 0.70, docs/theory.md): K = [0.8021, 1.6243]
(thesis [0.80, 1.62]); (3.21a) xi interval [0.7694, 0.9712]; (3.21b) zeta >= 0.0384;
(3.24) admits lambda_max(Q_ji) < 0.00687, so the thesis's 0.022 violates it.
"""

from __future__ import annotations

import copy

import numpy as np
import pytest

from rrmpc.agents.build import fleet_designs
from rrmpc.agents.region import KINDS, FirstProblemFeasibility, box_area, constraint_bounds
from rrmpc.agents.theory import (
    THESIS,
    bound_c_j,
    check_conditions,
    run_findings,
    theorem_quantities,
    violated,
)
from rrmpc.models.fleet import vehicle_params_from_scenario, vehicle_step
from rrmpc.orchestrator.scenarios import load_scenario
from rrmpc.scenario import scenario_from_dict


@pytest.fixture(scope="module")
def thesis():
    scn = load_scenario("fleet-thesis")
    designs = fleet_designs(scn.data)
    return scn, designs, {i: d for i, d in enumerate(designs, start=1)}


@pytest.fixture(scope="module")
def conditions(thesis):
    scn, _, dmap = thesis
    return {(c.id, c.agent): c for c in check_conditions(scn.data, dmap)}


def _with_fleet(scn, **fleet) -> dict:
    data = copy.deepcopy(scn.data)
    data["fleet"].update(fleet)
    return scenario_from_dict(data).data


@pytest.mark.parametrize("agent", [1, 2, 3, 4])
def test_K_within_one_percent_of_thesis(thesis, agent: int) -> None:
    _, designs, _ = thesis
    np.testing.assert_allclose(designs[agent - 1].K.ravel(), THESIS["K"], rtol=0.01)


@pytest.mark.parametrize("agent", [1, 2, 3, 4])
def test_assumption6_on_sampled_omega_eps_nonlinear(thesis, agent: int) -> None:
    """Both bullets of Assumption 6 on 20 000 random points of Omega(eps) with the nonlinear f."""
    _, designs, _ = thesis
    d = designs[agent - 1]
    rng = np.random.default_rng(agent)
    z = rng.normal(size=(2, 20000))
    z *= np.sqrt(rng.uniform(size=20000)) / np.linalg.norm(z, axis=0)
    w, V = np.linalg.eigh(d.P)
    X = d.eps * (V @ np.diag(1 / np.sqrt(w)) @ V.T) @ z  # x^T P x <= eps^2
    assert np.all(np.einsum("in,ij,jn->n", X, d.P, X) <= d.eps**2 * (1 + 1e-12))
    u = -(d.K @ X).ravel()
    assert np.all(np.abs(u) <= d.input_limit)
    Xn = vehicle_step(X, u, d.params)
    dec = (np.einsum("in,ij,jn->n", Xn, d.P, Xn) - np.einsum("in,ij,jn->n", X, d.P, X)
           + np.einsum("in,ij,jn->n", X, d.Q_star, X))
    assert np.all(dec <= 0.0)
    assert np.all(np.abs(X[0]) <= 1.5) and np.all(np.abs(X[1]) <= 1.5)  # Omega(eps) in X


def test_thesis_conditions_pass_fail(conditions) -> None:
    for agent in (1, 2, 3, 4):
        for cid in ("asm6.input", "asm6.decrease", "asm6.omega_in_X", "thm1.xi_interval (3.21a)",
                    "thm1.zeta_bound (3.21b)", "thm1.xi_r2_exact", "thm1.terminal_in_ball", "thm2.beta_interval",
                    "thm2.omega_star_in_terminal", "rem7.xi_interval"):
            assert conditions[(cid, agent)].ok, (cid, agent, conditions[(cid, agent)].detail)
        # (3.24): the thesis's Q_ji = 0.022 I exceeds the admissible 0.00687
        assert not conditions[("thm2.coupling (3.24)", agent)].ok
        assert "0.006869" in conditions[("thm2.coupling (3.24)", agent)].detail
    # Assumption 8 fails for x_3(0) only (docs/fleet.md erratum 5)
    assert [a for a in (1, 2, 3, 4) if not conditions[("asm8.x0_feasible", a)].ok] == [3]
    # method proposed: Remark 7's conditions are listed but do not apply
    assert not conditions[("rem7.coupling", 1)].applies and conditions[("thm1.xi_interval (3.21a)", 1)].applies


def test_theorem_quantities_reference_numbers(thesis) -> None:
    _, designs, _ = thesis
    d = designs[0]
    q = theorem_quantities(d.P, d.Q, d.Q_star, d.eps, d.lipschitz, d.rho, d.c, 10)
    np.testing.assert_allclose(q["xi_interval"], [0.769395, 0.971220], atol=1e-5)
    assert q["zeta_lower"] == pytest.approx(0.0383814, abs=1e-6)
    np.testing.assert_allclose(q["beta_interval"], [0.166941, 0.769395], atol=1e-5)
    # c_j shrinks with k_S: more of the neighbour's assumed sequence is its terminal tail
    cj = [bound_c_j(k, 10, d.lipschitz, d.rho, 1.5, 0.25, 0.91, d.eps, d.lambda_min_sqrt_P, 1.5, 0.25, 0.91, d.eps,
                    d.lambda_min_sqrt_P) for k in range(4)]
    assert cj == sorted(cj, reverse=True)
    assert cj[0] == pytest.approx(68.1566, abs=1e-3)


def test_violating_3_21a_is_named_once_per_run(thesis) -> None:
    scn, _, _ = thesis
    data = _with_fleet(scn, xi=0.3)
    conds = check_conditions(data, agents=[2], initial_feasibility=False)
    bad = {c.id for c in violated(conds)}
    assert "thm1.xi_interval (3.21a)" in bad
    # what the orchestrator prints once per run and writes to the run's design.json
    f = run_findings(data, fleet_designs(data))
    group = next(g for g in f["violated"] if g["id"] == "thm1.xi_interval (3.21a)")
    assert group["agents"] == [1, 2, 3, 4] and group["detail"].startswith("xi = 0.3")
    assert "thm1.xi_interval (3.21a) on agents 1-4" in f["summary"] and "\n" not in f["summary"]
    assert f["summary"].startswith(f"theory checks: {len(f['violated'])} of {f['checked']} conditions fail")


def test_findings_of_a_covered_scenario(thesis) -> None:
    """A small coupling (below the (3.24) bound, and with the derived (3.27) one failing
    only because eps is small) and eps = auto: only the derived (3.27) form can remain."""
    scn, _, _ = thesis
    data = _with_fleet(scn, coupling_weight=0.005, epsilon="auto")
    f = run_findings(data, fleet_designs(data))
    ids = {g["id"] for g in f["violated"]}
    assert not any("(3.24)" in i or "3.21" in i for i in ids), ids


def test_fused_method_applies_remark7(thesis) -> None:
    scn, _, dmap = thesis
    data = copy.deepcopy(scn.data)
    data["scenario"]["method"] = "fused"
    data = scenario_from_dict(data).data
    conds = {c.id: c for c in check_conditions(data, dmap, agents=[1], initial_feasibility=False)}
    assert conds["rem7.xi_interval"].applies and conds["rem7.coupling"].applies
    assert not conds["thm1.xi_interval (3.21a)"].applies


def test_shrinking_bounds_read_of_1_6d(thesis) -> None:
    _, designs, _ = thesis
    d = designs[0]
    b = constraint_bounds("shrinking", d, 10, 0.25, 0.91)
    assert [n for n, _, _ in b] == list(range(1, 11))
    assert b[-1][2] == pytest.approx(0.91 * d.eps)  # n = N_p: the tightened terminal level
    assert b[0][2] == pytest.approx(10 * 0.91 * d.eps)  # n = 1: N_p / n times larger


@pytest.mark.parametrize("kind", KINDS)
def test_region_of_attraction_small_grid(thesis, kind: str) -> None:
    scn, designs, _ = thesis
    p = vehicle_params_from_scenario(scn.data)[0]
    chk = FirstProblemFeasibility(p, designs[0], kind)
    assert chk.feasible(np.zeros(2)) and chk.hard_feasible(np.zeros(2))
    g = chk.grid(9, 9)
    assert g.feasible[4, 4]  # the origin is a grid point
    assert 0.0 < g.area(box_area(p)) <= 9.0
    assert not g.feasible[0, 0] or kind != "fused"  # (-1.5, -1.5) cannot be steered into the fused tube
    # phase-1 verdict == IPOPT success on the hard NLP, on the grid
    agree = [chk.hard_feasible(np.array([s, v])) == g.feasible[a, b]
             for a, s in enumerate(g.s_grid) for b, v in enumerate(g.v_grid)]
    assert np.mean(agree) >= 0.95
