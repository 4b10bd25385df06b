"""Scenario generators for fleets of any size: `rrmpc generate fleet ...`, and their compose files.

Writes a complete scenario file (every key resolved, the graph listed explicitly) so the
generated file is what gets reviewed, versioned and run; keys that the written file cannot
use are left out (`generated_toml`). Vehicles cycle through Table 3.1
(with the torque limits of section 3.5.1); initial states and disturbance phases are drawn
from a seeded generator inside the state constraint.

`compose_file` writes the compose file of a fleet scenario, one container per role
(``rrmpc generate compose``): the orchestrator, the plant, the attacker and one
controller service ``veh<i>`` per vehicle, with the conventions of
``docker-compose.fleet.yml``.
"""

from __future__ import annotations

import math
import re
from pathlib import PurePosixPath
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


# --- a compose file for a fleet: `rrmpc generate compose ...` -------------------

#: The image every service runs; the orchestrator's service builds it (docker/Dockerfile).
COMPOSE_IMAGE = "rrmpc:latest"
#: Where the orchestrator's container finds the mounted scenario.
COMPOSE_SCENARIO_DIR = "/scenarios"
#: The Zenoh router's port in the orchestrator's container.
COMPOSE_PORT = 7447

_HEADER = """\
# {what}, written by `rrmpc generate compose` (regenerate rather than edit): the
# orchestrator, the plant (every vehicle), the attacker proxy and one controller
# container per vehicle ({first}..{last}), on a private bridge network, all from the
# image rrmpc:latest, which the orchestrator's service builds from the repository
# (BASE_IMAGE, default python:3.11-slim; the wheelhouse first: make wheelhouse).
# The same conventions as docker-compose.fleet.yml (docker/README.md): secure, a fresh
# run id, run nonce and results directory per start, roles that fail fast.
#
# Relative paths (the build context, ./runs, the mounted scenario) are taken from the
# repository's top level, as docker/compose-demo.sh does:
#
#   docker/compose-demo.sh {file}
#   docker-compose --project-directory . -f {file} up --exit-code-from orchestrator
#
# The scenario is mounted from {scenario} (only the orchestrator reads it; the roles
# fetch it from the orchestrator). Plain block style, no anchors.
"""


def compose_service_of(role: str) -> str:
    """The compose service (and host) name of a role: ``controller/veh/3`` -> ``veh3``, ``plant`` -> ``plant``.

    Parameters
    ----------
    role : str
        A role of a fleet run.

    Returns
    -------
    str
        The service name (also the container's host name).
    """
    if role.startswith("controller/veh/"):
        return "veh" + role.rsplit("/", 1)[1]
    return role.replace("/", "-")


def _role_service(role: str) -> list[str]:
    service = compose_service_of(role)
    return [
        f"  {service}:",
        f"    image: {COMPOSE_IMAGE}",
        "    pull_policy: never",
        "    init: true",
        f"    hostname: {service}",
        f"    command: python -m rrmpc.orchestrator.role --role {role} --mode client "
        f"--connect tls/orchestrator:{COMPOSE_PORT} --secrets-dir /secrets",
        "    volumes:",
        "      - secrets:/secrets:ro",
        "    networks:",
        "      - rrmpc",
        "    depends_on:",
        "      orchestrator:",
        "        condition: service_healthy",
        "    stop_grace_period: 5s",
        "",
    ]


def compose_file(scn: Scenario, scenario_path: str, file_name: str, method: str = "proposed") -> str:
    """A compose file running the fleet scenario ``scn`` with one container per role.

    Parameters
    ----------
    scn : Scenario
        A fleet scenario (`fleet_scenario`, or any fleet scenario file).
    scenario_path : str
        Where the scenario file is, relative to the repository's top level (mounted
        read-only into the orchestrator's container).
    file_name : str
        The compose file's own path (for the usage lines of its header).
    method : str
        The default method (``${METHOD:-...}``), a fleet preset.

    Returns
    -------
    str
        The compose file (YAML in plain block style).

    Raises
    ------
    ValueError
        If ``scn`` is no fleet scenario, or a path or name cannot be written as a plain
        YAML scalar.
    """
    from rrmpc.orchestrator.system import system_of

    if scn.system != "fleet":
        raise ValueError(f"scenario '{scn.name}' is no fleet scenario (system {scn.system}); compose files are for fleets")
    if not re.fullmatch(r"[A-Za-z0-9_./-]+", scenario_path) or not re.fullmatch(r"[A-Za-z0-9_-]+", method):
        raise ValueError(f"the scenario path {scenario_path!r} and method {method!r} must be plain "
                         "(letters, digits, _ . / -)")
    tag = "compose-" + re.sub(r"[^A-Za-z0-9_-]+", "-", scn.name).strip("-")[:30]
    roles = system_of(scn).layout(scn).roles
    vehicles = [compose_service_of(r) for r in roles if r.startswith("controller/")]
    mounted = f"{COMPOSE_SCENARIO_DIR}/{PurePosixPath(scenario_path).name}"
    source = scenario_path if scenario_path.startswith(("./", "../", "/")) else f"./{scenario_path}"
    lines = _HEADER.format(what=f"{scn.name}: {len(vehicles)} vehicles", first=vehicles[0], last=vehicles[-1],
                           file=file_name, scenario=scenario_path).splitlines()
    lines += [
        "",
        "services:",
        "  orchestrator:",
        f"    image: {COMPOSE_IMAGE}",
        "    build:",
        "      context: .",
        "      dockerfile: docker/Dockerfile",
        "      args:",
        "        BASE_IMAGE: ${BASE_IMAGE:-python:3.11-slim}",
        "        GIT_REVISION: ${GIT_REVISION:-unknown}",
        "    init: true",
        "    hostname: orchestrator",
        "    command: >-",
        f"      compose-orchestrator rrmpc run {mounted} --method ${{METHOD:-{method}}}",
        f"      --launch external --run-id {tag}-@RUN@",
        f"      --listen tcp/0.0.0.0:{COMPOSE_PORT} --tls-host orchestrator --secrets-dir /secrets",
        f"      --out /runs/${{OUT:-{tag}/@RUN@}} ${{RUN_ARGS:-}}",
        "    volumes:",
        "      - ./runs:/runs",
        "      - secrets:/secrets",
        f"      - {source}:{mounted}:ro",
        "    networks:",
        "      - rrmpc",
        "    healthcheck:",
        f"      test: [\"CMD\", \"python\", \"-c\", \"import socket; socket.create_connection(('127.0.0.1', "
        f"{COMPOSE_PORT}), 1).close()\"]",
        "      interval: 1s",
        "      timeout: 2s",
        "      retries: 120",
        "    stop_grace_period: 10s",
        "",
    ]
    for role in roles:
        lines += _role_service(role)
    lines += [
        "volumes:",
        "  # This run's credentials and run nonce; emptied and rewritten at every start.",
        "  secrets:",
        "",
        "networks:",
        "  # Private: the containers reach each other by service name and nothing else.",
        "  rrmpc:",
        "    driver: bridge",
        "    internal: true",
    ]
    return "\n".join(lines) + "\n"
