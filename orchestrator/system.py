"""A system is a plug-in of the orchestrator: the AUV (chapter 2), the fleet (chapter 3), the next one.

The orchestrator, the in-process harness, the recording and the CLI know systems only
through the `System` protocol below; nothing outside `registry()` asks which system a
scenario is. A system says

* which role processes a run has and how a lockstep step is cut into phases (`Layout`);
* how to build each role's node from the scenario (`System.build_node`);
* how the per-step reports become a recording and metrics (`Sink`), and its figures;
* its scenario section (`rrmpc.scenario.SystemSchema`: keys, methods, typed config, edges).

Adding a system means writing one module that implements `System` and registering it:
built-ins are listed in `BUILTIN`; others are named in the environment variable
``RRMPC_SYSTEMS`` (``module:attribute`` entries separated by commas), which every role
process inherits from the orchestrator, so all of a run's processes see the same registry.
"""

from __future__ import annotations

import importlib
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

from rrmpc.scenario import SYSTEMS as SCENARIO_SYSTEMS
from rrmpc.scenario import Scenario, SystemSchema, register_system
from rrmpc.wire.errors import ConfigError
from rrmpc.wire.runtime import Node, RoleRuntime

#: Environment variable naming plug-in systems: ``module:attribute[,module:attribute...]``.
SYSTEMS_ENV = "RRMPC_SYSTEMS"

#: The built-in systems, as ``module:attribute``.
BUILTIN = ("rrmpc.orchestrator.auv.system:SYSTEM", "rrmpc.orchestrator.fleet.system:SYSTEM")


@dataclass(frozen=True)
class Layout:
    """The processes of a run and the phases of one lockstep step.

    Attributes
    ----------
    roles : tuple of str
        Every role process, in launch order.
    phases : tuple of (str, tuple of str)
        The phases of one step, in order, each with the roles that act in it.
    receivers : dict of str to tuple of str
        For every attackable edge, the roles that acknowledge its packets (each packet
        needs the attacker's decision, then their receipts).
    senders : dict of str to str
        For every attackable edge, the one role that sends it (publishes its tx key). The
        router's access control (`rrmpc.wire.security.access_control`) lets a role publish
        only on its own edges; a secure run refuses a layout with an edge missing here.
    flag_roles : tuple of str
        The roles whose step reports carry a dual-mode flag ``in_terminal`` (3.12); when
        any, every clock tick carries their conjunction ``all_in_terminal``
        (`rrmpc.orchestrator.dual_mode`).
    """

    roles: tuple[str, ...]
    phases: tuple[tuple[str, tuple[str, ...]], ...]
    receivers: dict[str, tuple[str, ...]]
    senders: dict[str, str] = field(default_factory=dict)
    flag_roles: tuple[str, ...] = ()


class Sink(Protocol):
    """The recording side of a run: per-step reports in, `trajectory.npz` and metrics out."""

    #: Sampling period of the recording (s).
    dt: float

    @property
    def completed(self) -> int:
        """Steps fully recorded so far."""

    def check(self, phase: str, body: dict[str, Any]) -> None:
        """Raise ``PacketError`` unless a "phase_done" body carries well-formed records."""

    def record(self, k: int, done: dict[tuple[str, str], dict[str, Any]], dropped: set[str]) -> dict[str, Any]:
        """Record step k from ``done[(role, phase)]`` bodies and the channels dropped at k;
        returns the step's summary for ``events.jsonl``."""

    def progress_fields(self) -> dict[str, int]:
        """Counters shown on the progress line."""

    def arrays(self) -> dict[str, Any]:
        """The recording so far, as the arrays of ``trajectory.npz``."""

    def solve_ms(self) -> Any:
        """Wall-clock solve times of the steps recorded so far (a diagnostic, not deterministic)."""

    def finish(self, out_dir: Path, wall_s: float) -> dict[str, Any]:
        """Write the recording into ``out_dir``; return the metrics of ``metrics.json``."""


class System(Protocol):
    """What a system provides to the orchestrator (see the module docstring)."""

    #: The value of ``[scenario].system``.
    name: str
    #: Its scenario section: keys, defaults, methods, typed config, attackable edges.
    schema: SystemSchema
    #: Metrics shown in the one-line summary of a run, and the one a comparison ranks by.
    summary_keys: tuple[str, ...]
    headline: str

    def layout(self, scn: Scenario) -> Layout:
        """The roles and lockstep phases of a run of ``scn``."""

    def build_node(self, role: str, rt: RoleRuntime, scn: Scenario) -> Node:
        """The node of ``role`` for ``scn``, wired to ``rt`` (any bus)."""

    def findings(self, scn: Scenario) -> dict[str, Any] | None:
        """What the orchestrator checks once per run before it starts (e.g. the theorems'
        conditions): a dict with a one-line ``summary``, written to the run's ``design.json``;
        None when the system has no such checks."""

    def sink(self, scn: Scenario) -> Sink:
        """A fresh recording of a run of ``scn``."""

    # Optional: ``role_environment(scn, directory) -> dict[str, str]``, what the orchestrator
    # computes once for all its local role processes (into ``directory``, private to the run)
    # and the environment variables that tell them where (the fleet's vehicle designs); and
    # ``warm_role_process(scn) -> None``, what the run's zygote (`rrmpc.orchestrator.zygote`)
    # builds once before it forks the role processes, which then find it built; and
    # ``role_process_built(scn) -> None``, what a role process does once its node is built
    # (drop what the zygote built for the other roles); and ``build_controllers(scn) -> None``,
    # every controller of a run of ``scn`` built as its role builds it, which is how
    # ``rrmpc solvers build`` learns the NLP libraries to compile (`rrmpc.orchestrator.solver_build`).

    def figures(self, scn: Scenario, runs: dict[str, Path], out_dir: Path) -> None:
        """The figures of one run, or of several methods overlaid, into ``out_dir``."""


_registry: dict[str, System] | None = None


def registry() -> dict[str, System]:
    """Every known system by name: the built-ins, then those named in ``RRMPC_SYSTEMS``.

    Returns
    -------
    dict of str to System
        Loaded once per process; loading a plug-in also registers its scenario section.

    Raises
    ------
    ConfigError
        If an entry of ``RRMPC_SYSTEMS`` cannot be imported.
    """
    global _registry
    if _registry is None:
        found: dict[str, System] = {}
        extra = [s.strip() for s in os.environ.get(SYSTEMS_ENV, "").split(",") if s.strip()]
        _registry = found
        try:
            for spec in (*BUILTIN, *extra):
                register(_load(spec))
        except ConfigError:
            _registry = None
            raise
    return _registry


def register(system: System) -> None:
    """Add ``system`` to this process's registry and its section to the scenario loader.

    Role processes learn of a system registered this way only through ``RRMPC_SYSTEMS``.

    Parameters
    ----------
    system : System
        The system to add (a second one of the same name is ignored).
    """
    systems = registry()
    if system.name in systems:
        return
    if system.name not in SCENARIO_SYSTEMS:
        register_system(system.schema)
    systems[system.name] = system


def system_of(scn: Scenario) -> System:
    """The system that runs scenario ``scn``.

    Parameters
    ----------
    scn : Scenario
        A loaded scenario (its ``[scenario].system`` names the system).

    Returns
    -------
    System
        The registered system of that name.
    """
    return get(scn.system)


def get(name: str) -> System:
    """The registered system called ``name``.

    Parameters
    ----------
    name : str
        A value of ``[scenario].system``.

    Returns
    -------
    System
        The system.

    Raises
    ------
    ConfigError
        If no system of that name is registered.
    """
    systems = registry()
    if name not in systems:
        raise ConfigError(f"unknown system {name!r} (known: {', '.join(sorted(systems))})")
    return systems[name]


def _load(spec: str) -> System:
    module_name, _, attr = spec.partition(":")
    try:
        obj: Any = getattr(importlib.import_module(module_name), attr or "SYSTEM")
    except (ImportError, AttributeError) as exc:
        raise ConfigError(f"{SYSTEMS_ENV}: cannot load system {spec!r}: {exc}") from None
    system: System = obj() if isinstance(obj, type) else obj
    return system
