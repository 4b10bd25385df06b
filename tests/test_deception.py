"""Deception attacks in the proxy (fdi, replay, delay) and the controllers' residual detector.

Reference numbers come from runs of the built-in scenarios through the in-process harness
(the same nodes on a memory bus; bit-identical to the distributed run).
"""

from __future__ import annotations

import copy
import importlib

import numpy as np
import pytest

from rrmpc.agents.detector import InputLog, ResidualDetector, chi2_quantile, chi2_sf
from rrmpc.attacker import tamper
from rrmpc.attacker.core import AttackerCore
from rrmpc.attacker.node import AttackerNode
from rrmpc.orchestrator.harness import run_in_process
from rrmpc.orchestrator.scenarios import load_scenario
from rrmpc.scenario import scenario_from_dict
from rrmpc.scenario.attacks import AttackPlan
from rrmpc.scenario.schedules import FdiAction, schedule_from_dict
from rrmpc.wire.bus import MemoryBus
from rrmpc.wire.errors import ConfigError, ScheduleError
from rrmpc.wire.packets import DataPacket, decode, decode_control, encode
from rrmpc.wire.runtime import RoleRuntime

RUN = "deception-test"
AUV = ["auv/sc", "auv/ca"]
WHEN = {"kind": "intervals", "intervals": [[5, 4]]}


def packet(k: int, x: np.ndarray, edge: str = "auv/sc", sender: str = "plant") -> bytes:
    return encode(DataPacket(RUN, sender, edge, k, 0.1 * k, {"x": x}, {}))


def scenario(name: str, rules: list[dict] | None = None, detection: bool = False, steps: int | None = None,
             method: str | None = None, insecure: bool | None = None):
    """A built-in scenario with changes. A detector test (``detection=True``) models a
    compromised sender (a lying sensor that holds its key): its packets reach the controller,
    which is what an unauthenticated run gives; with the MAC on, the proxy's rewrites are
    rejected before any detector sees them (tested separately)."""
    d = copy.deepcopy(load_scenario(name).data)
    d["security"]["insecure"] = detection if insecure is None else insecure
    if rules is not None:
        d["attack"]["rules"] = rules
    if steps is not None:
        d["scenario"]["steps"] = steps
    if method is not None:
        d["scenario"]["method"] = method
    d["detection"]["residual"] = detection
    return scenario_from_dict(d)


# ----------------------------------------------------------------------------- validation
@pytest.mark.parametrize("d, msg", [
    ({"kind": "fdi", "mode": "bias", "magnitude": 1}, "missing key 'when' for kind 'fdi'"),
    ({"kind": "fdi", "when": WHEN, "magnitude": 1}, "missing key 'mode' for kind 'fdi'"),
    ({"kind": "fdi", "when": WHEN, "mode": "offset", "magnitude": 1}, "key 'mode' for kind 'fdi' must be one of"),
    ({"kind": "fdi", "when": WHEN, "mode": "random", "magnitude": -1}, "key 'magnitude' for kind 'fdi'"),
    ({"kind": "fdi", "when": WHEN, "mode": "bias", "magnitude": True}, "key 'magnitude' for kind 'fdi'"),
    ({"kind": "fdi", "when": WHEN, "mode": "bias", "magnitude": 1, "components": [-1]}, "key 'components'"),
    ({"kind": "fdi", "when": WHEN, "mode": "bias", "magnitude": 1, "arrays": []}, "key 'arrays'"),
    ({"kind": "fdi", "when": WHEN, "mode": "bias", "magnitude": 1, "compromised_key": 1}, "key 'compromised_key'"),
    ({"kind": "fdi", "when": WHEN, "mode": "bias", "magnitude": 1, "delay_steps": 2}, "unknown key 'delay_steps'"),
    ({"kind": "fdi", "when": "always", "mode": "bias", "magnitude": 1}, "key 'when' for kind 'fdi' must be a timing"),
    ({"kind": "fdi", "when": {"kind": "bernoulli", "p": 2}, "mode": "bias", "magnitude": 1},
     "key 'when': key 'p' for kind 'bernoulli'"),
    ({"kind": "fdi", "when": {"kind": "replay", "delay_steps": 1}, "mode": "bias", "magnitude": 1},
     "key 'when' for kind 'fdi' must be a timing table"),
    ({"kind": "replay", "when": WHEN}, "missing key 'delay_steps' for kind 'replay'"),
    ({"kind": "replay", "when": WHEN, "delay_steps": 0}, "key 'delay_steps' for kind 'replay' must be an integer >= 1"),
    ({"kind": "replay", "when": WHEN, "delay_steps": 2, "restamp": "yes"}, "key 'restamp'"),
    ({"kind": "delay", "when": WHEN, "delay_steps": 1.5}, "key 'delay_steps' for kind 'delay'"),
    ({"kind": "delay", "when": WHEN, "delay_steps": 2, "restamp": True}, "unknown key 'restamp' for kind 'delay'"),
])
def test_deception_rule_errors_are_one_line(d, msg):
    with pytest.raises(ScheduleError) as exc:
        schedule_from_dict(d, rule=3)
    text = str(exc.value)
    assert text.startswith("attack rule 3: ") and msg in text and "\n" not in text


def test_scenario_rejects_bad_deception_rule_and_detection_keys():
    d = copy.deepcopy(load_scenario("auv-nominal").data)
    d["attack"]["rules"] = [{"edges": ["auv/sc"], "kind": "delay", "when": WHEN, "delay_steps": 0}]
    with pytest.raises(ConfigError, match=r"^attack rule 1: key 'delay_steps' for kind 'delay'") as exc:
        scenario_from_dict(d)
    assert "\n" not in str(exc.value)
    d = copy.deepcopy(load_scenario("auv-nominal").data)
    d["detection"] = {"residual": 1}
    with pytest.raises(ConfigError, match=r"^detection.residual: expected true or false"):
        scenario_from_dict(d)
    d["detection"] = {"false_alarm_rate": 0.0}
    with pytest.raises(ConfigError, match="detection.false_alarm_rate"):
        scenario_from_dict(d)


def test_round_trip_and_plan_is_pure():
    rules = [{"edges": ["auv/sc"], "kind": "fdi", "mode": "random", "magnitude": 0.3,
              "when": {"kind": "bernoulli", "p": 0.3}},
             {"edges": ["auv/sc"], "kind": "intervals", "intervals": [[10, 2]]},
             {"edges": ["auv/ca"], "kind": "replay", "delay_steps": 3, "when": {"kind": "bernoulli", "p": 0.2}}]
    a, b = AttackPlan(rules, AUV, 60, 7), AttackPlan(rules, AUV, 60, 7)
    assert [a.kind_at(e, k) for e in AUV for k in range(60)] == [b.kind_at(e, k) for e in AUV for k in range(60)]
    assert a.to_json() == b.to_json()
    assert a.kind_at("auv/sc", 10) == "dos" and a.kind_at("auv/sc", 11) == "dos"  # DoS wins
    assert a.kind_at("auv/sc", 0) is None  # Remark 2
    assert schedule_from_dict(a.schedules[0].to_dict()) == a.schedules[0]
    assert AttackPlan(rules, AUV, 60, 8).to_json() != a.to_json()
    scn = scenario("auv-nominal", [{**r} for r in rules], steps=60)
    assert scenario_from_dict(copy.deepcopy(scn.data)).attack_plan().to_json()["deception"] == \
        scn.attack_plan().to_json()["deception"]


# ----------------------------------------------------------------------------- the proxy on real bytes
def _node(rules: list[dict], steps: int = 20):
    bus = MemoryBus()
    rt = RoleRuntime("attacker", RUN, bus)
    node = AttackerNode(rt, AttackerCore(AttackPlan(rules, AUV, steps, 1)))
    rx: list[bytes] = []
    decisions: list[dict] = []
    bus.subscribe(rt.keys.rx("auv/sc"), lambda _k, p: rx.append(p))
    bus.subscribe(rt.keys.status("attacker"), lambda _k, p: decisions.append(decode_control(p, RUN)[1]))

    def send(k: int, x: np.ndarray) -> bytes:
        raw = packet(k, x)
        bus.publish(rt.keys.tx("auv/sc"), raw)
        bus.drain()
        return raw

    return node, send, rx, decisions


def test_fdi_changes_the_arrays_by_the_stated_bound_and_keeps_the_header():
    x = np.array([1.0, 2.0, 0.5, 5.0, 0.1, -0.2])
    for mode, mag in (("bias", 0.7), ("scale", 3.0), ("random", 0.25)):
        rules = [{"edges": ["auv/sc"], "kind": "fdi", "mode": mode, "magnitude": mag, "components": [0, 1],
                  "when": WHEN}]
        _, send, rx, decisions = _node(rules)
        sent = [send(k, x + k) for k in range(10)]
        assert [d["action"] for d in decisions] == ["forward"] * 5 + ["fdi"] * 4 + ["forward"]
        assert all(d["forwarded"] for d in decisions)
        assert rx[4] == sent[4] and rx[9] == sent[9]  # clean steps: the original bytes
        for k in range(5, 9):
            got = decode(rx[k], run_id=RUN, edge="auv/sc")
            orig = decode(sent[k], run_id=RUN, edge="auv/sc")
            assert (got.k, got.t_gen, got.sender) == (orig.k, orig.t_gen, orig.sender)
            delta = got.arrays["x"] - orig.arrays["x"]
            assert np.all(delta[2:] == 0.0)
            if mode == "bias":
                np.testing.assert_allclose(delta[:2], mag, rtol=0, atol=1e-12)
            elif mode == "scale":
                np.testing.assert_allclose(got.arrays["x"][:2], mag * orig.arrays["x"][:2], rtol=1e-15)
            else:
                assert np.all(np.abs(delta[:2]) <= mag) and np.all(delta[:2] != 0.0)


def test_fdi_random_is_seeded_per_packet():
    spec = FdiAction(when=schedule_from_dict(WHEN), mode="random", magnitude=1.0)
    rules = [{"edges": ["auv/sc"], "kind": "fdi", "mode": "random", "magnitude": 1.0, "when": WHEN}]
    outs = []
    for _ in range(2):
        _, send, rx, _ = _node(rules)
        for k in range(10):
            send(k, np.zeros(6))
        outs.append(rx)
    assert outs[0] == outs[1]
    assert spec.apply(np.zeros((2, 3)), np.random.default_rng(0)).shape == (2, 3)


def test_replay_resends_exactly_the_bytes_of_step_k_minus_d():
    rules = [{"edges": ["auv/sc"], "kind": "replay", "delay_steps": 3, "when": WHEN}]
    _, send, rx, decisions = _node(rules)
    sent = [send(k, np.full(6, float(k))) for k in range(10)]
    assert rx[:5] == sent[:5]
    for n, k in enumerate(range(5, 9)):
        assert rx[5 + n] == sent[k - 3]  # byte for byte
        assert decisions[k] == {"edge": "auv/sc", "k": k, "forwarded": False, "action": "replay", "released": [k - 3]}
    assert rx[9] == sent[9] and len(rx) == 10


def test_restamped_replay_claims_the_fresh_step():
    rules = [{"edges": ["auv/sc"], "kind": "replay", "delay_steps": 2, "restamp": True, "when": WHEN}]
    _, send, rx, decisions = _node(rules)
    sent = [send(k, np.full(6, float(k))) for k in range(8)]
    got = decode(rx[6], run_id=RUN, edge="auv/sc")
    assert got.k == 6 and got.t_gen == pytest.approx(0.6) and np.all(got.arrays["x"] == 4.0)
    assert decisions[6]["forwarded"] is True and decisions[6]["action"] == "replay"
    assert rx[6] != sent[4] and rx[6] != sent[6]


def test_delay_republishes_at_k_plus_d():
    rules = [{"edges": ["auv/sc"], "kind": "delay", "delay_steps": 2, "when": WHEN}]
    _, send, rx, decisions = _node(rules)
    sent = [send(k, np.full(6, float(k))) for k in range(12)]
    actions = [(d["k"], d["action"], d.get("released", [])) for d in decisions]
    assert actions[5:11] == [(5, "hold", []), (6, "hold", []), (7, "hold", [5]), (8, "hold", [6]),
                             (9, "forward", [7]), (10, "forward", [8])]
    # published in order: released first, then the step's own packet
    assert rx == sent[:5] + [sent[5], sent[6], sent[7], sent[9], sent[8], sent[10], sent[11]]


def test_dos_decisions_unchanged():
    rules = [{"edges": ["auv/sc"], "kind": "bernoulli", "p": 0.4}]
    plan = AttackPlan(rules, AUV, 50, 3)
    a, b = AttackerCore(plan), AttackerCore(plan)
    for k in range(50):
        dec = a.decide("auv/sc", k, packet(k, np.zeros(6)))
        assert dec.forwarded == b.forward("auv/sc", k)
        assert dec.action == ("forward" if dec.forwarded else "drop")
    assert a.record() == b.record()


# ----------------------------------------------------------------------------- the MAC path
def _auth():
    try:
        return importlib.import_module("rrmpc.wire.auth")
    except ImportError:
        return None


def test_rewritten_packet_fails_its_mac():
    from rrmpc.wire.auth import generate_keyrings
    from rrmpc.wire.errors import PacketError
    from rrmpc.wire.packets import decode

    rings = generate_keyrings(RUN, ("plant", "controller/auv", "attacker"), {"auv/sc": ("controller/auv",)})
    raw = encode(DataPacket(RUN, "plant", "auv/sc", 5, 0.5, {"x": np.ones(6)}, {}), rings["plant"])
    ok = decode(raw, run_id=RUN, edge="auv/sc", ring=rings["controller/auv"])
    assert np.array_equal(ok.arrays["x"], np.ones(6))
    bad = tamper.rewrite_arrays(raw, lambda _n, a: a + 1.0, tagged=True)
    assert bad != raw and len(bad) == len(raw)
    with pytest.raises(PacketError) as info:
        decode(bad, run_id=RUN, edge="auv/sc", ring=rings["controller/auv"])
    assert info.value.code == "forged"


def test_fdi_under_the_mac_is_exactly_a_dos_loss():
    """With authenticated packets an FDI'd measurement fails its MAC and becomes a loss: the run
    is bit-identical to the same steps jammed as plain DoS."""
    when = {"kind": "intervals", "intervals": [[20, 6]]}
    fdi = {"edges": ["auv/sc"], "kind": "fdi", "mode": "bias", "magnitude": 2.0, "components": [1], "when": when}
    dos = {"edges": ["auv/sc"], "kind": "intervals", "intervals": [[20, 6]]}
    a = run_in_process(scenario("auv-nominal", [fdi], steps=60, insecure=False)).arrays()
    b = run_in_process(scenario("auv-nominal", [dos], steps=60, insecure=False)).arrays()
    for key in ("x", "F_applied", "source", "control_status"):
        assert np.array_equal(a[key], b[key]), key


LINK_CASES = [("auv-nominal", "auv/sc"), ("auv-nominal", "auv/ca"), ("fleet-thesis", "veh/3->1")]
LINK_KINDS = [{"kind": "fdi", "mode": "bias", "magnitude": 0.5}, {"kind": "fdi", "mode": "random", "magnitude": 0.1},
              {"kind": "replay", "delay_steps": 3}, {"kind": "replay", "delay_steps": 3, "restamp": True},
              {"kind": "delay", "delay_steps": 2}]
LINK_WHEN = {"kind": "bernoulli", "p": 0.3, "max_duration": 10}


def _metrics(scn) -> dict:
    import tempfile
    from pathlib import Path

    with tempfile.TemporaryDirectory() as tmp:
        return run_in_process(scn).finish(Path(tmp), 0.0)


@pytest.mark.parametrize("name, edge", LINK_CASES)
@pytest.mark.parametrize("rule", LINK_KINDS, ids=lambda r: "-".join(str(v) for v in r.values()))
def test_every_deception_kind_is_caught_on_the_link_and_becomes_a_dos_loss(name, edge, rule):
    """MAC path: the receivers refuse every deceived packet (a rewrite fails its MAC, a replay
    or a delay is older than the step), with no false alarm, and the run is bit-identical to
    the same steps jammed as DoS."""
    deceive = {"edges": [edge], **rule, "when": LINK_WHEN}
    dos = {"edges": [edge], **LINK_WHEN}
    a = scenario(name, [deceive], steps=40, insecure=False)
    m = _metrics(a)
    (kind,) = [k for k in m["link_detection"][edge] if k in ("fdi", "replay", "delay")]
    got = m["link_detection"][edge][kind]
    assert got["attacked_steps"] == m["attacked_steps_by_kind"][edge][kind] >= 5
    assert got["recall"] == 1.0 and got["detected"] == got["attacked_steps"]
    assert (got["rejected"] > 0) == (rule["kind"] == "fdi" or bool(rule.get("restamp")))
    assert m["link_detection"][edge]["false_alarms"] == 0 and m["link_detection"][edge]["clean_steps"] > 20
    x, y = run_in_process(a).arrays(), run_in_process(scenario(name, [dos], steps=40, insecure=False)).arrays()
    assert np.array_equal(x["x"], y["x"])


def test_without_a_mac_a_rewrite_is_accepted_and_with_a_stolen_key_too():
    """The link catches nothing of an FDI in an insecure run, nor of one signed with the
    sender's compromised key: both runs are then the same, and differ from the DoS run."""
    fdi = {"edges": ["auv/sc"], "kind": "fdi", "mode": "bias", "magnitude": 0.5, "components": [1],
           "when": LINK_WHEN}
    open_run = scenario("auv-nominal", [fdi], steps=40, insecure=True)
    stolen = scenario("auv-nominal", [{**fdi, "compromised_key": True}], steps=40, insecure=False)
    for scn in (open_run, stolen):
        got = _metrics(scn)["link_detection"]["auv/sc"]["fdi"]
        assert got["attacked_steps"] >= 5 and got["detected"] == 0 and got["recall"] == 0.0
    a, b = run_in_process(open_run).arrays(), run_in_process(stolen).arrays()
    assert np.array_equal(a["x"], b["x"])
    dos = run_in_process(scenario("auv-nominal", [{"edges": ["auv/sc"], **LINK_WHEN}], steps=40)).arrays()
    assert not np.array_equal(a["x"], dos["x"])


def test_rewriting_keeps_unknown_fields_so_a_mac_cannot_match():
    import msgpack

    obj = msgpack.unpackb(packet(5, np.ones(6)), raw=False)
    obj["mac"] = b"\x01" * 32  # what a signed packet carries
    raw = msgpack.packb(obj, use_bin_type=True)
    out = msgpack.unpackb(tamper.rewrite_arrays(raw, lambda _n, a: a + 1.0), raw=False)
    assert out["mac"] == obj["mac"] and list(out) == list(obj) and out["arrays"] != obj["arrays"]


def test_compromised_key_uses_the_signing_hook():
    rules = [{"edges": ["auv/sc"], "kind": "fdi", "mode": "bias", "magnitude": 1.0, "compromised_key": True,
              "when": WHEN}]
    seen: list[str] = []
    core = AttackerCore(AttackPlan(rules, AUV, 20, 1), resign=lambda p, who: (seen.append(who), p + b"")[1])
    core.decide("auv/sc", 5, packet(5, np.zeros(6)), sender="plant")
    assert seen == ["plant"]


# ----------------------------------------------------------------------------- detector
def test_chi2_quantiles():
    assert chi2_quantile(0.999, 6) == pytest.approx(22.4577, abs=1e-4)
    assert chi2_quantile(0.95, 2) == pytest.approx(5.9915, abs=1e-4)
    assert chi2_sf(chi2_quantile(1 - 1e-3, 4), 4) == pytest.approx(1e-3, rel=1e-8)


def test_detector_statistic_on_a_linear_toy():
    # x+ = x + u + w, |w| <= 0.1: sigma(1) = margin * 0.1 / sqrt(3)
    det = ResidualDetector(lambda x, u, j, w: x + u + w, [0.1], InputLog(1), 1e-3, margin=1.0)
    assert not det.check(0, np.array([0.0])).alarm
    det.inputs.record(0, np.array([[1.0]]))
    v = det.check(1, np.array([1.05]))
    assert not v.alarm and v.statistic == pytest.approx(0.05**2 / (0.1**2 / 3))
    det.inputs.record(1, np.array([[1.0]]))
    v = det.check(2, np.array([3.0]))
    assert v.alarm and det.k_acc == 1


def test_fleet_clean_run_has_no_false_alarm_and_a_large_bias_is_caught():
    clean = run_in_process(scenario("fleet-thesis", detection=True)).finish
    import tempfile
    from pathlib import Path

    with tempfile.TemporaryDirectory() as tmp:
        m = clean(Path(tmp), 0.0)
    alpha = 1e-3
    for edge, d in m["detection"].items():
        assert d["tested_steps"] == 100 and d["false_alarms"] == 0, edge
        # statistical bound: with alpha = 1e-3 and 99 tests, P(>= 2 alarms) < 5e-3
        assert d["clean_statistic_max"] < chi2_quantile(1 - alpha, 2)
    when = {"kind": "intervals", "intervals": [[20, 10], [60, 10]], "max_duration": 10}  # declared: sizes N_a
    rule = {"edges": ["veh/1/sc"], "kind": "fdi", "mode": "bias", "magnitude": 0.2, "components": [0], "when": when}
    with tempfile.TemporaryDirectory() as tmp:
        m = run_in_process(scenario("fleet-thesis", [rule], detection=True)).finish(Path(tmp), 0.0)
    d = m["detection"]["veh/1/sc"]
    assert (d["attacked_tested_steps"], d["detected"], d["false_alarms"]) == (20, 20, 0)
    assert d["recall"] == 1.0 and d["precision"] == 1.0
    assert m["attacked_steps_by_kind"]["veh/1/sc"] == {"dos": 0, "fdi": 20, "replay": 0, "delay": 0}


def test_auv_clean_run_has_no_false_alarm_and_a_bias_is_detected_at_once():
    import tempfile
    from pathlib import Path

    with tempfile.TemporaryDirectory() as tmp:
        m = run_in_process(scenario("auv-nominal", steps=60, detection=True)).finish(Path(tmp), 0.0)
    d = m["detection"]["auv/sc"]
    assert d["tested_steps"] == 60 and d["alarms"] == 0 and d["clean_statistic_max"] < 10.0
    assert m["pos_rmse_m"] == pytest.approx(0.0589, abs=5e-4)
    rule = {"edges": ["auv/sc"], "kind": "fdi", "mode": "bias", "magnitude": 2.0, "components": [1],
            "when": {"kind": "intervals", "intervals": [[30, 5]]}}
    with tempfile.TemporaryDirectory() as tmp:
        on = run_in_process(scenario("auv-nominal", [rule], steps=60, detection=True)).finish(Path(tmp), 0.0)
        off = run_in_process(scenario("auv-nominal", [rule], steps=60, insecure=True)).finish(Path(tmp), 0.0)
        mac_run = run_in_process(scenario("auv-nominal", [rule], steps=60, insecure=False))
        mac = mac_run.finish(Path(tmp), 0.0)
    d = on["detection"]["auv/sc"]
    assert (d["attacked_tested_steps"], d["detected"], d["false_alarms"]) == (5, 5, 0)
    # A lying sensor (its key compromised): the detector is what saves the run ...
    assert on["pos_rmse_m"] < 0.1 < off["pos_rmse_m"]
    # ... while a proxy that rewrites without the key is stopped by the MAC alone.
    assert mac["pos_rmse_m"] < 0.1
    assert (mac_run.arrays()["control_status"][30:35] == -1).all()  # no usable measurement: nothing sent


# ----------------------------------------------------------------------------- determinism, bit-identity
def test_deception_runs_are_deterministic():
    rules = [{"edges": ["veh/3->1"], "kind": "delay", "delay_steps": 2,
              "when": {"kind": "bernoulli", "p": 0.3, "max_duration": 10}},
             {"edges": ["veh/2/sc"], "kind": "fdi", "mode": "random", "magnitude": 0.05,
              "when": {"kind": "bernoulli", "p": 0.2, "max_duration": 10}}]
    a = run_in_process(scenario("fleet-thesis", rules, detection=True)).arrays()
    b = run_in_process(scenario("fleet-thesis", rules, detection=True)).arrays()
    assert a.keys() == b.keys()
    for k in a:
        np.testing.assert_array_equal(a[k], b[k])


def test_detector_off_is_bit_identical():
    base = load_scenario("fleet-thesis")
    d = copy.deepcopy(base.data)
    del d["detection"]
    a = run_in_process(base).arrays()
    b = run_in_process(scenario_from_dict(d)).arrays()
    for k in a:
        np.testing.assert_array_equal(a[k], b[k])
    import tempfile
    from pathlib import Path

    with tempfile.TemporaryDirectory() as tmp:
        m = run_in_process(base).finish(Path(tmp), 0.0)
    assert "detection" not in m and "attacked_steps_by_kind" not in m  # metrics.json keeps its keys


@pytest.mark.slow
def test_distributed_deception_run_is_bit_identical_to_in_process(tmp_path):
    import json

    from runs import assert_identical, load_npz, rrmpc

    from rrmpc.scenario import dump_toml

    when = {"kind": "intervals", "intervals": [[1, 8], [12, 6]], "max_duration": 8}
    rules = [{"edges": ["veh/3->1"], "kind": "fdi", "mode": "bias", "magnitude": 0.2, "components": [0], "when": when},
             {"edges": ["veh/1/sc"], "kind": "replay", "delay_steps": 3, "restamp": True, "when": when},
             {"edges": ["veh/2/ca"], "kind": "delay", "delay_steps": 2, "when": when},
             {"edges": ["veh/4/sc"], "kind": "replay", "delay_steps": 1, "when": when}]
    scn = scenario("fleet-thesis", rules, detection=True, steps=40)
    path = tmp_path / "deception.toml"
    path.write_text(dump_toml(scn.data))
    out = tmp_path / "run"
    r = rrmpc("run", str(path), "--out", str(out), "--no-figures", "--quiet", timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    assert_identical(load_npz(out / "trajectory.npz"), run_in_process(scn).arrays())
    applied = json.loads((out / "attacks.json").read_text())["applied"]
    # a replay with nothing recorded d steps back (k < d + 1) drops the fresh packet
    assert {a["action"] for a in applied} == {"forward", "fdi", "replay", "hold", "drop"}
    assert any(a.get("released") for a in applied)
