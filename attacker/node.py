"""The attacker proxy's node: the only subscriber of every tx key.

For each packet it reads the edge from the key and the step k from the packet, asks the
core (the seeded plan) what to do, and executes the decision on the real bytes: publishes
the original bytes unchanged on the edge's rx key, drops them, publishes rewritten bytes
(fdi), the bytes recorded d steps earlier (replay), or holds them and publishes them d
steps later (delay). Older packets a decision releases go out first, then the step's own.
It reports each decision on the control plane, ``decision`` {edge, k, forwarded, action,
released}: the orchestrator's barrier and ground truth (attacks.json's ``applied``);
receivers never see these reports (see `rrmpc.attacker.core` for the barrier's rules).
The node is transport-free: it talks through a `RoleRuntime` over any bus.

The proxy stands for the network: it holds no data key (HMAC keys are symmetric, a
verifier could sign) -- except, for a deception rule with ``compromised_key``, the keys of
that rule's senders, which the run hands it to model a stolen sensor or controller key. It
reads the edge and step of an authenticated packet from its header without verifying it
(`rrmpc.wire.packets.peek`); it only checks the run's nonce, which is not secret. The
receivers verify the MAC the proxy leaves intact.
"""

from __future__ import annotations

from rrmpc.attacker.core import AttackerCore
from rrmpc.wire.auth import TAG_SIZE
from rrmpc.wire.errors import PacketError
from rrmpc.wire.packets import peek
from rrmpc.wire.runtime import Node, RoleRuntime


class AttackerNode(Node):
    """The attacker proxy over a bus.

    Parameters
    ----------
    rt : RoleRuntime
        The attacker's runtime.
    core : AttackerCore
        The per-packet decision of the seeded attack plan.
    """

    def __init__(self, rt: RoleRuntime, core: AttackerCore) -> None:
        super().__init__(rt)
        self.core = core
        core.tagged = rt.ring is not None  # an authenticated run: every packet ends with its MAC tag
        if rt.ring is not None and core.resign is None:
            core.resign = self._resign
        rt.subscribe(rt.keys.tx_all(), self.on_packet)

    def _resign(self, body: bytes, sender: str) -> bytes:
        """Sign a rewritten packet as its sender: only with a key the run gave away (compromised_key)."""
        assert self.rt.ring is not None
        if self.rt.ring.key_of(sender) is None or sender == self.rt.role:
            return body + bytes(TAG_SIZE)  # no key of the sender: the tag cannot verify
        return self.rt.ring.sign_as(body, sender)

    def on_packet(self, key: str, payload: bytes) -> None:
        rt = self.rt
        try:
            edge = rt.keys.edge_from_tx_key(key)
        except ValueError as exc:
            rt.drops.drop(key, str(exc), code="bad_key")
            return
        try:
            # Only the header matters here; the receiver verifies the MAC and validates everything.
            pkt = peek(payload, run_id=rt.keys.run_id, edge=edge, authenticated=rt.ring is not None,
                       nonce=rt.ring.nonce if rt.ring is not None else None)
        except PacketError as exc:
            rt.reject(edge, exc)
            return
        dec = self.core.decide(edge, pkt.k, bytes(payload), sender=pkt.sender)
        for _, data in dec.released:
            rt.publish(rt.keys.rx(edge), data)
        if dec.payload is not None:
            rt.publish(rt.keys.rx(edge), dec.payload)
        body = {"edge": edge, "k": pkt.k, "forwarded": dec.forwarded, "action": dec.action}
        if dec.released:
            body["released"] = dec.released_steps
        rt.packet_report("decision", **body)
