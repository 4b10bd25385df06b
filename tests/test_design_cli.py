"""`rrmpc design`: the table, design.json, the region figure, the campaign, bad input."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from rrmpc.orchestrator.cli import main

QUANTITIES = ("A", "B", "K", "P", "P_1_3", "Q_star", "eps", "L_f", "c", "rho", "u_max", "N_a", "N_p", "xi", "zeta",
              "beta_interval", "omega_star_level", "fused_xi_interval", "Q_ji", "coupling")


@pytest.fixture(scope="module")
def design_dir(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("design")
    assert main(["design", "fleet-thesis", "--out", str(out), "--grid", "11"]) == 0
    return out


def test_design_json_has_every_quantity_and_figure(design_dir: Path) -> None:
    rep = json.loads((design_dir / "design.json").read_text())
    assert (design_dir / "region_of_attraction.png").stat().st_size > 10_000
    assert len(rep["agents"]) == 4
    for a in rep["agents"]:
        assert set(QUANTITIES) <= set(a), set(QUANTITIES) - set(a)
        assert a["K"]["thesis"] == [0.80, 1.62] and a["eps"]["thesis"] == 0.70
        assert set(a["coupling"]) >= {"B", "c_j", "k_S", "rhs_3_24", "max_uniform_Q_ji_3_24"}
        assert a["coupling"]["k_S"] == [0, 1, 2, 3]
    for _agent, r in rep["regions"]["agents"].items():
        assert set(r["area_m_mps"]) == {"shrinking", "proposed", "fused"}
        assert all(v > 0 for v in r["area_m_mps"].values())
        assert all(r["origin_feasible"].values())
    ids = {c["id"] for c in rep["conditions"]}
    assert {"thm1.xi_interval (3.21a)", "thm1.zeta_bound (3.21b)", "thm2.coupling (3.24)", "thm2.beta_interval",
            "asm6.input", "asm6.decrease", "asm6.omega_in_X", "rem7.xi_interval", "rem7.coupling"} <= ids
    assert all(c["applies"] and not c["ok"] for c in rep["violated"])


def test_table_printed(tmp_path: Path, capsys) -> None:
    assert main(["design", "fleet-thesis", "--out", str(tmp_path), "--no-regions"]) == 0
    out = capsys.readouterr().out
    assert "K (DLQR, u=-Kx)" in out and "[0.8, 1.62]" in out and "thm1.xi_interval (3.21a)" in out
    assert "agent 1 violates thm2.coupling (3.24)" in out
    assert (tmp_path / "design.json").exists() and not (tmp_path / "region_of_attraction.png").exists()


def test_json_stdout_is_valid(tmp_path: Path, capsys) -> None:
    assert main(["design", "fleet-thesis", "--json", "--no-regions", "--out", str(tmp_path)]) == 0
    rep = json.loads(capsys.readouterr().out)
    assert rep["scenario"] == "fleet-thesis" and rep["N_a"] == 3


def test_small_campaign_writes_report(tmp_path: Path) -> None:
    assert main(["design", "fleet-thesis", "--campaign", "4", "--campaign-steps", "30", "--grid", "11",
                 "--seed", "3", "--out", str(tmp_path)]) == 0
    c = json.loads((tmp_path / "campaign.json").read_text())
    assert c["runs"] == 4 and len(c["runs_detail"]) == 4
    assert 0.0 <= c["infeasible_run_rate"] <= 1.0 and 0.0 <= c["all_in_omega_star_rate"] <= 1.0
    for r in c["runs_detail"]:
        assert all(abs(x) <= 1.5 for st in r["initial_states"] for x in st)
    rep = json.loads((tmp_path / "design.json").read_text())
    assert rep["campaign"]["runs"] == 4


def test_campaign_counterexample_is_a_runnable_scenario(tmp_path: Path) -> None:
    """A run whose promise is broken is saved with Scenario.to_toml and loads back."""
    from rrmpc.agents.build import fleet_designs
    from rrmpc.orchestrator.design import campaign_scenario, regions
    from rrmpc.orchestrator.scenarios import load_scenario

    scn = load_scenario("fleet-thesis")
    d = fleet_designs(scn.data)
    regs = regions(scn, d, grid=7, kinds=("proposed",))
    s = campaign_scenario(scn, 0, 1, regs, 3, 20, [x.eps for x in d])
    path = tmp_path / "c.toml"
    path.write_text(s.to_toml())
    back = load_scenario(str(path))
    assert back.data["fleet"]["vehicles"][0]["initial_state"] == s.data["fleet"]["vehicles"][0]["initial_state"]
    assert all(r["kind"] == "frequency-duration" for r in back.attack_rules)


@pytest.mark.parametrize("argv, needle", [
    (["design", "auv-nominal"], "design applies to fleet scenarios"),
    (["design", "no-such-scenario"], "unknown scenario"),
    (["design", "fleet-thesis", "--campaign", "0"], "--campaign must be >= 1"),
    (["design", "fleet-thesis", "--grid", "1"], "--grid must be in"),
])
def test_bad_input_one_line(argv: list[str], needle: str, tmp_path: Path) -> None:
    proc = subprocess.run([sys.executable, "-m", "rrmpc.orchestrator", *argv, "--out", str(tmp_path / "o")],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0], proc.stderr
