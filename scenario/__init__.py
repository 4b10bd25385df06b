"""The scenario contract: TOML scenarios validated into frozen typed configs, and the attack model.

Layer 2 of the package: imports only `rrmpc.wire`. Loading (`scenario_from_text`,
`scenario_from_path`, `scenario_from_dict`) gives a `Scenario`: its resolved tree `data`
(the TOML round trip) and typed views (`run`, `realtime`, `auv_config` / `fleet_config`,
`attacks`). The attack model (`AttackPlan`, schedules, selectors) is a pure function of the
scenario. Systems are plug-ins (`SystemSchema`, `register_system`).
"""

from rrmpc.scenario.attacks import (
    ATTACKS_FORMAT,
    AttackPlan,
    AttackRule,
    attack_plan_from_scenario,
    edge_stream,
    edges_of,
    expand_selector,
)
from rrmpc.scenario.auv import (
    AUV_EDGES,
    AUV_METHODS,
    AUV_SPACE,
    FORMULATIONS,
    AuvConfig,
    AuvDisturbance,
    AuvMpcSettings,
    AxisDisturbance,
    CircleReferenceConfig,
    ReferenceConfig,
    SineReferenceConfig,
)
from rrmpc.scenario.common import (
    CLOCKS,
    SOLVER_PATHS,
    DetectionConfig,
    RealtimeConfig,
    RunConfig,
    SecurityConfig,
    SolverConfig,
)
from rrmpc.scenario.document import Scenario, as_scenario, scenario_from_dict, scenario_from_path, scenario_from_text
from rrmpc.scenario.fleet import FLEET_METHODS, FLEET_SPACE, FleetConfig, VehicleConfig, VehicleDisturbance
from rrmpc.scenario.methods import PRESET, Axis, Composition, MethodSpace
from rrmpc.scenario.network import JAM_MODES, TRANSPORTS, JamConfig, NetworkConfig, jam_windows
from rrmpc.scenario.registry import BUILTIN_SYSTEMS, SYSTEMS, register_system
from rrmpc.scenario.schedules import (
    KINDS,
    BernoulliSchedule,
    BoundedRandomSchedule,
    FrequencyDurationSchedule,
    IntervalsSchedule,
    Schedule,
    satisfies_assumption7,
    schedule_from_dict,
)
from rrmpc.scenario.systems import SystemSchema
from rrmpc.scenario.toml import dump_toml
from rrmpc.scenario.topology import TOPOLOGIES, generate_topology

__all__ = [
    # document and loaders
    "Scenario",
    "scenario_from_dict",
    "scenario_from_text",
    "scenario_from_path",
    "as_scenario",
    "dump_toml",
    # typed configs
    "RunConfig",
    "RealtimeConfig",
    "SecurityConfig",
    "DetectionConfig",
    "SolverConfig",
    "SOLVER_PATHS",
    "NetworkConfig",
    "JamConfig",
    "TRANSPORTS",
    "JAM_MODES",
    "jam_windows",
    "AuvConfig",
    "AuvMpcSettings",
    "AuvDisturbance",
    "AxisDisturbance",
    "SineReferenceConfig",
    "CircleReferenceConfig",
    "ReferenceConfig",
    "FleetConfig",
    "VehicleConfig",
    "VehicleDisturbance",
    "AttackRule",
    # systems
    "SystemSchema",
    "SYSTEMS",
    "BUILTIN_SYSTEMS",
    "register_system",
    "CLOCKS",
    "AUV_METHODS",
    "FLEET_METHODS",
    # methods as compositions
    "AUV_SPACE",
    "FLEET_SPACE",
    "PRESET",
    "Axis",
    "Composition",
    "MethodSpace",
    "FORMULATIONS",
    "TOPOLOGIES",
    "AUV_EDGES",
    "generate_topology",
    # attack model
    "AttackPlan",
    "ATTACKS_FORMAT",
    "attack_plan_from_scenario",
    "edges_of",
    "edge_stream",
    "expand_selector",
    "Schedule",
    "IntervalsSchedule",
    "BoundedRandomSchedule",
    "FrequencyDurationSchedule",
    "BernoulliSchedule",
    "KINDS",
    "schedule_from_dict",
    "satisfies_assumption7",
]
