"""Deception sweep (docs/deception.md): fdi / replay / delay on auv/ca, auv/sc and a fleet link.

Every run goes through the in-process harness (the same nodes on a memory bus), without
packet MACs, as the tables of docs/deception.md. One JSON line per run on stdout: the case,
the method, detection on/off and the metrics that matter.

    .venv/bin/python experiments/deception_sweep.py [auv|fleet|all|link] > sweep.jsonl

``link``: the MAC path (authenticated runs, the proxy without the senders' keys): every
deception kind on auv/ca, auv/sc and veh/3->1 over 600 steps, beside the DoS of the same
schedule, and clean 600-step runs (false alarms).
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
FLEET_WHEN = {"kind": "intervals", "intervals": [[1, 8], [12, 6]],  # before the fleet reaches dual mode
              "max_duration": 8}  # the declared bound N_a is sized from


def run(name: str, rules: list[dict[str, Any]], detection: bool, method: str = "proposed",
        steps: int | None = None, insecure: bool | None = None) -> dict[str, Any]:
    d = copy.deepcopy(load_scenario(name).data)
    d["scenario"]["method"] = method
    if steps is not None:
        d["scenario"]["steps"] = steps
    d["attack"]["rules"] = rules
    d["detection"]["residual"] = detection
    # Default: the rewritten packets reach the controllers (a compromised sender, the residual
    # test's case); insecure=False: the MAC path (the link tables).
    d["security"]["insecure"] = True if insecure is None else insecure
    scn = scenario_from_dict(d)
    t0 = time.monotonic()
    sink = run_in_process(scn)
    with tempfile.TemporaryDirectory() as tmp:
        return sink.finish(Path(tmp), time.monotonic() - t0)


def emit(case: str, m: dict[str, Any], **extra: Any) -> None:
    keep = ("pos_rmse_m", "pos_max_err_m", "buffer_exhausted_steps", "ds_mean_m", "dv_mean_mps", "final_in_omega_star",
            "buffer_exhausted", "state_violations", "detection", "attacked_steps_by_kind", "link_detection",
            "link_false_alarms", "rejected_forged", "stale_packets", "wall_s")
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
    n, link, sc, W = "fleet-thesis", "veh/3->1", "veh/1/sc", FLEET_WHEN
    emit("clean", run(n, [], True), detection=True)
    emit("clean", run(n, [], False, method="standard"), detection=False)
    emit(f"dos {link}", run(n, [{"edges": [link], **W}], False), detection=False)
    emit(f"dos {link}", run(n, [{"edges": [link], **W}], False, method="standard"), detection=False)
    for mag in (0.05, 0.2, 0.5):
        r = {"edges": [link], "kind": "fdi", "mode": "bias", "magnitude": mag, "components": [0], "when": W}
        emit(f"fdi {link} bias s {mag}", run(n, [r], True), detection=True, magnitude=mag)
    emit(f"fdi {link} bias s 0.5", run(n, [r], True, method="standard"), detection=True, magnitude=0.5)
    for restamp in (False, True):
        r = {"edges": [link], "kind": "replay", "delay_steps": 2, "restamp": restamp, "when": W}
        emit(f"replay {link} d=2 restamp={restamp}", run(n, [r], True), detection=True)
    r = {"edges": [link], "kind": "delay", "delay_steps": 2, "when": W}
    emit(f"delay {link} d=2", run(n, [r], True), detection=True)
    emit(f"delay {link} d=2", run(n, [r], True, method="standard"), detection=True)
    emit(f"dos {sc}", run(n, [{"edges": [sc], **W}], False), detection=False)
    for mag in (0.01, 0.05, 0.2):
        r = {"edges": [sc], "kind": "fdi", "mode": "bias", "magnitude": mag, "components": [0], "when": W}
        emit(f"fdi {sc} bias s {mag}", run(n, [r], True), detection=True, magnitude=mag)
        emit(f"fdi {sc} bias s {mag}", run(n, [r], False), detection=False, magnitude=mag)
    emit(f"fdi {sc} bias s 0.2", run(n, [r], False, method="standard"), detection=False, magnitude=0.2)


LINK_KINDS = {
    "fdi bias": {"kind": "fdi", "mode": "bias", "magnitude": 0.5},
    "fdi random": {"kind": "fdi", "mode": "random", "magnitude": 0.2},
    "replay stale d=5": {"kind": "replay", "delay_steps": 5},
    "replay restamped d=5": {"kind": "replay", "delay_steps": 5, "restamp": True},
    "delay d=3": {"kind": "delay", "delay_steps": 3},
}


def link() -> None:
    """The MAC path over 600 steps: authenticated runs (the default), detection off."""
    cases = [("auv-nominal", "auv/sc", AUV_WHEN), ("auv-nominal", "auv/ca", AUV_WHEN),
             ("fleet-thesis", "veh/3->1", {"kind": "bernoulli", "p": 0.1, "max_duration": 10})]
    for name in ("auv-nominal", "fleet-thesis"):
        for method in ("proposed", "standard"):
            emit("clean", run(name, [], False, method=method, steps=600, insecure=False), detection=False)
    for name, edge, when in cases:
        for method in ("proposed", "standard"):
            emit(f"dos {edge}", run(name, [{"edges": [edge], **when}], False, method=method, steps=600,
                                    insecure=False), detection=False, edge=edge)
        for label, rule in LINK_KINDS.items():
            methods = ("proposed", "standard") if label == "fdi bias" else ("proposed",)
            for method in methods:
                emit(f"{label} {edge}", run(name, [{"edges": [edge], **rule, "when": when}], False, method=method,
                                           steps=600, insecure=False), detection=False, edge=edge)


if __name__ == "__main__":
    which = sys.argv[1] if len(sys.argv) > 1 else "all"
    if which in ("fleet", "all"):
        fleet()
    if which in ("auv", "all"):
        auv()
    if which == "link":
        link()
    if which == "auv-deception":
        auv_deception()
