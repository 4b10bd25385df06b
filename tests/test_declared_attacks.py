"""The defence knows only the declared attack model: N_a = "auto" from declared bounds, never
from the draw; draws the declared model does not allow are refused with one line."""

from __future__ import annotations

import copy
from pathlib import Path

import numpy as np
import pytest
from runs import rrmpc

from rrmpc.agents.build import fleet_n_a, vehicle_controller_from_scenario
from rrmpc.orchestrator.scenarios import load_scenario
from rrmpc.scenario import dump_toml, scenario_from_dict
from rrmpc.wire.errors import ConfigError


def _fleet(rules: list[dict], seed: int = 1, n_a: object = "auto"):
    d = copy.deepcopy(load_scenario("fleet-thesis").data)
    d["attack"]["rules"] = rules
    d["scenario"]["seed"] = seed
    d["fleet"]["n_a"] = n_a
    return scenario_from_dict(d)


@pytest.mark.parametrize("rule, n_a", [
    ({"kind": "bounded-random", "max_duration": 5, "min_duration": 1, "rate": 0.2}, 5),
    ({"kind": "frequency-duration", "alpha": 2.0, "gamma": 0.3}, 3),
    ({"kind": "bernoulli", "p": 0.15, "max_duration": 6}, 6),
], ids=["bounded-random", "frequency-duration", "bernoulli"])
def test_n_a_auto_is_a_function_of_the_declared_parameters_only(rule: dict, n_a: int) -> None:
    a, b = (_fleet([{"edges": ["*->*"], **rule}], seed=s) for s in (1, 2))
    ta, tb = a.attack_plan().table(), b.attack_plan().table()
    assert any(not np.array_equal(ta[e], tb[e]) for e in ta)  # two different draws ...
    assert fleet_n_a(a) == fleet_n_a(b) == n_a  # ... the same N_a
    assert vehicle_controller_from_scenario(a, 1).n_a == n_a


def test_n_a_counts_links_and_sensors_not_the_actuators() -> None:
    ca = {"edges": ["veh/*/ca"], "kind": "bernoulli", "p": 0.3}  # declares nothing, but N_a does not need it
    assert fleet_n_a(_fleet([ca])) == 0
    sc = {"edges": ["veh/2/sc"], "kind": "bounded-random", "max_duration": 4}  # a skipped step sends nothing
    assert fleet_n_a(_fleet([ca, sc])) == 4
    assert fleet_n_a(_fleet([])) == 0


def test_undeclared_or_exceeded_models_are_refused() -> None:
    with pytest.raises(ConfigError, match=r'fleet.n_a = "auto" sizes N_a from the declared attack model, but '
                                          r"attack rule 1 \(bernoulli\) declares no bound"):
        _fleet([{"edges": ["*->*"], "kind": "bernoulli", "p": 0.2}])
    with pytest.raises(ConfigError, match=r"attack rule 1 \(intervals\) declares no bound"):
        _fleet([{"edges": ["agent:2"], "kind": "intervals", "intervals": [[10, 3]]}])
    with pytest.raises(ConfigError, match="has a burst of 9 steps from step 70, longer than its declared "
                                          "max_duration = 3"):
        _fleet([{"edges": ["*->*"], "kind": "bernoulli", "p": 0.5, "max_duration": 3}])
    # two rules OR-ed on one link merge bursts beyond the N_a their bounds give
    merged = [{"edges": ["*->*"], "kind": "frequency-duration", "alpha": 2, "gamma": 0.3},
              {"edges": ["3->1"], "kind": "bounded-random", "max_duration": 3, "rate": 0.3}]
    with pytest.raises(ConfigError, match="lose 5 consecutive packets on veh/3->1 from step 66, more than N_a = 3"):
        _fleet(merged)
    # an explicit N_a is the experiment's choice: attacks beyond it are allowed
    assert _fleet(merged, n_a=3).attack_plan().longest_burst == 5
    assert _fleet([{"edges": ["*->*"], "kind": "bernoulli", "p": 0.2}], n_a=2).attack_plan().n_a is None


def test_cli_refuses_an_undeclared_model_with_exit_2(tmp_path: Path) -> None:
    d = copy.deepcopy(load_scenario("fleet-thesis").data)
    d["attack"]["rules"] = [{"edges": ["*->*"], "kind": "bernoulli", "p": 0.2}]
    path = tmp_path / "undeclared.toml"
    path.write_text(dump_toml(d))
    res = rrmpc("run", str(path), "--in-process", "--out", str(tmp_path / "run"))
    assert res.returncode == 2
    assert res.stderr.startswith("rrmpc: error: fleet.n_a = \"auto\" sizes N_a") and res.stderr.count("\n") == 1
    ok = rrmpc("run", "fleet-thesis", "--seed", "1", "--in-process", "--steps", "5", "--out",
                     str(tmp_path / "ok"), "--no-figures", "--quiet")
    assert ok.returncode == 0, ok.stderr
