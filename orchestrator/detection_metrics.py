"""metrics.json additions of deception runs: attacked steps per kind, the detector's score.

Shared by the AUV and the fleet recordings. Ground truth is the scenario's `AttackPlan`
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


def _ratio(a: int, b: int) -> float | None:
    return float(a) / b if b else None


def deception_metrics(plan: Any, log: DetectionLog | None, n: int) -> dict[str, Any]:
    """The metrics of the first `n` steps: ``attacked_steps_by_kind`` and ``detection``.

    Parameters
    ----------
    plan : AttackPlan
        The run's plan.
    log : DetectionLog or None
        The detectors' verdicts (None: detection off).
    n : int
        Steps recorded.

    Returns
    -------
    dict
        Empty for a run with neither deception rules nor a detector (metrics unchanged).
    """
    out: dict[str, Any] = {}
    if plan.has_deception:
        out["attacked_steps_by_kind"] = {
            e: {kind: int(a[:n].sum()) for kind, a in plan.kind_table(e).items()} for e in plan.edges}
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
