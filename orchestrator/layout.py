"""Which processes a scenario runs and how a lockstep step is cut into phases.

A `Layout` is derived from the scenario alone:

* `roles`: every role process (plant, one controller per AUV or vehicle, attacker);
* `phases`: the lockstep phases of one step, each with the roles that act in it;
* `receivers`: for every channel a packet can travel on, the roles that acknowledge it.
  Channels are the attackable edges (their packets need the attacker's decision) and the
  dual-mode flags `mode:<role>` (control plane, never attacked, broadcast to every other
  vehicle controller).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from rrmpc.wire.keys import (
    AUV_CA,
    AUV_SC,
    ROLE_ATTACKER,
    ROLE_CONTROLLER_AUV,
    ROLE_PLANT,
    neighbour_edge,
    vehicle_controller_role,
    vehicle_edge,
)

MODE_PREFIX = "mode:"


@dataclass(frozen=True)
class Layout:
    roles: tuple[str, ...]
    phases: tuple[tuple[str, tuple[str, ...]], ...]
    receivers: dict[str, tuple[str, ...]]

    @staticmethod
    def attackable(channel: str) -> bool:
        return not channel.startswith(MODE_PREFIX)


def role_module(role: str) -> tuple[str, list[str]]:
    """The Python module that runs a role, and its extra arguments."""
    if role == ROLE_PLANT:
        return "rrmpc.plant.node", []
    if role == ROLE_ATTACKER:
        return "rrmpc.attacker.node", []
    if role.startswith("controller/"):
        return "rrmpc.agents.node", ["--role", role]
    raise ValueError(f"unknown role {role!r}")


def layout_for(data: dict[str, Any]) -> Layout:
    if data["scenario"]["system"] == "auv":
        return Layout(
            roles=(ROLE_PLANT, ROLE_CONTROLLER_AUV, ROLE_ATTACKER),
            phases=(("sense", (ROLE_PLANT,)), ("control", (ROLE_CONTROLLER_AUV,)), ("actuate", (ROLE_PLANT,))),
            receivers={AUV_SC: (ROLE_CONTROLLER_AUV,), AUV_CA: (ROLE_PLANT,)},
        )
    vehicles = data["fleet"]["vehicles"]
    controllers = tuple(vehicle_controller_role(i) for i in range(1, len(vehicles) + 1))
    receivers: dict[str, tuple[str, ...]] = {}
    for i, veh in enumerate(vehicles, start=1):
        me = vehicle_controller_role(i)
        receivers[vehicle_edge(i, "sc")] = (me,)
        receivers[vehicle_edge(i, "ca")] = (ROLE_PLANT,)
        for j in veh["neighbors"]:
            receivers[neighbour_edge(j, i)] = (me,)
        receivers[MODE_PREFIX + me] = tuple(c for c in controllers if c != me)
    return Layout(
        roles=(ROLE_PLANT, *controllers, ROLE_ATTACKER),
        phases=(("sense", (ROLE_PLANT,)), ("mode", controllers), ("control", controllers), ("actuate", (ROLE_PLANT,))),
        receivers=receivers,
    )
