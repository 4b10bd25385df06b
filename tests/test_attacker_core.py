"""Attack plan and attacker core: selectors, seeding, determinism, ground truth."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from rrmpc.attacker.core import AttackerCore
from rrmpc.scenario.attacks import AttackPlan, edge_stream, expand_selector
from rrmpc.wire.errors import ScheduleError, SelectorError

ROOT = Path(__file__).resolve().parents[1]

AUV = ["auv/ca", "auv/sc"]
# fleet of 4: 1<-3, 2<-1, 3<-2, 4<-3, 3<-4, plus every vehicle's own loop
FLEET = ["veh/3->1", "veh/1->2", "veh/2->3", "veh/4->3", "veh/3->4"] + [
    f"veh/{i}/{link}" for i in range(1, 5) for link in ("ca", "sc")]


# -- selectors ---------------------------------------------------------------

@pytest.mark.parametrize("sel, expected", [
    ("auv/ca", ["auv/ca"]),
    ("auv/sc", ["auv/sc"]),
    ("3->1", ["veh/3->1"]),
    ("veh/3->1", ["veh/3->1"]),
    ("veh/3->veh/1", ["veh/3->1"]),
    ("*->3", ["veh/2->3", "veh/4->3"]),
    ("3->*", ["veh/3->1", "veh/3->4"]),
    ("*->*", ["veh/3->1", "veh/1->2", "veh/2->3", "veh/4->3", "veh/3->4"]),
    ("agent:3", ["veh/3->1", "veh/2->3", "veh/4->3", "veh/3->4"]),
    ("agent:1", ["veh/3->1", "veh/1->2"]),
    ("veh/2/ca", ["veh/2/ca"]),
    ("veh/4/sc", ["veh/4/sc"]),
    ("veh/*/ca", ["veh/1/ca", "veh/2/ca", "veh/3/ca", "veh/4/ca"]),
])
def test_expand_selector(sel, expected):
    assert expand_selector(sel, FLEET + AUV) == expected


@pytest.mark.parametrize("sel, msg", [
    ("1->3", "matches no edge"),
    ("*->9", "matches no edge"),
    ("agent:9", "matches no edge"),
    ("veh/7/ca", "matches no edge"),
    ("auv/ca", "matches no edge"),  # not in a fleet scenario
    ("0->1", "malformed"),
    ("01->2", "malformed"),
    ("1 -> 2", "malformed"),
    ("agent:*", "malformed"),
    ("veh/1/xx", "malformed"),
    ("auv/*", "malformed"),
    ("", "malformed"),
])
def test_expand_selector_errors(sel, msg):
    with pytest.raises(SelectorError) as exc:
        expand_selector(sel, FLEET)
    assert msg in str(exc.value) and repr(sel) in str(exc.value)
    assert "\n" not in str(exc.value)


def test_selector_not_a_string():
    with pytest.raises(SelectorError, match="must be a string"):
        expand_selector(3, FLEET)


# -- plan --------------------------------------------------------------------

def test_plan_intervals_or_and_queries():
    rules = [
        {"edges": ["auv/ca"], "kind": "intervals", "intervals": [[50, 5]]},
        {"edges": ["auv/ca"], "kind": "intervals", "intervals": [[53, 4], [100, 2]]},
    ]
    plan = AttackPlan(rules, AUV, steps=200, seed=1)
    assert plan.intervals("auv/ca") == [(50, 7), (100, 2)]
    assert plan.attacked_steps("auv/ca") == 9
    assert plan.attacked_steps("auv/sc") == 0
    assert plan.intervals("auv/sc") == []
    assert plan.jammed("auv/ca", 50) and plan.jammed("auv/ca", 56) and not plan.jammed("auv/ca", 57)
    assert not plan.jammed("auv/ca", 200) and not plan.jammed("auv/ca", -1)
    assert not plan.jammed("veh/1/ca", 50)  # unknown edge
    t = plan.table()
    assert set(t) == set(AUV) and t["auv/ca"].dtype == bool and t["auv/ca"].shape == (200,)
    t["auv/ca"][:] = False  # a copy
    assert plan.jammed("auv/ca", 50)
    assert plan.n_a is None and plan.longest_burst == 7  # intervals without max_duration declare no bound
    assert plan.attacked_edge_steps == 9
    # declared bounds: each rule's own; the OR of two rules can merge beyond them (longest_burst)
    declared = AttackPlan([{**rules[0], "max_duration": 5}, {**rules[1], "max_duration": 4}], AUV, 200, 1)
    assert declared.n_a == 5 and declared.declared_n_a(["auv/ca"]) == 5 and declared.longest_burst == 7


def test_plan_no_rules():
    plan = AttackPlan([], FLEET, steps=10, seed=0)
    assert plan.n_a is None and plan.attacked_edge_steps == 0
    assert all(not a.any() for a in plan.table().values())


def test_plan_n_a_frequency_duration():
    rules = [{"edges": ["3->*", "1->2"], "kind": "frequency-duration", "alpha": 5, "gamma": 0.5},
             {"edges": ["*->3"], "kind": "frequency-duration", "alpha": 3, "gamma": 0.25},
             {"edges": ["veh/1/ca"], "kind": "intervals", "intervals": [[1, 4]]}]
    plan = AttackPlan(rules, FLEET, steps=300, seed=4)
    links = [e for e in FLEET if "->" in e]
    assert plan.declared_n_a(links) == 10  # max(ceil(5/0.5), ceil(3/0.75)); the veh/1/ca rule does not count
    assert plan.n_a is None  # over every edge: the intervals rule declares no bound
    assert 4 <= plan.longest_burst <= 10
    assert plan.attacked_steps("veh/2->3") > 0
    # OR-ing rules on one edge may merge bursts beyond N_a: longest_burst reports that
    both = AttackPlan([rules[0], {**rules[0], "edges": ["3->1"]}], FLEET, steps=300, seed=4)
    assert both.n_a == 10 and both.longest_burst >= both.intervals("veh/3->1")[0][1]


DECLARED = [
    ({"kind": "bounded-random", "max_duration": 6, "min_duration": 2, "rate": 0.2}, 6),
    ({"kind": "frequency-duration", "alpha": 2.0, "gamma": 0.3}, 3),
    ({"kind": "bernoulli", "p": 0.2, "max_duration": 12}, 12),
    ({"kind": "intervals", "intervals": [[10, 3], [40, 5]], "max_duration": 5}, 5),
    ({"kind": "replay", "delay_steps": 2, "when": {"kind": "bounded-random", "max_duration": 4}}, 4),
]


@pytest.mark.parametrize("rule, n_a", DECLARED, ids=lambda v: v["kind"] if isinstance(v, dict) else str(v))
def test_declared_n_a_does_not_depend_on_the_draw(rule, n_a):
    """N_a is a function of the declared attack parameters only: every seed gives the same."""
    plans = [AttackPlan([{"edges": ["*->*"], **rule}], FLEET, steps=400, seed=seed) for seed in (1, 2, 3)]
    drawn = [{e: p.attacked(e) for e in FLEET} for p in plans]
    if rule["kind"] != "intervals":
        assert not all(np.array_equal(drawn[0][e], drawn[1][e]) for e in FLEET)  # two different draws ...
    assert {p.declared_n_a() for p in plans} == {n_a} == {p.n_a for p in plans}  # ... one N_a
    assert all(p.longest_burst <= n_a for p in plans)


def test_a_draw_beyond_its_declared_bound_is_refused():
    rule = {"edges": ["3->1"], "kind": "bernoulli", "p": 0.6, "max_duration": 3}
    with pytest.raises(ScheduleError) as exc:
        AttackPlan([rule], FLEET, steps=400, seed=1)
    msg = str(exc.value)
    assert msg.startswith("attack rule 1: the bernoulli schedule drawn for veh/3->1 (seed 1) has a burst of ")
    assert "longer than its declared max_duration = 3" in msg and "\n" not in msg
    with pytest.raises(ScheduleError, match="bursts of at most max_duration = 4 steps"):
        AttackPlan([{"edges": ["3->1"], "kind": "intervals", "intervals": [[5, 3], [8, 2]], "max_duration": 4}],
                   FLEET, steps=40, seed=1)  # merged [5, 5]
    with pytest.raises(ScheduleError, match=r"attack rule 2 \(bernoulli\) declares no bound"):
        AttackPlan([{"edges": ["*->*"], "kind": "frequency-duration", "alpha": 2, "gamma": 0.3},
                    {"edges": ["1->2"], "kind": "bernoulli", "p": 0.1}], FLEET, 100, 1).declared_n_a()


def test_streams_independent_and_order_free():
    rules = [{"edges": ["*->*"], "kind": "bernoulli", "p": 0.5}]
    a = AttackPlan(rules, FLEET, steps=400, seed=9).table()
    b = AttackPlan(rules, list(reversed(FLEET)), steps=400, seed=9).table()
    assert all(np.array_equal(a[e], b[e]) for e in FLEET)
    nb = [e for e in FLEET if "->" in e]
    assert len({a[e].tobytes() for e in nb}) == len(nb)  # distinct streams per edge
    # the table of an edge does not depend on which other edges the rule selects
    c = AttackPlan([{"edges": ["3->1"], "kind": "bernoulli", "p": 0.5}], FLEET, 400, 9).table()
    assert np.array_equal(c["veh/3->1"], a["veh/3->1"])
    d = AttackPlan(rules, FLEET, steps=400, seed=10).table()
    assert not np.array_equal(a["veh/3->1"], d["veh/3->1"])
    # rule index is part of the stream: the same rule twice is not a copy of itself
    g1 = edge_stream(9, 0, "veh/3->1").random(8)
    g2 = edge_stream(9, 1, "veh/3->1").random(8)
    assert not np.array_equal(g1, g2)


RANDOM_KINDS = [
    {"kind": "bernoulli", "p": 0.3},
    {"kind": "bounded-random", "max_duration": 4, "rate": 0.2},
    {"kind": "frequency-duration", "alpha": 3, "gamma": 0.4},
]


@pytest.mark.parametrize("sched", RANDOM_KINDS + [{"kind": "delay", "delay_steps": 2,
                                                   "when": {"kind": "bernoulli", "p": 0.3}}],
                         ids=lambda d: d["kind"])
def test_agent_rule_jams_all_incident_edges_on_the_same_steps(sched):
    """Remark 4: an attack on agent i blocks all its receiving and broadcasting links at once,
    whatever the kind: one draw per agent, applied to every incident edge."""
    plan = AttackPlan([{"edges": ["agent:3"], **sched}], FLEET, steps=300, seed=7)
    incident = ["veh/3->1", "veh/2->3", "veh/4->3", "veh/3->4"]
    assert plan.rule_edges[0] == incident and plan.rule_units[0] == {"agent:3": incident}
    rows = [plan.attacked(e) for e in incident]
    assert rows[0].sum() > 20
    for row in rows[1:]:
        np.testing.assert_array_equal(row, rows[0])
    assert not plan.attacked("veh/1->2").any()  # not incident to agent 3
    assert plan.to_json()["rules"][0]["draws"] == {"agent:3": incident}


def test_agent_rules_of_two_agents_and_single_edges():
    """An edge between two attacked agents is jammed when either is; '*->*' still draws per edge."""
    plan = AttackPlan([{"edges": ["agent:1", "agent:2"], "kind": "bernoulli", "p": 0.2}], FLEET, 300, 5)
    a1 = plan.table()
    one = AttackPlan([{"edges": ["agent:1"], "kind": "bernoulli", "p": 0.2}], FLEET, 300, 5).table()
    two = AttackPlan([{"edges": ["agent:2"], "kind": "bernoulli", "p": 0.2}], FLEET, 300, 5).table()
    np.testing.assert_array_equal(a1["veh/1->2"], one["veh/1->2"] | two["veh/1->2"])
    np.testing.assert_array_equal(a1["veh/3->1"], one["veh/3->1"])
    np.testing.assert_array_equal(a1["veh/2->3"], two["veh/2->3"])
    # an edge selected through agent:3 and by itself takes the agent's draw only
    both = AttackPlan([{"edges": ["veh/3->1", "agent:3"], **RANDOM_KINDS[0]}], FLEET, 300, 5)
    assert list(both.rule_units[0]) == ["agent:3"]
    every = AttackPlan([{"edges": ["*->*"], **RANDOM_KINDS[0]}], FLEET, 300, 5).table()
    assert len({every[e].tobytes() for e in FLEET if "->" in e}) == 5


def test_step0_clean_in_plan():
    rules = [{"edges": ["*->*", "veh/*/ca"], "kind": "bernoulli", "p": 1.0}]
    plan = AttackPlan(rules, FLEET, steps=5, seed=0)
    for e in FLEET:
        assert not plan.jammed(e, 0)
    assert plan.jammed("veh/1->2", 1) and not plan.jammed("veh/1/sc", 1)


@pytest.mark.parametrize("rules, msg", [
    ([{"edges": ["auv/ca"], "kind": "intervals", "duraton": 3}],
     "attack rule 1: unknown key 'duraton' for kind 'intervals'"),
    ([{"edges": ["auv/ca"], "kind": "bernoulli", "p": 0.1},
      {"edges": ["auv/ca"], "kind": "bernoulli", "p": 2}], "attack rule 2: key 'p'"),
    ([{"kind": "bernoulli", "p": 0.1}], "attack rule 1: missing key 'edges'"),
    ([{"edges": ["veh/1->2"], "kind": "bernoulli", "p": 0.1}],
     "attack rule 1: edge selector 'veh/1->2' matches no edge"),
    ([{"edges": ["auv/xx"], "kind": "bernoulli", "p": 0.1}],
     "attack rule 1: malformed edge selector 'auv/xx'"),
    ([["auv/ca"]], "attack rule 1: must be a table"),
])
def test_plan_bad_config(rules, msg):
    with pytest.raises(ScheduleError) as exc:
        AttackPlan(rules, AUV, steps=10, seed=0)
    assert msg in str(exc.value) and "\n" not in str(exc.value)


@pytest.mark.parametrize("kw, msg", [
    (dict(steps=-1, seed=0), "steps"), (dict(steps=True, seed=0), "steps"),
    (dict(steps=5, seed=-3), "seed"), (dict(steps=5, seed=1.5), "seed"),
])
def test_plan_bad_args(kw, msg):
    with pytest.raises(ScheduleError, match=msg):
        AttackPlan([], AUV, **kw)


def test_to_json_ground_truth():
    rules = [{"edges": ["auv/ca"], "kind": "intervals", "intervals": [[5, 2]], "max_duration": 2},
             {"edges": ["auv/sc"], "kind": "frequency-duration", "alpha": 4, "gamma": 0.4}]
    plan = AttackPlan(rules, AUV, steps=100, seed=3)
    j = plan.to_json()
    j2 = json.loads(json.dumps(j))
    assert j2 == j
    assert j["seed"] == 3 and j["steps"] == 100 and j["n_a"] == 7
    assert j["edges"]["auv/ca"] == {"intervals": [[5, 2]], "attacked_steps": 2}
    assert j["edges"]["auv/sc"]["attacked_steps"] == plan.attacked_steps("auv/sc")
    assert j["rules"][0]["matched_edges"] == ["auv/ca"]
    assert j["rules"][1]["kind"] == "frequency-duration" and j["rules"][1]["rate"] == 0.3
    assert j["attacked_edge_steps"] == plan.attacked_edge_steps
    rules[0]["intervals"].append([50, 5])  # the plan keeps its own copy
    assert plan.to_json() == j


# -- determinism across processes -------------------------------------------

DET_RULES = [
    {"edges": ["*->*"], "kind": "frequency-duration", "alpha": 6, "gamma": 0.4},
    {"edges": ["agent:2", "veh/1/ca"], "kind": "bounded-random", "max_duration": 4, "rate": 0.1},
    {"edges": ["veh/*/sc"], "kind": "bernoulli", "p": 0.2, "start": 10, "stop": 300},
]


def test_determinism_across_processes():
    here = AttackPlan(DET_RULES, FLEET, steps=400, seed=12345).to_json()
    code = (
        "import json, sys\n"
        "from rrmpc.scenario.attacks import AttackPlan\n"
        "rules, edges = json.loads(sys.argv[1]), json.loads(sys.argv[2])\n"
        "print(json.dumps(AttackPlan(rules, edges, steps=400, seed=12345).to_json()))\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code, json.dumps(DET_RULES), json.dumps(FLEET)],
        cwd=ROOT, env={"PYTHONPATH": str(ROOT), "PYTHONHASHSEED": "random"},
        capture_output=True, text=True, timeout=60, check=True)
    assert json.loads(out.stdout) == here
    assert here["attacked_edge_steps"] > 0


# -- attacker core -----------------------------------------------------------

def test_attacker_core_records_and_summarises():
    plan = AttackPlan([{"edges": ["auv/ca"], "kind": "intervals", "intervals": [[2, 2]]}],
                      AUV, steps=6, seed=0)
    core = AttackerCore(plan)
    decisions = [core.forward(e, k) for k in range(6) for e in AUV]
    assert decisions.count(False) == 2
    assert core.forward("auv/ca", 99) is True  # beyond the run
    assert core.forward("veh/1/ca", 3) is True  # unknown edge
    rec = core.record()
    assert rec[:4] == [("auv/ca", 0, True), ("auv/sc", 0, True),
                       ("auv/ca", 1, True), ("auv/sc", 1, True)]
    assert ("auv/ca", 2, False) in rec and ("auv/ca", 3, False) in rec
    assert len(rec) == 14
    assert core.summary() == {"auv/ca": {"forwarded": 5, "dropped": 2},
                              "auv/sc": {"forwarded": 6, "dropped": 0},
                              "veh/1/ca": {"forwarded": 1, "dropped": 0}}
    rec.clear()
    assert len(core.record()) == 14
