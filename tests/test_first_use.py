"""What a new user meets first: the theory checks reported once per run, `generate fleet`'s
output line and file."""

from __future__ import annotations

import json
import tomllib
from pathlib import Path

from runs import rrmpc


def test_theory_checks_are_one_line_per_run_and_in_design_json(tmp_path: Path) -> None:
    """fleet-thesis fails the coupling bounds (3.24)/(3.27) on every agent and Assumption 8's
    first-problem feasibility on agent 3 (docs/theory.md): said once, not per vehicle."""
    out = tmp_path / "run"
    res = rrmpc("run", "fleet-thesis", "--steps", "3", "--out", str(out), "--no-figures")
    assert res.returncode == 0, res.stderr
    lines = [ln for ln in res.stderr.splitlines() if "theory checks" in ln]
    assert lines == [f"rrmpc: theory checks: 3 of 12 conditions fail, so the theorems do not cover this run "
                     f"(it still runs): thm2.coupling (3.24) on agents 1-4; thm2.coupling_3.27 (derived) on "
                     f"agents 1-4; asm8.x0_feasible on agent 3 (details: {out / 'design.json'})"]
    design = json.loads((out / "design.json").read_text())
    assert [g["id"] for g in design["violated"]] == ["thm2.coupling (3.24)", "thm2.coupling_3.27", "asm8.x0_feasible"]
    assert len(design["conditions"]) == 56
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["theory"] == {"checked": 12, "violated": [g["id"] for g in design["violated"]]}
    for log in (out / "logs").glob("controller_veh_*.log"):
        assert "WARNING" not in log.read_text(), log.name


def test_auv_runs_have_no_theory_line(tmp_path: Path) -> None:
    res = rrmpc("run", "auv-nominal", "--steps", "2", "--in-process", "--out", str(tmp_path / "a"), "--no-figures")
    assert res.returncode == 0, res.stderr
    assert "theory checks" not in res.stderr and not (tmp_path / "a" / "design.json").exists()


def test_generate_says_when_there_is_no_attack_and_writes_no_unused_keys(tmp_path: Path) -> None:
    f = tmp_path / "ring5.toml"
    res = rrmpc("generate", "fleet", "--agents", "5", "--topology", "ring", "--out", str(f))
    assert res.returncode == 0, res.stderr
    assert "no attack rule" in res.stdout
    data = tomllib.loads(f.read_text())
    assert "attack" not in data
    assert "topology_seed" not in data["fleet"] and "random_edge_probability" not in data["fleet"]
    assert data["fleet"]["topology"] == "explicit" and [v["neighbors"] for v in data["fleet"]["vehicles"]] == \
        [[5], [1], [2], [3], [4]]
    g = tmp_path / "ring5-dos.toml"
    res = rrmpc("generate", "fleet", "--agents", "5", "--topology", "ring", "--alpha", "2", "--gamma", "0.3",
                "--out", str(g))
    assert res.returncode == 0 and "frequency-duration DoS on every link (alpha 2.0, gamma 0.3)" in res.stdout
    assert tomllib.loads(g.read_text())["attack"]["rules"][0]["kind"] == "frequency-duration"
    res = rrmpc("run", str(f), "--steps", "2", "--in-process", "--out", str(tmp_path / "r"), "--no-figures")
    assert res.returncode == 0, res.stderr
