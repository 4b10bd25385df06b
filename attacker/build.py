"""Build the attacker's pure core from a resolved scenario tree."""

from __future__ import annotations

from typing import Any

from rrmpc.attacker.core import AttackPlan
from rrmpc.wire.keys import neighbour_edge, vehicle_edge

AUV_EDGES = ("auv/sc", "auv/ca")


def edges_of(data: dict[str, Any]) -> list[str]:
    """Every attackable edge of the scenario's system.

    AUV: auv/sc, auv/ca. Fleet: per vehicle i its veh/i/sc and veh/i/ca, and veh/j->i for
    every j in N_i (agent j's sequence to agent i).
    """
    if data["scenario"]["system"] == "auv":
        return list(AUV_EDGES)
    edges = []
    for i, veh in enumerate(data["fleet"]["vehicles"], start=1):
        edges += [vehicle_edge(i, "sc"), vehicle_edge(i, "ca")]
        edges += [neighbour_edge(j, i) for j in veh["neighbors"]]
    return edges


def attack_plan_from_scenario(data: dict[str, Any]) -> AttackPlan:
    rules = [dict(r) for r in data["attack"]["rules"]]
    return AttackPlan(rules, edges_of(data), data["scenario"]["steps"], data["scenario"]["seed"])
