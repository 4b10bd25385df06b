"""The scenario document: loading, strict validation, defaults (the thesis's), the resolved tree.

A scenario is a TOML file (docs/contracts.md section 5). Every key is checked once, here, at the
edge: an unknown key, a wrong type or an out-of-range value raises `ConfigError` with a
one-line message naming the key. Defaults are the thesis's values (section 2.4).

Every role process reads the same resolved scenario (served by the orchestrator over the
control plane), so this module is pure configuration code: no runtime state. The systems
(their sections, methods and typed configs) come from a mapping of `SystemSchema`s,
`rrmpc.scenario.registry.SYSTEMS` by default.
"""

from __future__ import annotations

import copy
import os
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from rrmpc.scenario.attacks import ATTACK_SPEC, AttackPlan, AttackRule, check_selectors
from rrmpc.scenario.auv import AuvConfig
from rrmpc.scenario.checks import REQUIRED, Spec, choice, table, validate_table
from rrmpc.scenario.common import (
    DETECTION_SPEC,
    REALTIME_SPEC,
    SECURITY_SPEC,
    SOLVER_SPEC,
    DetectionConfig,
    RealtimeConfig,
    RunConfig,
    SecurityConfig,
    SolverConfig,
    scenario_spec,
)
from rrmpc.scenario.fleet import FleetConfig
from rrmpc.scenario.methods import Composition
from rrmpc.scenario.network import NETWORK_SPEC, NetworkConfig, network_config
from rrmpc.scenario.registry import SYSTEMS
from rrmpc.scenario.systems import SystemSchema
from rrmpc.scenario.toml import dump_toml
from rrmpc.wire.errors import ConfigError, ScheduleError

__all__ = [
    "Scenario",
    "scenario_from_dict",
    "scenario_from_text",
    "scenario_from_path",
    "as_scenario",
]


@dataclass(frozen=True)
class Scenario:
    """A validated, fully resolved scenario.

    Attributes
    ----------
    data : dict
        The resolved TOML tree (every default filled in, the fleet graph explicit); what
        `to_toml` writes and what the orchestrator serves to the roles.
    run : RunConfig
        The typed ``[scenario]`` table.
    realtime : RealtimeConfig
        The typed ``[realtime]`` table.
    config : object
        The typed section of the scenario's system (`AuvConfig`, `FleetConfig`, ...).
    attacks : tuple of AttackRule
        The typed ``[[attack.rules]]``.
    schema : SystemSchema
        The system's schema (how `data` was validated).
    plan : AttackPlan or None
        The seeded attack plan, drawn (and checked) once at validation.
    """

    data: dict[str, Any]
    run: RunConfig
    realtime: RealtimeConfig
    config: Any
    attacks: tuple[AttackRule, ...]
    schema: SystemSchema = field(compare=False, repr=False)
    plan: AttackPlan | None = field(default=None, compare=False, repr=False)

    @property
    def name(self) -> str:
        return self.run.name

    @property
    def system(self) -> str:
        return self.run.system

    @property
    def steps(self) -> int:
        return self.run.steps

    @property
    def seed(self) -> int:
        return self.run.seed

    @property
    def clock(self) -> str:
        return self.run.clock

    @property
    def method(self) -> str:
        return self.run.method

    @property
    def composition(self) -> Composition:
        """The method as a composition: the preset of ``[scenario].method`` with the axis keys
        of the system's section over it (`rrmpc.scenario.methods`)."""
        return self.schema.compose(self.run.method, self.data[self.schema.section])

    @property
    def security(self) -> SecurityConfig:
        """The typed ``[security]`` table."""
        return SecurityConfig.from_section(self.data["security"])

    @property
    def detection(self) -> DetectionConfig:
        """The typed ``[detection]`` table (the controllers' residual detector; off by default)."""
        return DetectionConfig.from_section(self.data.get("detection", {"residual": False, "false_alarm_rate": 1e-3,
                                                                         "margin": 2.0}))

    @property
    def network(self) -> NetworkConfig | None:
        """The typed ``[network]`` section (the transport and the jammed links), None without one."""
        section = self.data.get("network")
        return None if section is None else NetworkConfig.from_section(section)

    @property
    def solver(self) -> SolverConfig:
        """The typed ``[solver]`` table: how every controller solves its NLPs (a key the
        scenario leaves out takes its system's default, `SystemSchema.solver_defaults`)."""
        return SolverConfig.from_section(self.data["solver"])  # validation fills every default in

    @property
    def attack_rules(self) -> list[dict[str, Any]]:
        """The resolved ``[[attack.rules]]`` tables (dicts)."""
        return self.data["attack"]["rules"]

    @property
    def auv(self) -> dict[str, Any]:
        """The resolved ``[auv]`` table (dict); see `auv_config` for the typed one."""
        return self.data["auv"]

    @property
    def auv_config(self) -> AuvConfig:
        """The typed ``[auv]`` section (a ConfigError for another system)."""
        return self._typed(AuvConfig)

    @property
    def fleet_config(self) -> FleetConfig:
        """The typed ``[fleet]`` section (a ConfigError for another system)."""
        return self._typed(FleetConfig)

    def _typed(self, cls: type) -> Any:
        if not isinstance(self.config, cls):
            raise ConfigError(f"scenario '{self.name}' is an {self.system} scenario, not {cls.__name__}")
        return self.config

    @property
    def edges(self) -> list[str]:
        """Every attackable edge of the system, in canonical order."""
        return self.schema.edges(self.config)

    def attack_plan(self) -> AttackPlan:
        """The seeded attack plan (a pure function of the scenario; drawn once, read-only)."""
        if self.plan is not None:
            return self.plan
        return AttackPlan([dict(r) for r in self.attack_rules], self.edges, self.steps, self.seed)

    def with_overrides(self, **overrides: Any) -> Scenario:
        """A copy with [scenario] keys replaced (CLI --method/--seed/--steps/--clock), re-validated."""
        data = copy.deepcopy(self.data)
        for key, value in overrides.items():
            if value is not None:
                data["scenario"][key] = value
        return scenario_from_dict(data, source=f"{self.name} with overrides", systems={self.system: self.schema})

    def to_toml(self) -> str:
        return dump_toml(self.data)


def _top_spec(schema: SystemSchema, systems: Mapping[str, SystemSchema]) -> Spec:
    return {
        "scenario": (table(scenario_spec(tuple(systems))), REQUIRED),
        schema.section: (schema.check(), {}),
        "attack": (table(ATTACK_SPEC), {}),
        "realtime": (table(REALTIME_SPEC), {}),
        "security": (table(SECURITY_SPEC), {}),
        "detection": (table(DETECTION_SPEC), {}),
        "solver": (table({key: (check, schema.solver_defaults.get(key, default))
                          for key, (check, default) in SOLVER_SPEC.items()}), {}),
        "network": (table(NETWORK_SPEC), None),  # optional: absent stays absent (no default tree)
    }


def scenario_from_dict(raw: dict[str, Any], source: str = "<dict>",
                       systems: Mapping[str, SystemSchema] | None = None) -> Scenario:
    """Validate a parsed TOML tree into a `Scenario`.

    Parameters
    ----------
    raw : dict
        The tree as parsed (not modified).
    source : str
        Where it came from, for messages.
    systems : mapping of str to SystemSchema, optional
        The known systems (default `rrmpc.scenario.registry.SYSTEMS`: auv, fleet).

    Raises
    ------
    ConfigError
        One line naming the first bad key.
    """
    systems = SYSTEMS if systems is None else systems
    if not isinstance(raw.get("scenario"), dict):
        raise ConfigError(f"{source}: [scenario] table is missing")
    system = choice(*systems)("scenario.system", raw["scenario"].get("system", None))
    schema = systems[system]
    for other in systems.values():
        if other.name != system and other.section in raw:
            raise ConfigError(f"[{other.section}] given but scenario.system is '{system}'")
    data = validate_table("", raw, _top_spec(schema, systems))
    if data["network"] is None:
        del data["network"]
    if data["solver"]["rti_iterations"] and data["solver"]["path"] not in ("sqp", "sqp-compiled"):
        raise ConfigError(f"solver.rti_iterations: the real-time mode needs path = \"sqp\" or \"sqp-compiled\", "
                          f"got path = \"{data['solver']['path']}\"")
    method = data["scenario"]["method"]
    if method not in schema.methods:
        raise ConfigError(f"scenario.method: expected one of {', '.join(schema.methods)} for system '{system}', "
                          f"got {method!r}")
    if schema.resolve is not None:
        schema.resolve(data[schema.section])
    config = schema.to_config(data[schema.section])
    edges = schema.edges(config)
    check_selectors(data["attack"]["rules"], edges)
    attacks = tuple(AttackRule.from_rule(r, n) for n, r in enumerate(data["attack"]["rules"], start=1))
    try:  # a draw beyond its rule's declared bound is refused here, at the edge
        plan = AttackPlan([dict(r) for r in data["attack"]["rules"]], edges, data["scenario"]["steps"],
                          data["scenario"]["seed"])
    except ScheduleError as exc:
        raise ConfigError(str(exc)) from None
    if schema.check_plan is not None:
        schema.check_plan(config, plan)
    if "network" in data:
        network_config(data["network"], clock=data["scenario"]["clock"], tls=data["security"]["tls"],
                       insecure=data["security"]["insecure"],
                       roles=None if schema.roles is None else schema.roles(config))
    return Scenario(data, RunConfig.from_section(data["scenario"]), RealtimeConfig.from_section(data["realtime"]),
                    config, attacks, schema, plan)


def scenario_from_text(text_: str, source: str, systems: Mapping[str, SystemSchema] | None = None) -> Scenario:
    """Parse TOML text and validate it (`scenario_from_dict`)."""
    try:
        raw = tomllib.loads(text_)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{source}: invalid TOML: {exc}") from None
    return scenario_from_dict(raw, source, systems)


def scenario_from_path(path: str | os.PathLike[str], systems: Mapping[str, SystemSchema] | None = None) -> Scenario:
    """Read a UTF-8 TOML file and validate it; file problems are ConfigErrors too."""
    shown = os.fspath(path)
    p = Path(path)
    if not p.is_file():
        raise ConfigError(f"scenario file not found: {shown}")
    try:
        text_ = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError(f"cannot read scenario file {shown}: {exc.strerror}") from None
    except UnicodeDecodeError as exc:
        raise ConfigError(f"scenario file {shown} is not UTF-8 text (byte {exc.start})") from None
    return scenario_from_text(text_, str(p), systems)


def as_scenario(scn: Scenario | dict[str, Any]) -> Scenario:
    """`scn` itself, or a resolved tree (``Scenario.data``) validated again into a Scenario."""
    return scn if isinstance(scn, Scenario) else scenario_from_dict(scn, source="resolved scenario")
