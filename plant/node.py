"""The plant's node: sensors out, actuator packets in, physics on the clock.

Per step k (DESIGN.md section 3), for every system:
  tick(k, "sense")    each sensor publishes its measurement x(k) on its edge's tx key
                      (AUV: auv/sc; fleet: veh/i/sc for every vehicle i)
  rx(<ca edge>)       a command sequence stamped k arrives (unless jammed): into that
                      edge's actuator buffer
  tick(k, "actuate")  the buffers pick the inputs ((2.24)/(2.25) for the AUV), saturation,
                      the physics step to x(k+1)
A packet stamped for a step already actuated is late: dropped and counted (a deadline miss).
The node is transport-free: it talks through a `RoleRuntime` over any bus.
"""

from __future__ import annotations

import dataclasses
from typing import Any, Protocol

import numpy as np

from rrmpc.plant.actuator_buffer import ActuatorBuffer
from rrmpc.wire.messages import payload_arrays, payload_shapes, to_wire
from rrmpc.wire.errors import PacketError
from rrmpc.wire.packets import decode, peek_step
from rrmpc.wire.runtime import Node, RoleRuntime


class PlantCore(Protocol):
    """What the plant node drives: a system's physics, sensors and actuator buffers."""

    #: Sampling period delta (s); a packet of step k is stamped k * delta.
    sample_period_s: float
    #: Actuator buffer of every controller->actuator edge.
    actuators: dict[str, ActuatorBuffer]
    #: The declaration of the actuator packets (`rrmpc.wire.messages`): one array, the sequence.
    command: type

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
        self.late = 0  # actuator packets that missed their deadline
        for edge in core.actuators:
            rt.subscribe(rt.keys.rx(edge), self.on_actuator_packet)

    def on_actuator_packet(self, key: str, payload: bytes) -> None:
        rt = self.rt
        edge = rt.keys.edge_from_rx_key(key)  # subscribed per edge: always valid
        try:
            if edge not in self.core.actuators:
                raise PacketError(f"no actuator listens on {edge}", "edge_mismatch")
            pkt = decode(payload, run_id=rt.keys.run_id, edge=edge, k_now=self.actuated + 1,
                         max_past_steps=0, max_future_steps=1, expected=self.expected)
            seq = np.asarray(pkt.arrays[self.command_array], dtype=float)
            self.core.actuators[edge].receive(pkt.k, seq.reshape(seq.shape[0], -1))
        except (PacketError, ValueError) as exc:
            reason = exc.reason if isinstance(exc, PacketError) else str(exc)
            if isinstance(exc, PacketError) and exc.code == "past_step":
                self.late += 1  # arrived after its actuation deadline
            rt.drops.drop(edge, reason)
            stamp = peek_step(payload)  # the barrier's verdict on (edge, k) when the stamp is readable
            rt.status("drop", edge=edge, reason=reason, **({} if stamp is None else {"k": stamp}))
            return
        rt.status("received", edge=edge, k=pkt.k)

    def on_tick(self, k: int, phase: str) -> None:
        rt = self.rt
        if phase == "sense":
            sent = {}
            for edge, measurement in self.core.measure().items():
                rt.send(edge, k, k * self.core.sample_period_s, payload_arrays(measurement))
                sent[edge] = True
            rt.status("phase_done", k=k, phase=phase, sent=sent)
        elif phase == "actuate":
            record = dataclasses.replace(self.core.actuate(k), late_packets=self.late)
            self.actuated = k
            rt.status("phase_done", k=k, phase=phase, sent={}, record=to_wire(record))
