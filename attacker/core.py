"""Pure core of the attacker proxy: the forward/drop decision over a seeded attack plan.

Transport-free.  The Zenoh node (attacker.node) subscribes to every edge's tx key,
asks :meth:`AttackerCore.forward` for each packet (edge, stamped step k) and
republishes on rx only when it returns True.  The plan itself (which edge is jammed
at which step) is part of the scenario: :class:`rrmpc.scenario.attacks.AttackPlan`.
"""

from __future__ import annotations

import numpy as np

from rrmpc.scenario.attacks import AttackPlan

__all__ = ["AttackerCore"]


def _is_int(v: object) -> bool:
    return isinstance(v, (int, np.integer)) and not isinstance(v, (bool, np.bool_))


class AttackerCore:
    """The forward/drop decision with a complete, ordered record of what was applied."""

    def __init__(self, plan: AttackPlan) -> None:
        self.plan = plan
        self._record: list[tuple[str, int, bool]] = []
        self._counts: dict[str, list[int]] = {}

    def forward(self, edge: str, k: int) -> bool:
        """True = forward the packet stamped ``k`` on ``edge``; False = drop it. Recorded."""
        fwd = not self.plan.jammed(edge, k)
        self._record.append((edge, int(k) if _is_int(k) else k, fwd))
        c = self._counts.setdefault(edge, [0, 0])
        c[0 if fwd else 1] += 1
        return fwd

    def record(self) -> list[tuple[str, int, bool]]:
        """Every decision ``(edge, k, forwarded)`` in call order (a copy)."""
        return list(self._record)

    def summary(self) -> dict[str, dict[str, int]]:
        """``{edge: {"forwarded": n, "dropped": n}}`` over the decisions made so far."""
        return {e: {"forwarded": c[0], "dropped": c[1]} for e, c in self._counts.items()}
