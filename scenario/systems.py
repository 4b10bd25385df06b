"""The plug-in point of the scenario layer: one `SystemSchema` per controlled system.

A system (the AUV of chapter 2, the vehicle fleet of chapter 3, ...) contributes its
TOML section, its methods, the spec of its keys, how to turn the validated section into
a frozen typed config, and its attackable edges. The loader takes the schemas from a
mapping (`rrmpc.scenario.registry.SYSTEMS` by default), so adding a system means adding
a schema, not editing the loader.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

from rrmpc.scenario.checks import Check, Spec, table
from rrmpc.scenario.methods import Composition, MethodSpace

__all__ = ["SystemSchema"]


@dataclass(frozen=True)
class SystemSchema:
    """How one system's section of a scenario is validated and typed.

    Attributes
    ----------
    name : str
        The value of ``[scenario].system``.
    section : str
        The TOML table of the system's keys (e.g. ``"auv"`` for ``[auv]``).
    methods : tuple of str
        The values ``[scenario].method`` may take for this system.
    spec : Spec
        ``{key: (check, default)}`` of the section.
    to_config : callable
        ``to_config(section) -> config``: the validated (and resolved) section as a frozen
        typed config.
    edges : callable
        ``edges(config) -> list[str]``: the attackable edge ids, in canonical order.
    resolve : callable or None
        ``resolve(section)``: fill-ins that need the whole validated section (e.g. the
        fleet's generated graph), in place; raises ConfigError. None = nothing to do.
    space : MethodSpace or None
        The design space of the system's methods (`rrmpc.scenario.methods`): its axes are
        keys of `spec` and `methods` are its presets. None: the methods are bare names.
    check_plan : callable or None
        ``check_plan(config, plan)``: what the system requires of the seeded attack plan
        (e.g. the fleet's N_a sized from the declared attack model); raises ConfigError.
    roles : callable or None
        ``roles(config) -> list[str]``: the run's role processes (the orchestrator's layout
        has the same), so ``[[network.jam]]`` names only real roles. None: not checked here.
    solver_defaults : mapping of str to object
        Defaults of ``[solver]`` keys in this system's scenarios where they differ from the
        common ones (`rrmpc.scenario.common.SOLVER_SPEC`): the fastest path whose closed
        loop matches IPOPT's within the tolerances of docs/solvers.md on every built-in
        scenario of the system and that compiles nothing on first use.
    """

    name: str
    section: str
    methods: tuple[str, ...]
    spec: Spec
    to_config: Callable[[dict[str, Any]], Any]
    edges: Callable[[Any], list[str]]
    resolve: Callable[[dict[str, Any]], None] | None = None
    space: MethodSpace | None = None
    check_plan: Callable[[Any, Any], None] | None = None
    roles: Callable[[Any], list[str]] | None = None
    solver_defaults: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.space is not None and tuple(self.methods) != self.space.names:
            raise ValueError(f"system {self.name!r}: methods {self.methods} are not the presets {self.space.names}")

    def compose(self, method: str, section: dict[str, Any]) -> Composition:
        """The composition of a run of `method` with the axis keys of `section` over it.

        Parameters
        ----------
        method : str
            The value of ``[scenario].method``.
        section : dict
            The validated system section.

        Returns
        -------
        Composition
            Without a design space: the method alone, with no axes.
        """
        if self.space is None:
            return Composition(method, ())
        return self.space.compose(method, section)

    def check(self) -> Check:
        """The checker of the whole section (a table of `spec`; `resolve` runs later)."""
        return table(self.spec)
