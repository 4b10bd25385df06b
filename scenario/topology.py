"""Fleet communication graphs: generated (line, ring, random) or explicit neighbour sets N_i.

Agent ids are 1-based; N_i lists the agents whose sequences agent i receives (the edges
veh/j->i for j in N_i).
"""

from __future__ import annotations

from typing import Any

from rrmpc.wire.errors import ConfigError

__all__ = ["TOPOLOGIES", "generate_topology", "resolve_topology"]

#: The values of [fleet].topology.
TOPOLOGIES = ("explicit", "line", "ring", "random")


def generate_topology(kind: str, m: int, p: float = 0.3, seed: int = 0) -> list[list[int]]:
    """Neighbour sets N_i (agents i listens to), 1-based, of a generated directed graph.

    line:   N_1 = {}, N_i = {i-1}              (a chain led by agent 1)
    ring:   N_i = {i-1}, N_1 = {m}             (a directed cycle)
    random: each ordered pair j -> i with probability p (seeded); an agent left without
            a neighbour listens to its ring predecessor, so every agent cooperates.
    """
    if m == 1:
        return [[]]
    if kind == "line":
        return [[]] + [[i - 1] for i in range(2, m + 1)]
    if kind == "ring":
        return [[m]] + [[i - 1] for i in range(2, m + 1)]
    if kind == "random":
        import numpy as np

        rng = np.random.default_rng(seed)
        out = []
        for i in range(1, m + 1):
            nbrs = [j for j in range(1, m + 1) if j != i and rng.random() < p]
            out.append(nbrs or [m if i == 1 else i - 1])
        return out
    raise ConfigError(f"unknown topology {kind!r}")


def resolve_topology(fleet: dict[str, Any]) -> None:
    """Fill every vehicle's `neighbors` (N_i) of a validated [fleet] table and check them.

    A generated graph is written into the table and `topology` becomes "explicit", so the
    resolved file lists the graph that runs.
    """
    vehicles = fleet["vehicles"]
    m = len(vehicles)
    kind = fleet["topology"]
    if kind == "explicit":
        for i, veh in enumerate(vehicles, start=1):
            if veh["neighbors"] is None:
                raise ConfigError(f"fleet.vehicles[{i}].neighbors: required when fleet.topology = 'explicit'")
    else:
        given = [i for i, veh in enumerate(vehicles, start=1) if veh["neighbors"] is not None]
        if given:
            raise ConfigError(f"fleet.vehicles[{given[0]}].neighbors: not allowed with fleet.topology = '{kind}'")
        for i, nbrs in enumerate(generate_topology(kind, m, fleet["random_edge_probability"], fleet["topology_seed"]),
                                 start=1):
            vehicles[i - 1]["neighbors"] = nbrs
        fleet["topology"] = "explicit"  # the resolved file lists the generated graph
    for i, veh in enumerate(vehicles, start=1):
        for j in veh["neighbors"]:
            if not 1 <= j <= m or j == i:
                raise ConfigError(f"fleet.vehicles[{i}].neighbors: {j} is not another agent (1..{m})")
