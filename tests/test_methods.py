"""Methods as compositions: presets, axis overrides, `rrmpc methods`, the ``method`` entry of
metrics.json, and Algorithm 2's re-checked dual mode in closed loop."""

from __future__ import annotations

import copy
import json
import subprocess
from pathlib import Path

import numpy as np
import pytest
from runs import RRMPC, rrmpc

from rrmpc.agents.build import auv_mpc_config_from_scenario, vehicle_controller_from_scenario
from rrmpc.orchestrator.harness import run_in_process
from rrmpc.orchestrator.scenarios import load_scenario
from rrmpc.plant.build import auv_plant_from_scenario, fleet_plant_from_scenario
from rrmpc.scenario import AUV_SPACE, FLEET_SPACE, scenario_from_dict, scenario_from_text
from rrmpc.wire.errors import ConfigError

FLEET_PRESETS = {
    "proposed": ("robust", "lengthened", "rechecked", "buffer"),
    "lengthening-only": ("robust", "lengthened", "off", "buffer"),
    "dual-only": ("robust", "zeros", "rechecked", "buffer"),
    "robust-only": ("robust", "zeros", "off", "buffer"),
    "standard": ("untightened", "zeros", "off", "zero"),
    "fused": ("fused", "lengthened", "rechecked", "buffer"),
}
AUV_PRESETS = {
    "proposed": ("force", "buffer", "robust"),
    "proposed-tau": ("tau", "buffer", "robust"),
    "standard": ("force", "zero", "untightened"),
}


def _fleet(method: str = "proposed", steps: int | None = None, **axes: str):
    d = copy.deepcopy(load_scenario("fleet-thesis").data)
    d["scenario"]["method"] = method
    if steps is not None:
        d["scenario"]["steps"] = steps
    d["fleet"].update(axes)
    return scenario_from_dict(d)


def test_presets_are_points_of_the_design_space() -> None:
    assert {n: tuple(c.values()) for n, c in FLEET_SPACE.presets.items()} == FLEET_PRESETS
    assert [a.name for a in FLEET_SPACE.axes] == ["constraint", "neighbour_sequences", "dual_mode", "actuator"]
    assert {n: tuple(c.values()) for n, c in AUV_SPACE.presets.items()} == AUV_PRESETS
    assert [a.name for a in AUV_SPACE.axes] == ["formulation", "actuator", "constraint"]
    for name in FLEET_PRESETS:  # each preset is a scenario's method
        comp = _fleet(name).composition
        assert comp.preset == name and comp.overrides == () and tuple(comp.as_dict().values()) == FLEET_PRESETS[name]


def test_an_axis_key_overrides_the_preset_and_survives_the_round_trip() -> None:
    scn = _fleet("proposed", dual_mode="latched")
    comp = scn.composition
    assert comp["dual_mode"] == "latched" and comp["constraint"] == "robust" and comp.overrides == ("dual_mode",)
    assert comp.label == "proposed+: robust, lengthened, dual mode latched, actuator buffer"
    assert vehicle_controller_from_scenario(scn, 1).config.dual_mode == "latched"
    # the resolved tree keeps "preset" for the axes not given, so --method switches the preset
    assert scn.data["fleet"]["constraint"] == "preset"
    again = scenario_from_text(scn.to_toml(), "again")
    assert again.composition == comp
    other = again.with_overrides(method="standard")
    assert other.composition.as_dict() == {"constraint": "untightened", "neighbour_sequences": "zeros",
                                           "dual_mode": "latched", "actuator": "zero"}
    # an explicit value equal to the preset's is not an override
    assert _fleet("standard", constraint="untightened").composition.overrides == ()


def test_the_axes_reach_every_role() -> None:
    scn = _fleet("standard", steps=5)
    ctrl = vehicle_controller_from_scenario(scn, 2)
    assert (ctrl.config.constraint, ctrl.config.neighbour_policy, ctrl.config.dual_mode, ctrl.n_a) == (
        "untightened", "zeros", "off", 0)
    _, buffers = fleet_plant_from_scenario(scn)
    assert {b.mode for b in buffers} == {"none"}
    auv = load_scenario("auv-long-dos")
    tau = scenario_from_dict({**copy.deepcopy(auv.data), "auv": {**auv.data["auv"], "formulation": "tau"}})
    assert auv_mpc_config_from_scenario(tau) == auv_mpc_config_from_scenario(auv.with_overrides(method="proposed-tau"))
    std = auv.with_overrides(method="standard")
    cfg = auv_mpc_config_from_scenario(std)
    assert (cfg.formulation, cfg.robust, cfg.zeta, cfg.xi) == ("force", False, 0.0, 1.0)
    assert auv_plant_from_scenario(std)[1].mode == "none" and auv_plant_from_scenario(auv)[1].mode == "sequence"


@pytest.mark.parametrize("section, key, value", [
    ("fleet", "dual_mode", "sometimes"), ("fleet", "constraint", "box"), ("fleet", "neighbour_sequences", 3),
    ("auv", "actuator", "magic"), ("auv", "constraint", "fused"), ("auv", "formulation", "F"),
])
def test_a_bad_axis_value_is_one_line(section: str, key: str, value: object) -> None:
    d = copy.deepcopy(load_scenario("fleet-thesis" if section == "fleet" else "auv-nominal").data)
    d[section][key] = value
    with pytest.raises(ConfigError) as exc:
        scenario_from_dict(d)
    msg = str(exc.value)
    assert msg.startswith(f"{section}.{key}: expected one of preset, ") and "\n" not in msg


def test_cli_methods_lists_every_preset_with_its_composition() -> None:
    res = rrmpc("methods")
    assert res.returncode == 0, res.stderr
    lines = res.stdout.splitlines()
    for presets in (FLEET_PRESETS, AUV_PRESETS):
        for name, values in presets.items():
            row = [ln.split() for ln in lines if ln.split()[:1] == [name]]
            assert any(r[1:1 + len(values)] == list(values) for r in row), (name, row)
    as_json = json.loads(rrmpc("methods", "--json").stdout)
    assert as_json["fleet"]["presets"]["standard"]["composition"]["constraint"] == "untightened"
    assert set(as_json["auv"]["axes"]) == {"formulation", "actuator", "constraint"}
    head = subprocess.run(" ".join(RRMPC) + " methods | head -n 1", shell=True, capture_output=True, text=True,
                          timeout=120)
    assert head.stdout.startswith("auv: ") and "Traceback" not in head.stderr
    bad = rrmpc("run", "fleet-thesis", "--method", "robust")
    assert bad.returncode == 2 and "scenario.method: expected one of proposed, lengthening-only" in bad.stderr
    assert "Traceback" not in bad.stderr


def test_metrics_name_the_preset_and_the_full_composition(tmp_path: Path) -> None:
    scn = _fleet("proposed", steps=4, dual_mode="off")
    m = run_in_process(scn).finish(tmp_path, 0.0)
    assert m["method"] == {"preset": "proposed",
                           "composition": {"constraint": "robust", "neighbour_sequences": "lengthened",
                                           "dual_mode": "off", "actuator": "buffer"},
                           "overrides": {"dual_mode": "off"},
                           "label": "proposed+: robust, lengthened, no dual mode, actuator buffer"}


def _dual_mode_run(dual_mode: str) -> dict[str, np.ndarray]:
    """fleet-thesis with a disturbance of 0.1 m/s per step on every vehicle: large enough to push
    the fleet out of its terminal sets after it entered them."""
    d = copy.deepcopy(load_scenario("fleet-thesis").data)
    d["scenario"]["steps"] = 60
    d["fleet"]["dual_mode"] = dual_mode
    for veh in d["fleet"]["vehicles"]:
        veh["disturbance"]["amplitude"] = 0.1
    return run_in_process(scenario_from_dict(d)).arrays()


def test_rechecked_dual_mode_leaves_dual_mode_when_3_12_stops_holding() -> None:
    """Algorithm 2: the feedback law (3.13) applies at step k iff (3.12) holds for every agent at k."""
    a = _dual_mode_run("rechecked")
    feedback = (a["mode"] == 1).all(axis=1)
    all_in = a["in_terminal"].all(axis=1)
    np.testing.assert_array_equal(feedback, all_in)
    assert ((a["mode"] == 1) == feedback[:, None]).all()  # the fleet switches together
    exits = np.flatnonzero(feedback[:-1] & ~feedback[1:]) + 1
    assert int(np.argmax(feedback)) == 16 and feedback.sum() == 16 and exits.tolist() == [22, 32, 38, 52]
    # at an exit, some agent is outside Omega(eps) and every agent solves P_i again
    assert all((a["mode"][k] == 0).all() and not a["in_terminal"][k].all() for k in exits)
    # latched: feedback from the first entry on, although (3.12) fails later; off: never
    latched = (_dual_mode_run("latched")["mode"] == 1).all(axis=1)
    assert int(np.argmax(latched)) == 16 and latched[16:].all()
    assert (_dual_mode_run("off")["mode"] == 0).all()
