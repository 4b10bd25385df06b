"""The scenario layer: typed frozen configs, the system plug-in point, and its import rules."""

from __future__ import annotations

import ast
import dataclasses
from pathlib import Path

import pytest

from rrmpc.orchestrator.scenarios import builtin_names, load_scenario
from rrmpc.scenario import (
    AuvConfig,
    FleetConfig,
    Scenario,
    SystemSchema,
    scenario_from_dict,
    scenario_from_text,
)
from rrmpc.scenario.checks import REQUIRED, integer
from rrmpc.wire.errors import ConfigError

ROOT = Path(__file__).resolve().parents[1]


def test_typed_configs_match_the_resolved_tree() -> None:
    auv = load_scenario("auv-short-dos")
    cfg = auv.auv_config
    assert isinstance(cfg, AuvConfig)
    assert cfg.sample_period_s == auv.data["auv"]["sample_period_s"]
    assert list(cfg.mpc.q_diag) == auv.data["auv"]["mpc"]["q_diag"]
    assert cfg.disturbance.x.omega_rad_s == auv.data["auv"]["disturbance"]["x"]["omega"]
    assert auv.run.steps == auv.steps and auv.realtime.deadline_fraction == auv.data["realtime"]["deadline_fraction"]
    with pytest.raises(ConfigError, match="not FleetConfig"):
        _ = auv.fleet_config
    fleet = load_scenario("fleet-thesis").fleet_config
    assert isinstance(fleet, FleetConfig)
    assert [list(v.neighbors) for v in fleet.vehicles] == [
        v["neighbors"] for v in load_scenario("fleet-thesis").data["fleet"]["vehicles"]]
    assert fleet.gain_k is None or len(fleet.gain_k) == 2
    hash(fleet)  # frozen and hashable: the design cache keys on it


def test_configs_are_frozen() -> None:
    cfg = load_scenario("auv-nominal").auv_config
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.sample_period_s = 1.0  # type: ignore[misc]


@pytest.mark.parametrize("name", builtin_names())
def test_round_trip_keeps_the_typed_configs(name: str) -> None:
    scn = load_scenario(name)
    again = scenario_from_text(scn.to_toml(), "again")
    assert again == scn
    assert again.config == scn.config and again.attacks == scn.attacks


def test_a_third_system_plugs_in_through_the_mapping() -> None:
    @dataclasses.dataclass(frozen=True)
    class PendulumConfig:
        length_m: float

    schema = SystemSchema(name="pendulum", section="pendulum", methods=("proposed",),
                          spec={"length_m": (integer(1, 10), REQUIRED)},
                          to_config=lambda d: PendulumConfig(d["length_m"]), edges=lambda c: ["pendulum/ca"])
    systems = {"pendulum": schema}
    raw = {"scenario": {"system": "pendulum"}, "pendulum": {"length_m": 2},
           "attack": {"rules": [{"edges": ["pendulum/ca"], "kind": "bernoulli", "p": 0.5}]}}
    scn = scenario_from_dict(raw, systems=systems)
    assert isinstance(scn, Scenario) and scn.config == PendulumConfig(2)
    assert scn.edges == ["pendulum/ca"] and scn.attack_plan().edges == ["pendulum/ca"]
    assert scn.with_overrides(steps=5).steps == 5
    with pytest.raises(ConfigError, match="pendulum.length_m: required key is missing"):
        scenario_from_dict({"scenario": {"system": "pendulum"}}, systems=systems)
    with pytest.raises(ConfigError, match="scenario.system: expected one of auv, fleet, got 'pendulum'"):
        scenario_from_dict(raw)  # not registered by default


def _imports(path: Path) -> set[str]:
    mods = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.module:
            mods.add(node.module)
        elif isinstance(node, ast.Import):
            mods.update(a.name for a in node.names)
    return mods


@pytest.mark.parametrize("folder,forbidden", [
    ("scenario", ("rrmpc.agents", "rrmpc.plant", "rrmpc.attacker", "rrmpc.orchestrator")),
    ("wire", ("rrmpc.scenario", "rrmpc.agents", "rrmpc.plant", "rrmpc.attacker", "rrmpc.orchestrator")),
    ("agents", ("rrmpc.attacker",)),
    ("plant", ("rrmpc.agents", "rrmpc.attacker")),
    ("attacker", ("rrmpc.agents", "rrmpc.plant")),
])
def test_layers_import_only_downwards(folder: str, forbidden: tuple[str, ...]) -> None:
    for path in sorted((ROOT / folder).glob("*.py")):
        bad = [m for m in _imports(path) if m.startswith(forbidden)]
        assert not bad, f"{path.name} imports {bad}"


def test_every_exception_class_lives_in_wire_errors() -> None:
    for folder in ("agents", "plant", "attacker", "orchestrator", "scenario", "wire"):
        for path in sorted((ROOT / folder).rglob("*.py")):
            if path.name == "errors.py" and folder == "wire":
                continue
            for node in ast.walk(ast.parse(path.read_text())):
                if isinstance(node, ast.ClassDef):
                    bases = [ast.unparse(b) for b in node.bases]
                    assert not any(b.endswith(("Error", "Exception")) for b in bases), f"{path}: class {node.name}"
