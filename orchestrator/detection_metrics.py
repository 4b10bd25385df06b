"""metrics.json additions of deception runs: attacked steps per kind, the detector's score.

Shared by the AUV and the fleet recordings. Two detectors: the receivers' MAC and
freshness checks (`LinkLog`, `link_detection`), which catch every rewrite by a proxy without
the sender's key; and the controllers' residual test, for a compromised sender key. Ground truth is the scenario's `AttackPlan`
(a pure function of the scenario, the same table the proxy acts by); the detector's
verdicts come from the controllers' control reports (``detection`` {edge, alarm,
statistic}, `rrmpc.agents.node`).

Per sensor edge with a detector, over the steps at which it tested a measurement:
positives are the steps the plan deceives that edge at (fdi, replay, delay), ``detected``
= alarms on positives, ``false_alarms`` = alarms on the other steps;
precision = detected / alarms, recall = detected / positives,
false_alarm_rate = false_alarms / (tested steps that are not positives).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from rrmpc.scenario.schedules import DECEPTION_KINDS


class DetectionLog:
    """The verdicts of the controllers' detectors, per sensor edge and step."""

    def __init__(self, steps: int) -> None:
        self.steps = steps
        self.checked: dict[str, np.ndarray] = {}
        self.alarm: dict[str, np.ndarray] = {}
        self.statistic: dict[str, np.ndarray] = {}

    def add(self, k: int, body: dict[str, Any] | None) -> None:
        """One control report's ``detection`` field (None: no detector, or no measurement)."""
        det = (body or {}).get("detection")
        if not isinstance(det, dict) or not isinstance(det.get("edge"), str):
            return
        edge = det["edge"]
        if edge not in self.checked:
            self.checked[edge] = np.zeros(self.steps, dtype=bool)
            self.alarm[edge] = np.zeros(self.steps, dtype=bool)
            self.statistic[edge] = np.full(self.steps, np.nan)
        self.checked[edge][k] = True
        self.alarm[edge][k] = bool(det.get("alarm"))
        g = det.get("statistic")
        self.statistic[edge][k] = np.nan if g is None else float(g)


#: What a data edge's receivers made of the packet stamped k its sender sent (`LinkLog`).
LINK_OUTCOMES = ("accepted", "rejected", "lost")
ACCEPTED, REJECTED, LOST = range(len(LINK_OUTCOMES))  # their codes in `LinkLog.outcome`


class LinkLog:
    """The receivers' verdicts per data edge and step: what the MAC and freshness path saw.

    At every recorded step k and every attackable edge whose sender sent a packet stamped
    k, the outcome is ``accepted`` (every receiver acknowledged a valid packet stamped k),
    ``rejected`` (a receiver dropped a packet naming k: failed MAC, bad schema, a stamp it
    will not accept) or ``lost`` (nothing stamped k reached it: jammed, held, or replaced
    by an older packet, which its receiver drops as stale). Steps the sender sent nothing
    on are not entered.
    """

    def __init__(self, steps: int) -> None:
        self.steps = steps
        self.outcome: dict[str, np.ndarray] = {}  # edge -> int8: -1 nothing sent, else LINK_OUTCOMES index

    def add(self, k: int, outcomes: dict[str, str]) -> None:
        """Step k's ``{edge: outcome}``."""
        for edge, what in outcomes.items():
            if edge not in self.outcome:
                self.outcome[edge] = np.full(self.steps, -1, dtype=np.int8)
            self.outcome[edge][k] = LINK_OUTCOMES.index(what)


def link_detection(plan: Any, links: LinkLog, n: int) -> dict[str, Any]:
    """Per deceived edge and kind: how often the receivers refused the deceptive packet.

    A deceived step counts as detected when its receivers did not accept a packet stamped
    k (a rewritten or re-stamped packet fails its MAC: ``rejected``; a replayed or delayed
    one is older than k: the step is ``lost`` and the old packet dropped as stale) -- it is
    then exactly a DoS loss. A false alarm is a step with no attack of any kind whose
    genuine packet was not accepted.

    Parameters
    ----------
    plan : AttackPlan
        The run's plan (ground truth).
    links : LinkLog
        The receivers' verdicts.
    n : int
        Steps recorded.

    Returns
    -------
    dict
        ``{edge: {kind: {attacked_steps, detected, rejected, lost, recall}, clean_steps,
        false_alarms, false_alarm_rate}}`` for every edge a deception rule targets.
    """
    out: dict[str, Any] = {}
    for edge in plan.edges:
        kinds = plan.kind_table(edge)
        if not any(kinds[kind][:n].any() for kind in DECEPTION_KINDS) or edge not in links.outcome:
            continue
        got = links.outcome[edge][:n]
        sent = got >= 0
        entry: dict[str, Any] = {}
        for kind in DECEPTION_KINDS:
            on = kinds[kind][:n] & sent
            if not on.any():
                continue
            rejected = int((on & (got == REJECTED)).sum())
            lost = int((on & (got == LOST)).sum())
            entry[kind] = {"attacked_steps": int(on.sum()), "detected": rejected + lost, "rejected": rejected,
                           "lost": lost, "recall": _ratio(rejected + lost, int(on.sum()))}
        clean, false_alarms = _clean_steps(plan, edge, got)
        entry.update({"clean_steps": clean, "false_alarms": false_alarms,
                      "false_alarm_rate": _ratio(false_alarms, clean)})
        out[edge] = entry
    return out


def link_false_alarms(plan: Any, links: LinkLog, n: int) -> int:
    """Steps with no attack of any kind on an edge whose genuine packet its receivers did not accept.

    Zero in every clean lockstep run; in realtime, a deadline miss counts too.

    Parameters
    ----------
    plan : AttackPlan
        The run's plan (ground truth).
    links : LinkLog
        The receivers' verdicts.
    n : int
        Steps recorded.

    Returns
    -------
    int
        The count over every edge.
    """
    return sum(_clean_steps(plan, edge, got[:n])[1] for edge, got in links.outcome.items())


def _clean_steps(plan: Any, edge: str, got: np.ndarray) -> tuple[int, int]:
    """(steps sent with no attack on `edge`, those of them not accepted) over the outcomes `got`."""
    clean = (got >= 0) & ~plan.attacked(edge)[: got.size]
    return int(clean.sum()), int((clean & (got != ACCEPTED)).sum())


def _ratio(a: int, b: int) -> float | None:
    return float(a) / b if b else None


def deception_metrics(plan: Any, log: DetectionLog | None, n: int, links: LinkLog | None = None) -> dict[str, Any]:
    """The metrics of the first `n` steps: ``attacked_steps_by_kind``, ``link_detection``, ``detection``.

    Parameters
    ----------
    plan : AttackPlan
        The run's plan.
    log : DetectionLog or None
        The detectors' verdicts (None: detection off).
    n : int
        Steps recorded.
    links : LinkLog or None
        The receivers' verdicts on every edge (`link_detection`).

    Returns
    -------
    dict
        ``link_false_alarms`` (when `links` is given), and the rest only for a run with
        deception rules or a detector.
    """
    out: dict[str, Any] = {}
    if plan.has_deception:
        out["attacked_steps_by_kind"] = {
            e: {kind: int(a[:n].sum()) for kind, a in plan.kind_table(e).items()} for e in plan.edges}
        if links is not None:
            out["link_detection"] = link_detection(plan, links, n)
    if links is not None:
        out["link_false_alarms"] = link_false_alarms(plan, links, n)
    if log is not None and log.checked:
        det: dict[str, Any] = {}
        for edge in sorted(log.checked):
            kinds = plan.kind_table(edge) if edge in plan.edges else {}
            positive = np.zeros(n, dtype=bool)
            for kind in DECEPTION_KINDS:
                if kind in kinds:
                    positive |= kinds[kind][:n]
            checked, alarm = log.checked[edge][:n], log.alarm[edge][:n]
            pos = checked & positive
            neg = checked & ~positive
            tp, fp = int((alarm & pos).sum()), int((alarm & neg).sum())
            stat = log.statistic[edge][:n][neg]
            stat = stat[np.isfinite(stat)]
            det[edge] = {
                "tested_steps": int(checked.sum()),
                "attacked_tested_steps": int(pos.sum()),
                "alarms": int(alarm.sum()),
                "detected": tp,
                "false_alarms": fp,
                "precision": _ratio(tp, tp + fp),
                "recall": _ratio(tp, int(pos.sum())),
                "false_alarm_rate": _ratio(fp, int(neg.sum())),
                "clean_statistic_p99": float(np.percentile(stat, 99)) if stat.size else None,
                "clean_statistic_max": float(stat.max()) if stat.size else None,
            }
        out["detection"] = det
    return out
