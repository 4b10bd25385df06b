"""The plant's node: sensors out, actuator packets in, physics on the clock.

Per step k (docs/contracts.md section 3), for every system:
  tick(k, "sense")    each sensor publishes its measurement x(k) on its edge's tx key
                      (AUV: auv/sc; fleet: veh/i/sc for every vehicle i)
  rx(<ca edge>)       a command sequence stamped k arrives (unless jammed): into that
                      edge's actuator buffer
  tick(k, "actuate")  the buffers pick the inputs ((2.24)/(2.25) for the AUV), saturation,
                      the physics step to x(k+1)
A packet stamped for a step already actuated is late: dropped and counted (a deadline miss);
a duplicate or replay of a step already received is stale (counted apart); a forged one
(MAC) or one stamped in the future is dropped (`RoleRuntime.receive`).
The node is transport-free: it talks through a `RoleRuntime` over any bus.
"""

from __future__ import annotations

import dataclasses
from typing import Any, Protocol

from rrmpc.plant.actuator_buffer import ActuatorBuffer
from rrmpc.wire.errors import PacketError
from rrmpc.wire.messages import payload_arrays, payload_shapes, to_wire
from rrmpc.wire.runtime import LATE, STALE, Node, RoleRuntime


class PlantCore(Protocol):
    """What the plant node drives: a system's physics, sensors and actuator buffers."""

    #: Sampling period delta (s); a packet of step k is stamped k * delta.
    sample_period_s: float
    #: Actuator buffer of every controller->actuator edge.
    actuators: dict[str, ActuatorBuffer]
    @property
    def command(self) -> type:
        """The declaration of the actuator packets (`rrmpc.wire.messages`): one array, the sequence."""

    def measure(self) -> dict[str, Any]:
        """The measurement message of every sensor edge at the current step, in publication order."""

    def actuate(self, k: int) -> Any:
        """Step k at the actuators and the physics; the actuation record the plant reports
        (a `rrmpc.wire.messages` declaration with a ``late_packets`` field)."""


class PlantNode(Node):
    """The plant role over a bus.

    Parameters
    ----------
    rt : RoleRuntime
        The plant's runtime.
    core : PlantCore
        The system's physics, sensors and buffers.
    """

    def __init__(self, rt: RoleRuntime, core: PlantCore) -> None:
        super().__init__(rt)
        self.core = core
        self.expected = payload_shapes(core.command)
        (self.command_array,) = self.expected
        self.actuated = -1  # last step actuated
        rt.subscribe(rt.keys.actuation_clock(), self.on_clock)  # realtime's actuation ticks
        for edge in core.actuators:
            rt.subscribe(rt.keys.rx(edge), self.on_actuator_packet)

    @property
    def late(self) -> int:
        """Actuator packets that missed their deadline (a first packet of an actuated step)."""
        return self.rt.drops.count(reason=LATE)

    @property
    def stale(self) -> int:
        """Actuator packets of a step already received (duplicates, replays of this run)."""
        return self.rt.drops.count(reason=STALE)

    def on_actuator_packet(self, key: str, payload: bytes) -> None:
        rt = self.rt
        edge = rt.keys.edge_from_rx_key(key)  # subscribed per edge: always valid
        if edge not in self.core.actuators:
            rt.reject(edge, PacketError(f"no actuator listens on {edge}", "edge_mismatch"))
            return
        # The next step to actuate is the only one a packet may be for (never a future one).
        pkt = rt.receive(edge, payload, k_now=self.actuated + 1, max_past_steps=0, max_future_steps=0,
                         expected=self.expected)
        if pkt is None:
            return
        seq = pkt.arrays[self.command_array]
        try:
            self.core.actuators[edge].receive(pkt.k, seq.reshape(seq.shape[0], -1))
        except ValueError as exc:
            rt.reject(edge, PacketError(str(exc), "bad_array"), k=pkt.k)
            return
        rt.packet_report("received", edge=edge, k=pkt.k)

    def on_tick(self, k: int, phase: str) -> None:
        rt = self.rt
        if phase == "sense":
            sent = {}
            for edge, measurement in self.core.measure().items():
                rt.send(edge, k, k * self.core.sample_period_s, payload_arrays(measurement))
                sent[edge] = True
            rt.status("phase_done", k=k, phase=phase, sent=sent)
        elif phase == "actuate":
            record = self.core.actuate(k)
            counters = {"late_packets": self.late, "stale_packets": self.stale}
            names = {f.name for f in dataclasses.fields(record)}
            record = dataclasses.replace(record, **{n: v for n, v in counters.items() if n in names})
            self.actuated = k
            rt.status("phase_done", k=k, phase=phase, sent={}, record=to_wire(record))
