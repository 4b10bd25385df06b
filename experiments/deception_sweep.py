"""Deception sweep (docs/deception.md): fdi / replay / delay on auv/ca, auv/sc and a fleet link.

Every run goes through the in-process harness (the same nodes on a memory bus). One JSON
line per run on stdout: the case, the method, detection on/off and the metrics that matter.

    .venv/bin/python experiments/deception_sweep.py [auv|fleet|all] > sweep.jsonl
"""

from __future__ import annotations

import copy
import json
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from rrmpc.orchestrator.harness import run_in_process
from rrmpc.orchestrator.scenarios import load_scenario
from rrmpc.scenario import scenario_from_dict

AUV_WHEN = {"kind": "intervals", "intervals": [[100, 20], [300, 20], [450, 20]]}
FLEET_WHEN = {"kind": "intervals", "intervals": [[20, 10], [60, 10]]}


def run(name: str, rules: list[dict[str, Any]], detection: bool, method: str = "proposed",
        steps: int | None = None) -> dict[str, Any]:
    d = copy.deepcopy(load_scenario(name).data)
    d["scenario"]["method"] = method
    if steps is not None:
        d["scenario"]["steps"] = steps
    d["attack"]["rules"] = rules
    d["detection"]["residual"] = detection
    scn = scenario_from_dict(d)
    t0 = time.monotonic()
    sink = run_in_process(scn)
    with tempfile.TemporaryDirectory() as tmp:
        return sink.finish(Path(tmp), time.monotonic() - t0)


def emit(case: str, m: dict[str, Any], **extra: Any) -> None:
    keep = ("pos_rmse_m", "pos_max_err_m", "buffer_exhausted_steps", "ds_mean_m", "dv_mean_mps", "final_in_omega_star",
            "buffer_exhausted", "state_violations", "detection", "attacked_steps_by_kind", "wall_s")
    print(json.dumps({"case": case, "method": m["method"], **extra, **{k: m[k] for k in keep if k in m}}), flush=True)


def auv() -> None:
    name = "auv-nominal"
    emit("clean", run(name, [], True), detection=True)
    emit("clean", run(name, [], False), detection=False)
    dos = {"edges": ["auv/sc"], **AUV_WHEN}
    emit("dos auv/sc", run(name, [dos], False), detection=False)
    emit("dos auv/ca", run(name, [{**dos, "edges": ["auv/ca"]}], False), detection=False)
    auv_deception()


def auv_deception() -> None:
    name = "auv-nominal"
    for mag in (0.01, 0.1, 0.5, 2.0):
        rule = {"edges": ["auv/sc"], "kind": "fdi", "mode": "bias", "magnitude": mag, "components": [1],
                "when": AUV_WHEN}
        emit(f"fdi auv/sc bias y {mag} m", run(name, [rule], True), detection=True, magnitude=mag)
        if mag == 0.5:
            emit(f"fdi auv/sc bias y {mag} m", run(name, [rule], False), detection=False, magnitude=mag)
            emit(f"fdi auv/sc bias y {mag} m", run(name, [rule], False, method="standard"), detection=False,
                 magnitude=mag)
    for d in (5, 20):
        rule = {"edges": ["auv/sc"], "kind": "replay", "delay_steps": d, "restamp": True, "when": AUV_WHEN}
        emit(f"replay auv/sc restamped d={d}", run(name, [rule], True), detection=True, delay=d)
        if d == 5:
            emit(f"replay auv/sc restamped d={d}", run(name, [rule], False), detection=False, delay=d)
            emit(f"replay auv/sc restamped d={d}", run(name, [rule], False, method="standard"), detection=False,
                 delay=d)
    rule = {"edges": ["auv/sc"], "kind": "delay", "delay_steps": 3, "when": AUV_WHEN}
    emit("delay auv/sc d=3", run(name, [rule], True), detection=True, delay=3)
    rule = {"edges": ["auv/ca"], "kind": "fdi", "mode": "scale", "magnitude": 3.0, "when": AUV_WHEN}
    emit("fdi auv/ca scale 3.0", run(name, [rule], True), detection=True, magnitude=3.0)
    emit("fdi auv/ca scale 3.0", run(name, [rule], False, method="standard"), detection=False, magnitude=3.0)
    rule = {"edges": ["auv/ca"], "kind": "replay", "delay_steps": 5, "when": AUV_WHEN}
    emit("replay auv/ca stale d=5", run(name, [rule], True), detection=True, delay=5)
    rule = {"edges": ["auv/ca"], "kind": "delay", "delay_steps": 3, "when": AUV_WHEN}
    emit("delay auv/ca d=3", run(name, [rule], True), detection=True, delay=3)


def fleet() -> None:
    name = "fleet-thesis"
    emit("clean", run(name, [], True), detection=True)
    emit("clean", run(name, [], False), detection=False)
    link = "veh/3->1"
    emit(f"dos {link}", run(name, [{"edges": [link], **FLEET_WHEN}], False), detection=False)
    emit(f"dos {link}", run(name, [{"edges": [link], **FLEET_WHEN}], False, method="standard"), detection=False)
    for mag in (0.05, 0.2, 0.5):
        rule = {"edges": [link], "kind": "fdi", "mode": "bias", "magnitude": mag, "components": [0], "when": FLEET_WHEN}
        emit(f"fdi {link} bias s {mag} m", run(name, [rule], True), detection=True, magnitude=mag)
    rule = {"edges": [link], "kind": "replay", "delay_steps": 2, "restamp": True, "when": FLEET_WHEN}
    emit(f"replay {link} restamped d=2", run(name, [rule], True), detection=True, delay=2)
    rule = {"edges": [link], "kind": "delay", "delay_steps": 2, "when": FLEET_WHEN}
    emit(f"delay {link} d=2", run(name, [rule], True), detection=True, delay=2)
    sc = "veh/1/sc"
    emit(f"dos {sc}", run(name, [{"edges": [sc], **FLEET_WHEN}], False), detection=False)
    for mag in (0.01, 0.05, 0.2):
        rule = {"edges": [sc], "kind": "fdi", "mode": "bias", "magnitude": mag, "components": [0], "when": FLEET_WHEN}
        emit(f"fdi {sc} bias s {mag} m", run(name, [rule], True), detection=True, magnitude=mag)
        if mag == 0.2:
            emit(f"fdi {sc} bias s {mag} m", run(name, [rule], False), detection=False, magnitude=mag)
            emit(f"fdi {sc} bias s {mag} m", run(name, [rule], False, method="standard"), detection=False,
                 magnitude=mag)
    rule = {"edges": [sc], "kind": "replay", "delay_steps": 3, "restamp": True, "when": FLEET_WHEN}
    emit(f"replay {sc} restamped d=3", run(name, [rule], True), detection=True, delay=3)


if __name__ == "__main__":
    which = sys.argv[1] if len(sys.argv) > 1 else "all"
    if which in ("fleet", "all"):
        fleet()
    if which in ("auv", "all"):
        auv()
    if which == "auv-deception":
        auv_deception()
