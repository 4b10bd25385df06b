"""Build the attacker's pure core from a resolved scenario tree."""

from __future__ import annotations

from typing import Any

from attacker.core import AttackPlan

AUV_EDGES = ("auv/sc", "auv/ca")


def edges_of(data: dict[str, Any]) -> list[str]:
    """Every attackable edge of the scenario's system."""
    if data["scenario"]["system"] == "auv":
        return list(AUV_EDGES)
    raise ValueError(f"unknown system {data['scenario']['system']!r}")


def attack_plan_from_scenario(data: dict[str, Any]) -> AttackPlan:
    rules = [dict(r) for r in data["attack"]["rules"]]
    return AttackPlan(rules, edges_of(data), data["scenario"]["steps"], data["scenario"]["seed"])
