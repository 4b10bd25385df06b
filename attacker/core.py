"""Pure core of the attacker proxy: the decision per packet over a seeded attack plan.

Transport-free. The node (attacker.node) subscribes to every edge's tx key, hands each
packet (edge, stamped step k, the bytes) to :meth:`AttackerCore.decide` and publishes on rx
what the returned `Decision` says. The plan (which edge is attacked how at which step) is
part of the scenario: :class:`rrmpc.scenario.attacks.AttackPlan`.

Actions (``Decision.action``):

``forward``  the original bytes go out.
``drop``     nothing goes out (DoS; or a replay with nothing recorded yet).
``fdi``      the packet's arrays are rewritten (`rrmpc.scenario.schedules.FdiAction`),
             the header and any MAC are kept: without the sender's key the MAC fails.
``replay``   the bytes recorded for step k - d on this edge go out instead; with
             ``restamp`` their header claims step k.
``hold``     nothing goes out now; the original bytes go out with the first packet of the
             edge stamped >= k + d (``Decision.released`` of that later decision).

Lockstep barrier (`rrmpc.orchestrator.conductor`): ``forwarded`` is True iff a packet
stamped k goes out for this step (forward, fdi, restamped replay); the phase then waits
for every receiver's verdict on (edge, k): "received", or a "drop" naming k when its
decoder (MAC, freshness) rejects it. Released or replayed packets stamped k' < k are listed
in ``released`` and published BEFORE the decision is reported; the phase also waits for the
receivers' verdicts on (edge, k'). So every packet the proxy publishes is decided on by its
receivers before the phase ends, and a run stays a pure function of scenario and seed.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from rrmpc.attacker import tamper
from rrmpc.scenario.attacks import AttackPlan, deception_stream
from rrmpc.scenario.schedules import DelayAction, FdiAction, ReplayAction
from rrmpc.wire.checks import is_integer

__all__ = ["AttackerCore", "Decision", "ACTIONS", "Resigner"]

log = logging.getLogger("rrmpc.attacker")

#: Every action a decision can take.
ACTIONS = ("forward", "drop", "fdi", "replay", "hold")

#: ``resign(payload, sender_role) -> payload``: the compromised-key hook (signs as the sender).
Resigner = Callable[[bytes, str], bytes]




@dataclass(frozen=True)
class Decision:
    """What the proxy does with one packet.

    Attributes
    ----------
    action : str
        One of `ACTIONS`.
    forwarded : bool
        A packet stamped with this step goes out now (the barrier waits for its verdicts).
    payload : bytes or None
        The bytes to publish for this step (None: nothing).
    released : tuple of (int, bytes)
        Older packets (stamp, bytes) to publish first: held packets now due, or the replayed one.
    rule : int or None
        The 0-based attack rule applied (None: forward).
    """

    action: str
    forwarded: bool
    payload: bytes | None
    released: tuple[tuple[int, bytes], ...] = ()
    rule: int | None = None

    @property
    def released_steps(self) -> list[int]:
        """The stamps of `released`, in publication order."""
        return [k for k, _ in self.released]


@dataclass
class _EdgeState:
    recorded: dict[int, bytes] = field(default_factory=dict)  # stamp -> original bytes
    held: list[tuple[int, int, bytes]] = field(default_factory=list)  # (release_at, stamp, bytes)


class AttackerCore:
    """The per-packet decision with a complete, ordered record of what was applied.

    Parameters
    ----------
    plan : AttackPlan
        The seeded plan.
    resign : Resigner or None
        Re-signs a rewritten packet as its sender for rules with ``compromised_key``
        (None: left unsigned, so a receiver checking MACs rejects it).
    tagged : bool
        Packets end with a MAC tag (an authenticated run); the node sets it.
    """

    def __init__(self, plan: AttackPlan, resign: Resigner | None = None, tagged: bool = False) -> None:
        self.plan = plan
        self.resign = resign
        self.tagged = tagged  # packets end with a MAC tag (an authenticated run)
        self._record: list[tuple[str, int, bool]] = []
        self._actions: list[tuple[str, int, str]] = []
        self._counts: dict[str, list[int]] = {}
        self._by_action: dict[str, dict[str, int]] = {}
        self._edges: dict[str, _EdgeState] = {}
        delays = [getattr(s, "delay_steps", 0) for s in plan.schedules]
        self._keep = max([0, *delays]) + 1  # recorded steps kept per edge
        self._warned = False

    # ------------------------------------------------------------------ decisions
    def forward(self, edge: str, k: int) -> bool:
        """DoS-only form: True = forward the packet stamped ``k`` on ``edge``; False = drop it. Recorded."""
        fwd = not self.plan.jammed(edge, k)
        self._note(edge, k, "forward" if fwd else "drop", fwd)
        return fwd

    def decide(self, edge: str, k: int, payload: bytes, sender: str = "") -> Decision:
        """The decision for the packet ``payload`` stamped ``k`` on ``edge`` (from ``sender``). Recorded.

        Parameters
        ----------
        edge : str
            The packet's edge.
        k : int
            Its stamped step.
        payload : bytes
            Its bytes as sent.
        sender : str
            The sending role (for the compromised-key hook).

        Returns
        -------
        Decision
            What to publish, in order: ``released`` then ``payload``.
        """
        st = self._edges.setdefault(edge, _EdgeState())
        due = [h for h in st.held if h[0] <= k]
        st.held = [h for h in st.held if h[0] > k]
        released = [(stamp, data) for _, stamp, data in sorted(due, key=lambda h: (h[1], h[0]))]
        if is_integer(k):
            st.recorded[int(k)] = payload
            for old in [s for s in st.recorded if s <= k - self._keep]:
                del st.recorded[old]
        dec = self._decide(edge, k, payload, sender, st)
        if released:
            dec = Decision(dec.action, dec.forwarded, dec.payload, (*released, *dec.released), dec.rule)
        self._note(edge, k, dec.action, dec.forwarded)
        return dec

    def _decide(self, edge: str, k: int, payload: bytes, sender: str, st: _EdgeState) -> Decision:
        if self.plan.jammed(edge, k):
            return Decision("drop", False, None)
        act = self.plan.action(edge, k)
        if act is None:
            return Decision("forward", True, payload)
        r, spec = act
        if isinstance(spec, FdiAction):
            rng = deception_stream(self.plan.seed, r, edge, k) if spec.mode == "random" else None

            def change(name: str, a: np.ndarray) -> np.ndarray | None:
                return None if spec.arrays is not None and name not in spec.arrays else spec.apply(a, rng)

            out = tamper.rewrite_arrays(payload, change, self.tagged)
            if spec.compromised_key:
                out = self._sign(out, sender)
            return Decision("fdi", True, out, rule=r)
        if isinstance(spec, ReplayAction):
            older = [s for s in st.recorded if s <= k - spec.delay_steps]
            if not older:
                return Decision("drop", False, None, rule=r)
            src = max(older)
            data = st.recorded[src]
            if spec.restamp:
                stamp = tamper.stamp_of(payload, self.tagged)
                t_gen = stamp[1] if stamp is not None else 0.0
                out = tamper.restamp(data, k, t_gen, self.tagged)
                if spec.compromised_key:
                    out = self._sign(out, sender)
                return Decision("replay", True, out, rule=r)
            return Decision("replay", False, None, ((src, data),), rule=r)
        if isinstance(spec, DelayAction):
            st.held.append((k + spec.delay_steps, k, payload))
            return Decision("hold", False, None, rule=r)
        raise AssertionError(f"unknown deception {spec!r}")  # pragma: no cover

    def _sign(self, payload: bytes, sender: str) -> bytes:
        if self.resign is None:
            if not self._warned:
                log.warning("compromised_key rule without a signing hook: rewritten packets go out unsigned")
                self._warned = True
            return payload
        return self.resign(tamper.split_tag(payload, self.tagged)[0], sender)

    def _note(self, edge: str, k: int, action: str, fwd: bool) -> None:
        kk = int(k) if is_integer(k) else k
        self._record.append((edge, kk, fwd))
        self._actions.append((edge, kk, action))
        c = self._counts.setdefault(edge, [0, 0])
        c[0 if fwd else 1] += 1
        a = self._by_action.setdefault(edge, {})
        a[action] = a.get(action, 0) + 1

    # ------------------------------------------------------------------ record
    def record(self) -> list[tuple[str, int, bool]]:
        """Every decision ``(edge, k, forwarded)`` in call order (a copy)."""
        return list(self._record)

    def actions(self) -> list[tuple[str, int, str]]:
        """Every decision ``(edge, k, action)`` in call order (a copy)."""
        return list(self._actions)

    def summary(self) -> dict[str, dict[str, int]]:
        """``{edge: {"forwarded": n, "dropped": n}}`` over the decisions made so far."""
        return {e: {"forwarded": c[0], "dropped": c[1]} for e, c in self._counts.items()}

    def action_summary(self) -> dict[str, dict[str, int]]:
        """``{edge: {action: n}}`` over the decisions made so far."""
        return {e: dict(a) for e, a in self._by_action.items()}
