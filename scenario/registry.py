"""The known systems of a scenario: the built-in AUV and fleet, and any registered plug-in."""

from __future__ import annotations

from rrmpc.scenario.auv import AUV_SYSTEM
from rrmpc.scenario.fleet import FLEET_SYSTEM
from rrmpc.scenario.systems import SystemSchema

__all__ = ["BUILTIN_SYSTEMS", "SYSTEMS", "RESERVED_SECTIONS", "register_system"]

#: The tables every scenario has; no system may use them as its section.
RESERVED_SECTIONS = ("scenario", "attack", "realtime", "security", "detection", "solver", "network")

#: The systems of the thesis (chapter 2: the AUV, chapter 3: the vehicle fleet).
BUILTIN_SYSTEMS: dict[str, SystemSchema] = {s.name: s for s in (AUV_SYSTEM, FLEET_SYSTEM)}

#: The systems the loader accepts by default (the built-ins plus `register_system`).
SYSTEMS: dict[str, SystemSchema] = dict(BUILTIN_SYSTEMS)


def register_system(schema: SystemSchema) -> None:
    """Make `schema` a system of every scenario loaded afterwards (by default).

    Raises
    ------
    ValueError
        If a system of that name, or one using that TOML section, is already known.
    """
    if schema.section in RESERVED_SECTIONS:
        raise ValueError(f"system {schema.name!r}: section [{schema.section}] is reserved")
    for known in SYSTEMS.values():
        if schema.name == known.name or schema.section == known.section:
            raise ValueError(f"system {schema.name!r} (section [{schema.section}]) clashes with {known.name!r}")
    SYSTEMS[schema.name] = schema
