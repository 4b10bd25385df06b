"""Scenario generators for fleets of any size: `rrmpc generate fleet ...`.

Writes a complete scenario file (every key resolved, the graph listed explicitly) so the
generated file is what gets reviewed, versioned and run; keys that the written file cannot
use are left out (`generated_toml`). Vehicles cycle through Table 3.1
(with the torque limits of section 3.5.1); initial states and disturbance phases are drawn
from a seeded generator inside the state constraint.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from rrmpc.scenario import TOPOLOGIES, Scenario, dump_toml, generate_topology, scenario_from_dict, scenario_from_text
from rrmpc.scenario.fleet import MAX_VEHICLES

TABLE_3_1 = (  # mass_kg, drag_coeff, tire_radius_m, torque_limit_nm
    (1000.0, 0.99, 0.30, 1300.0),
    (1200.0, 1.10, 0.38, 2000.0),
    (1500.0, 1.30, 0.39, 2500.0),
    (1400.0, 1.20, 0.37, 2300.0),
)


def fleet_scenario(
    agents: int,
    topology: str = "ring",
    *,
    coupling_weight: float = 0.022,
    steps: int = 100,
    seed: int = 1,
    edge_probability: float = 0.3,
    attack: dict[str, Any] | None = None,
    initial_spread: tuple[float, float] = (1.2, 1.0),
    disturbance_amplitude: float = 0.0015,
    name: str | None = None,
) -> Scenario:
    """A validated fleet scenario of `agents` vehicles on a generated graph."""
    if topology not in TOPOLOGIES or topology == "explicit":
        raise ValueError(f"topology must be one of line, ring, random, got {topology!r}")
    if not 1 <= agents <= MAX_VEHICLES:
        raise ValueError(f"agents must be in 1..{MAX_VEHICLES} (the largest fleet a scenario may declare), "
                         f"got {agents}")
    rng = np.random.default_rng(seed)
    nbrs = generate_topology(topology, agents, edge_probability, seed)
    vehicles = []
    for i in range(agents):
        mass, drag, radius, limit = TABLE_3_1[i % len(TABLE_3_1)]
        s0 = float(np.round(rng.uniform(-initial_spread[0], initial_spread[0]), 3))
        v0 = float(np.round(rng.uniform(-initial_spread[1], initial_spread[1]), 3))
        vehicles.append({
            "mass_kg": mass, "drag_coeff": drag, "tire_radius_m": radius, "torque_limit_nm": limit,
            "initial_state": [s0, v0], "neighbors": nbrs[i],
            "disturbance": {"amplitude": disturbance_amplitude,
                            "omega": float(math.pi / rng.choice([5, 10, 15])),
                            "phase": float(np.round(rng.uniform(0, 2 * math.pi), 4))},
        })
    rules = [] if attack is None else [{"edges": ["*->*"], **attack}]
    raw = {
        "scenario": {"name": name or f"fleet-{topology}{agents}", "system": "fleet", "steps": steps, "seed": seed,
                     "description": f"{agents} vehicles on a {topology} graph (generated, seed {seed})"},
        "fleet": {"coupling_weight": coupling_weight, "vehicles": vehicles},
        "attack": {"rules": rules},
    }
    return scenario_from_dict(raw, source="generated scenario")


def generated_toml(scn: Scenario) -> str:
    """The resolved scenario as TOML, without the keys it cannot use: the graph is listed
    explicitly, so ``topology_seed`` and ``random_edge_probability`` (read only by
    ``topology = "random"``) go, and so does an ``[attack]`` table without rules."""
    data = {k: dict(v) if isinstance(v, dict) else v for k, v in scn.data.items()}
    if data["fleet"].get("topology") == "explicit":
        data["fleet"].pop("topology_seed", None)
        data["fleet"].pop("random_edge_probability", None)
    if not data.get("attack", {}).get("rules"):
        data.pop("attack", None)
    text = dump_toml(data)
    scenario_from_text(text, "generated scenario")  # what is written must load back to the same run
    return text
