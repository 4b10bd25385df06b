"""The attack model of a scenario: edge selectors, the seeded `AttackPlan`, `[[attack.rules]]`.

The plan is a pure function of the resolved scenario (rules, attackable edges, steps,
seed): the attacker proxy drops (DoS rules) or deceives (``fdi``/``replay``/``delay``
rules, see `rrmpc.scenario.schedules`) by it, the recording stores it as ground truth. The
controllers may know only the declared attack model: `AttackPlan.declared_n_a` sizes N_a
from the rules' declared bounds (Assumption 3's ``max_duration``, Remark 3's
ceil(alpha/(1-gamma)) of Assumption 7), never from the draw; a seeded draw that exceeds its
rule's declared bound is refused. Transport-free.

Edge selectors (the ``edges = [...]`` of an ``[[attack.rules]]`` table) are
matched against the canonical edge ids of the scenario (``wire.keys``):

==========================  ====================================================
selector                    matches
==========================  ====================================================
``auv/ca``, ``auv/sc``      that AUV edge
``j->i``                    neighbour link from agent j to agent i (``veh/j->i``)
``*->i`` / ``j->*``         every neighbour link into i / out of j
``*->*``                    every neighbour link
``agent:i``                 every neighbour link into or out of i (Remark 4: an
                            attack on the agent blocks receiving and
                            broadcasting); NOT its own ``ca``/``sc`` loop
``veh/i/ca``, ``veh/i/sc``  vehicle i's own controller->actuator / sensor->controller
``veh/*/ca``, ``veh/*/sc``  that link of every vehicle
any canonical id            itself, e.g. ``veh/2->1``
==========================  ====================================================

Agent ids are 1-based without leading zeros.  A malformed selector, or one that
matches no edge of the scenario, is a :class:`SelectorError` (a
:class:`~rrmpc.wire.errors.ScheduleError`) with a one-line message.

Randomness: a rule draws one schedule per *draw unit*. An ``agent:i`` selector is one unit,
``agent:i`` itself: the attack is on agent i (Remark 4), so ONE schedule is drawn and
applied to every one of i's incident neighbour links, which are then jammed on exactly the
same steps, whatever the kind. Every other selected edge e is its own unit, e. For rule r
(0-based) and unit u the schedule is drawn with
``np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(r, crc32(u))))``,
so every (rule, unit) pair has its own independent stream, the table does not
depend on the order of the edge list or on which other edges a rule selects,
and the same (rules, edges, steps, seed) give identical tables in every process. An edge
incident to two attacked agents of one rule is jammed when either is; an edge a rule
selects both through ``agent:i`` and by itself takes the agent's draw only.
Several DoS rules on one edge are OR-ed. A deception rule's steps come from its ``when``
schedule drawn the same way; DoS wins over deception at a step, and among deception
rules the later one wins. The per-packet randomness of ``fdi`` mode "random" comes from
`deception_stream` (seed, rule, edge, k): the proxy's rewriting is a pure function of
scenario, seed and the packet too.
"""

from __future__ import annotations

import copy
import re
import zlib
from collections import OrderedDict
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

import numpy as np

from rrmpc.scenario.checks import Spec
from rrmpc.scenario.schedules import (
    DECEPTION_KINDS,
    Deception,
    FrequencyDurationSchedule,
    Schedule,
    run_lengths,
    schedule_from_dict,
)
from rrmpc.wire.checks import is_integer
from rrmpc.wire.errors import ConfigError, ScheduleError, SelectorError
from rrmpc.wire.keys import AUV_CA, AUV_SC, parse_neighbour_edge, parse_vehicle_edge

__all__ = [
    "ATTACKS_FORMAT",
    "expand_selector",
    "draw_units",
    "edge_stream",
    "deception_stream",
    "AttackPlan",
    "attack_rules",
    "ATTACK_SPEC",
    "AttackRule",
    "check_selectors",
    "edges_of",
    "attack_plan_from_scenario",
]

ATTACKS_FORMAT = "rrmpc.attacks/1"

_ID = r"[1-9][0-9]{0,5}"
_ANY = rf"(\*|{_ID})"
_FLEET_RE = re.compile(rf"(?:veh/)?{_ANY}->(?:veh/)?{_ANY}")
_AGENT_RE = re.compile(rf"agent:({_ID})")
_LOOP_RE = re.compile(rf"veh/{_ANY}/(ca|sc)")


def _show(v: Any) -> str:
    text = repr(v).replace("\n", " ")
    return text if len(text) <= 60 else text[:57] + "..."


def expand_selector(selector: str, edges: Iterable[str]) -> list[str]:
    """The edges of ``edges`` that ``selector`` selects, in the order of ``edges``.

    Raises :class:`SelectorError` for a malformed selector or one that matches nothing.
    """
    edges = list(edges)
    if not isinstance(selector, str):
        raise SelectorError(f"edge selector must be a string, got {_show(selector)}")

    def want_ids(pat: str):
        return None if pat == "*" else int(pat)

    m_fleet = _FLEET_RE.fullmatch(selector)
    m_agent = _AGENT_RE.fullmatch(selector)
    m_loop = _LOOP_RE.fullmatch(selector)
    if selector in (AUV_CA, AUV_SC):
        hits = [e for e in edges if e == selector]
    elif m_fleet:
        src, dst = want_ids(m_fleet.group(1)), want_ids(m_fleet.group(2))
        hits = []
        for e in edges:
            ji = parse_neighbour_edge(e)
            if ji and (src is None or ji[0] == src) and (dst is None or ji[1] == dst):
                hits.append(e)
    elif m_agent:
        a = int(m_agent.group(1))
        hits = [e for e in edges if (ji := parse_neighbour_edge(e)) and a in ji]
    elif m_loop:
        who, link = want_ids(m_loop.group(1)), m_loop.group(2)
        hits = []
        for e in edges:
            il = parse_vehicle_edge(e)
            if il and il[1] == link and (who is None or il[0] == who):
                hits.append(e)
    elif selector in edges:  # any canonical edge id of the scenario, e.g. a plug-in system's
        hits = [selector]
    else:
        raise SelectorError(
            f"malformed edge selector {_show(selector)}: expected auv/ca, auv/sc, 'j->i', "
            "'*->i', 'j->*', '*->*', 'agent:i', veh/i/ca or veh/i/sc (1-based ids)")
    hits = list(OrderedDict.fromkeys(hits))
    if not hits:
        raise SelectorError(f"edge selector {_show(selector)} matches no edge of this scenario")
    return hits


def draw_units(selectors: Iterable[str], edges: Iterable[str], rule: int | None = None) -> dict[str, list[str]]:
    """The draw units of one rule: ``{unit: [edges it jams]}`` (see the module docstring).

    Parameters
    ----------
    selectors : iterable of str
        The rule's ``edges``.
    edges : iterable of str
        The scenario's canonical edge ids.
    rule : int or None
        The 1-based rule number, prefixed to errors.

    Returns
    -------
    dict of str to list of str
        ``"agent:i"`` -> i's incident neighbour links (Remark 4: one draw for all); every
        other selected edge -> itself. In selector order.

    Raises
    ------
    SelectorError
        For a malformed selector or one that matches nothing.
    """
    edges = list(edges)
    expanded: list[tuple[str, bool, list[str]]] = []
    for sel in selectors:
        try:
            hits = expand_selector(sel, edges)
        except SelectorError as exc:
            raise SelectorError(f"attack rule {rule}: {exc}" if rule is not None else str(exc)) from None
        expanded.append((sel, bool(_AGENT_RE.fullmatch(sel)), hits))
    covered = {e for _, agent, hits in expanded if agent for e in hits}
    units: dict[str, list[str]] = {}
    for sel, agent, hits in expanded:
        if agent:
            units.setdefault(sel, hits)
        else:
            for e in hits:
                if e not in covered:
                    units.setdefault(e, [e])
    return units


def edge_stream(seed: int, rule_index: int, edge: str) -> np.random.Generator:
    """The generator for (seed, 0-based rule index, draw unit): stable across processes and runs.

    The unit is an edge id, or ``agent:i`` for a rule's attack on agent i (Remark 4)."""
    ss = np.random.SeedSequence(entropy=int(seed),
                                spawn_key=(int(rule_index), zlib.crc32(edge.encode("utf-8"))))
    return np.random.default_rng(ss)


def deception_stream(seed: int, rule_index: int, edge: str, k: int) -> np.random.Generator:
    """The generator of one rewritten packet: (seed, 0-based rule index, edge, step k).

    Parameters
    ----------
    seed, rule_index : int
        The scenario seed and the rule (0-based).
    edge : str
        The canonical edge id.
    k : int
        The packet's step.

    Returns
    -------
    numpy.random.Generator
        Independent of every schedule stream (`edge_stream`) and of every other packet.
    """
    ss = np.random.SeedSequence(entropy=int(seed),
                                spawn_key=(int(rule_index), zlib.crc32(edge.encode("utf-8")), int(k), 1))
    return np.random.default_rng(ss)




class AttackPlan:
    """The seeded ground truth: which edge is jammed at which step.

    ``rules`` are ``[[attack.rules]]`` tables (dicts with ``edges`` and the
    schedule keys, see :mod:`rrmpc.scenario.schedules`), ``edges`` the canonical edge
    ids of the scenario, ``steps`` the run length, ``seed`` a non-negative int.
    Errors are :class:`ScheduleError` prefixed with the 1-based rule number.
    """

    def __init__(self, rules: list[dict], edges: list[str], steps: int, seed: int) -> None:
        if not is_integer(steps) or steps < 0:
            raise ScheduleError(f"attack plan: steps must be an integer >= 0, got {_show(steps)}")
        if not is_integer(seed) or seed < 0:
            raise ScheduleError(f"attack plan: seed must be an integer >= 0, got {_show(seed)}")
        if not isinstance(edges, (list, tuple)) or not all(isinstance(e, str) for e in edges):
            raise ScheduleError("attack plan: edges must be a list of edge id strings")
        if len(set(edges)) != len(edges):
            raise ScheduleError("attack plan: duplicate edge ids in the scenario's edge list")
        if rules is None:
            rules = []
        if not isinstance(rules, (list, tuple)):
            raise ScheduleError(f"attack rules must be a list of tables, got {type(rules).__name__}")
        self.steps = int(steps)
        self.seed = int(seed)
        self.edges: list[str] = list(edges)
        self.rules: list[dict] = [copy.deepcopy(r) for r in rules]
        self.schedules: list[Schedule | Deception] = []
        self.rule_edges: list[list[str]] = []
        self.rule_units: list[dict[str, list[str]]] = []  # per rule: draw unit -> the edges it jams
        self._table: dict[str, np.ndarray] = {e: np.zeros(self.steps, dtype=bool)
                                              for e in self.edges}
        # -1: no deception at that step; else the 0-based index of the deception rule applied.
        self._rule_at: dict[str, np.ndarray] = {e: np.full(self.steps, -1, dtype=np.int32)
                                                for e in self.edges}
        for r, rule in enumerate(self.rules):
            n = r + 1
            sched = schedule_from_dict(rule, rule=n)
            if "edges" not in rule:
                raise ScheduleError(f"attack rule {n}: missing key 'edges'")
            units = draw_units(rule["edges"], self.edges, n)
            selected = list(OrderedDict.fromkeys(e for unit_edges in units.values() for e in unit_edges))
            self.schedules.append(sched)
            self.rule_edges.append(selected)
            self.rule_units.append(units)
            for unit, unit_edges in units.items():
                drawn = sched.jammed(self.steps, edge_stream(self.seed, r, unit))
                bound = sched.declared_bound
                if bound is not None and not sched.bounded_by_construction:
                    longest = max(run_lengths(drawn), key=lambda run: run[1], default=(0, 0))
                    if longest[1] > bound:
                        raise ScheduleError(
                            f"attack rule {n}: the {sched.kind} schedule drawn for {unit} (seed {self.seed}) "
                            f"has a burst of {longest[1]} steps from step {longest[0]}, longer than its declared "
                            f"max_duration = {bound}; declare a larger bound or choose another seed")
                for e in unit_edges:
                    if isinstance(sched, Deception):
                        self._rule_at[e][drawn] = r
                    else:
                        self._table[e] |= drawn
        for e in self.edges:
            self._rule_at[e][self._table[e]] = -1  # DoS wins: a dropped packet cannot be rewritten
        for a in (*self._table.values(), *self._rule_at.values()):
            a.setflags(write=False)

    # -- queries -------------------------------------------------------------

    def jammed(self, edge: str, k: int) -> bool:
        """True iff packets stamped ``k`` on ``edge`` are dropped (False outside 0..steps-1 or unknown edge)."""
        a = self._table.get(edge)
        if a is None or not is_integer(k) or not 0 <= k < self.steps:
            return False
        return bool(a[k])

    def action(self, edge: str, k: int) -> tuple[int, Deception] | None:
        """The deception applied to packets stamped ``k`` on ``edge``: (0-based rule index, action).

        None when no deception rule applies (a DoS step, a clean step, an unknown edge or k).
        """
        a = self._rule_at.get(edge)
        if a is None or not is_integer(k) or not 0 <= k < self.steps or a[k] < 0:
            return None
        r = int(a[k])
        action = self.schedules[r]
        assert isinstance(action, Deception)  # _rule_at holds only the deception rules
        return r, action

    def kind_at(self, edge: str, k: int) -> str | None:
        """The attack kind at ``k`` on ``edge``: "dos", "fdi", "replay", "delay", or None (clean)."""
        if self.jammed(edge, k):
            return "dos"
        act = self.action(edge, k)
        return None if act is None else act[1].kind

    def kind_table(self, edge: str) -> dict[str, np.ndarray]:
        """``{kind: bool array of length steps}`` of ``edge`` for "dos" and every deception kind."""
        out = {"dos": self._table[edge].copy() if edge in self._table else np.zeros(self.steps, bool)}
        rule_at = self._rule_at.get(edge, np.full(self.steps, -1))
        for kind in DECEPTION_KINDS:
            rules = [r for r, s in enumerate(self.schedules) if isinstance(s, Deception) and s.kind == kind]
            out[kind] = np.isin(rule_at, rules) if rules else np.zeros(self.steps, dtype=bool)
        return out

    def attacked(self, edge: str) -> np.ndarray:
        """Bool array of length steps: the edge is jammed or deceived at k."""
        if edge not in self._table:
            return np.zeros(self.steps, dtype=bool)
        return self._table[edge] | (self._rule_at[edge] >= 0)

    @property
    def has_deception(self) -> bool:
        """True iff some rule is a deception rule."""
        return any(isinstance(s, Deception) for s in self.schedules)

    def table(self) -> dict[str, np.ndarray]:
        """``{edge: bool array of length steps}`` for every edge of the scenario (copies)."""
        return {e: a.copy() for e, a in self._table.items()}

    def attacked_steps(self, edge: str) -> int:
        """Number of jammed steps of ``edge`` (0 for an unknown edge)."""
        a = self._table.get(edge)
        return 0 if a is None else int(a.sum())

    @property
    def attacked_edge_steps(self) -> int:
        """Sum over edges of jammed steps."""
        return int(sum(int(a.sum()) for a in self._table.values()))

    def intervals(self, edge: str) -> list[tuple[int, int]]:
        """Run-length encoding of ``edge``'s jammed steps: ``[(start, duration), ...]``."""
        a = self._table.get(edge)
        return [] if a is None else run_lengths(a)

    @property
    def longest_burst(self) -> int:
        """Longest run of consecutive jammed steps actually drawn, over all edges (0 if none)."""
        jam = max((d for e in self.edges for _, d in self.intervals(e)), default=0)
        if not self.has_deception:
            return jam
        # Replayed, delayed and detected-false packets are losses at the receivers: count them.
        return max(jam, max((d for e in self.edges for _, d in run_lengths(self.attacked(e))), default=0))

    def declared_n_a(self, edges: Iterable[str] | None = None) -> int:
        """N_a sized from the declared attack model only, never from the draw.

        Parameters
        ----------
        edges : iterable of str or None
            The edges whose losses matter (default: every edge). Only the rules that select
            one of them count.

        Returns
        -------
        int
            The largest declared bound (``declared_bound`` of `rrmpc.scenario.schedules`:
            ``max_duration`` of Assumption 3, or Remark 3's ceil(alpha/(1-gamma)) of
            Assumption 7) of those rules; 0 when none selects them. The same for every seed.

        Raises
        ------
        ScheduleError
            If one of those rules declares no bound (one line naming the rule).
        """
        want = set(self.edges if edges is None else edges)
        bounds = [0]
        for n, (sched, sel) in enumerate(zip(self.schedules, self.rule_edges), start=1):
            if not want.intersection(sel):
                continue
            bound = sched.declared_bound
            if bound is None:
                raise ScheduleError(f"attack rule {n} ({sched.kind}) declares no bound on its bursts: give it "
                                    "max_duration (Assumption 3), or use frequency-duration (alpha, gamma of "
                                    "Assumption 7)")
            bounds.append(bound)
        return max(bounds)

    @property
    def n_a(self) -> int | None:
        """`declared_n_a` over every edge: None without rules or when a rule declares no bound.

        Caveat: several rules OR-ed on one edge can merge into a burst longer than any
        rule's bound; compare with :attr:`longest_burst` (the ground truth drawn).
        """
        if not self.schedules:
            return None
        try:
            return self.declared_n_a()
        except ScheduleError:
            return None

    @property
    def compromised_edges(self) -> list[str]:
        """The edges of deception rules with ``compromised_key``: their senders' keys are the attacker's."""
        out = {e for s, sel in zip(self.schedules, self.rule_edges)
               if isinstance(s, Deception) and getattr(s, "compromised_key", False) for e in sel}
        return sorted(out)

    def to_json(self) -> dict[str, Any]:
        """Ground truth for ``attacks.json`` (plain JSON types only)."""
        rules = []
        for sched, rule, sel, units in zip(self.schedules, self.rules, self.rule_edges, self.rule_units):
            d = {"edges": list(rule.get("edges", [])), **sched.to_dict(), "matched_edges": list(sel),
                 "draws": {u: list(es) for u, es in units.items() if u.startswith("agent:")}}
            if isinstance(sched, FrequencyDurationSchedule):
                d["n_a"] = sched.n_a
            if sched.declared_bound is not None:
                d["declared_bound"] = sched.declared_bound
            rules.append(d)
        out: dict[str, Any] = {
            "format": ATTACKS_FORMAT,
            "seed": self.seed,
            "steps": self.steps,
            "rules": rules,
            "edges": {
                e: {"intervals": [[s, d] for s, d in self.intervals(e)],
                    "attacked_steps": self.attacked_steps(e)}
                for e in self.edges
            },
            "attacked_edge_steps": self.attacked_edge_steps,
            "longest_burst": self.longest_burst,
            "n_a": self.n_a,
        }
        if self.has_deception:
            out["deception"] = {
                e: {kind: {"intervals": [[s, d] for s, d in run_lengths(a)], "steps": int(a.sum())}
                    for kind, a in self.kind_table(e).items() if kind != "dos" and a.any()}
                for e in self.edges
            }
        return out


# ----------------------------------------------------------------------------- [attack] section
def attack_rules(key: str, v: Any) -> list[dict[str, Any]]:
    """Checker of ``[[attack.rules]]``: each rule's ``edges`` and schedule keys (not yet the
    selectors, which need the scenario's edges: see `check_selectors`)."""
    if not isinstance(v, list) or not all(isinstance(r, dict) for r in v):
        raise ConfigError(f"{key}: expected an array of tables ([[attack.rules]])")
    rules = []
    for n, rule in enumerate(v, start=1):
        rule = dict(rule)
        edges = rule.pop("edges", None)
        if not isinstance(edges, list) or not edges or not all(isinstance(e, str) for e in edges):
            raise ConfigError(f"attack rule {n}: 'edges' must be a non-empty list of strings")
        try:
            schedule_from_dict(rule)
        except ScheduleError as exc:
            raise ConfigError(f"attack rule {n}: {exc}") from None
        rules.append({"edges": list(edges), **rule})
    return rules


#: The keys of the [attack] table.
ATTACK_SPEC: Spec = {"rules": (attack_rules, [])}


@dataclass(frozen=True)
class AttackRule:
    """One validated ``[[attack.rules]]`` table.

    Attributes
    ----------
    edges : tuple of str
        The rule's edge selectors, as written (see the module docstring).
    schedule : Schedule or Deception
        Which steps the selected edges are jammed at (drawn per edge, seeded).
    """

    edges: tuple[str, ...]
    schedule: Schedule | Deception  # DoS timing, or an fdi/replay/delay action with its timing

    @classmethod
    def from_rule(cls, rule: dict[str, Any], n: int | None = None) -> AttackRule:
        """From a validated rule table (`n`, 1-based, prefixes error messages)."""
        return cls(tuple(rule["edges"]), schedule_from_dict(rule, rule=n))

def check_selectors(rules: list[dict[str, Any]], edges: list[str]) -> None:
    """Every selector of every rule matches an edge of `edges`, else ConfigError naming the rule."""
    for n, rule in enumerate(rules, start=1):
        for sel in rule["edges"]:
            try:
                expand_selector(sel, edges)
            except ScheduleError as exc:
                raise ConfigError(f"attack rule {n}: {exc}") from None


def edges_of(data: Any) -> list[str]:
    """Every attackable edge of a resolved scenario tree (or a Scenario), in canonical order.

    AUV: auv/sc, auv/ca. Fleet: per vehicle i its veh/i/sc and veh/i/ca, and veh/j->i for
    every j in N_i (agent j's sequence to agent i). Other systems: their schema's `edges`.
    """
    if not isinstance(data, dict):
        return list(data.edges)
    from rrmpc.scenario.registry import SYSTEMS

    schema = SYSTEMS[data["scenario"]["system"]]
    return schema.edges(schema.to_config(data[schema.section]))


def attack_plan_from_scenario(data: Any) -> AttackPlan:
    """The seeded plan of a resolved scenario tree (or a Scenario)."""
    if not isinstance(data, dict):
        return data.attack_plan()
    rules = [dict(r) for r in data["attack"]["rules"]]
    return AttackPlan(rules, edges_of(data), data["scenario"]["steps"], data["scenario"]["seed"])
