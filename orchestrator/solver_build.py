"""Compile the controllers' NLP libraries of scenarios ahead of their runs: ``rrmpc solvers build``.

A compiled solver path (``ipopt-compiled``, ``sqp-compiled``) loads its NLP's functions from
a shared library in the cache (`rrmpc.agents.solvers`). With ``[solver].compile_missing =
false`` (the AUV scenarios' default) a controller whose library is not there yet solves on
CasADi's own functions instead, with the same iterations, so a run never stops a minute to
compile; this command is what fills the cache.

For every scenario and every method of its system, the run's controllers are built as the
roles build them (the system's ``build_controllers``) with ``compile_missing`` off, inside
`rrmpc.agents.solvers.collect_missing`, which notes each library not in the cache. The
distinct missing libraries are then compiled, ``jobs`` at a time, each in a forked process
that compiles the very NLP object noted here. Each library is keyed by its NLP, so one built for
``auv-nominal`` serves every scenario with the same controller.
"""

from __future__ import annotations

import copy
import logging
import multiprocessing
import os
import signal
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

from rrmpc.agents import solvers
from rrmpc.orchestrator.scenarios import builtin_names, load_scenario
from rrmpc.orchestrator.system import system_of
from rrmpc.scenario import Scenario, scenario_from_dict
from rrmpc.wire.errors import CliError


@dataclass(frozen=True)
class BuildReport:
    """What `build_solvers` did."""

    compiled: tuple[Path, ...]  # libraries compiled now
    uncompiled: tuple[str, ...]  # "scenario method" whose solver path is not a compiled one
    wall_s: float


def _deferred(scn: Scenario) -> Scenario:
    """``scn`` with ``[solver].compile_missing`` off: its controllers note missing libraries."""
    data = copy.deepcopy(scn.data)
    data.setdefault("solver", {})["compile_missing"] = False
    return scenario_from_dict(data, source=f"{scn.name} (solvers build)", systems={scn.system: scn.schema})


# A forked worker's libraries to compile (`_worker_init`).
_to_compile: dict[Path, solvers.MissingLibrary] = {}


def _worker_init(libraries: dict[Path, solvers.MissingLibrary]) -> None:
    """A forked worker: its libraries (handed over by the fork, not pickled); it ends on SIGTERM
    and leaves Ctrl-C to the parent (not the CLI's handlers)."""
    global _to_compile
    _to_compile = libraries
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _compile(path: Path) -> tuple[Path, float]:
    """In a forked worker: compile the noted library at ``path``."""
    t0 = time.monotonic()
    logging.getLogger(solvers.__name__).setLevel(logging.ERROR)  # the progress line is the parent's
    _to_compile[path].compile()
    return path, time.monotonic() - t0


def build_solvers(names: Sequence[str] = (), methods: Sequence[str] = (), jobs: int | None = None,
                  say: Callable[[str], None] = print) -> BuildReport:
    """Compile every NLP library the controllers of ``names`` x methods load and the cache lacks.

    Parameters
    ----------
    names : sequence of str
        Built-in scenario names or TOML paths; empty: every built-in scenario.
    methods : sequence of str
        Methods to build; empty: every method of each scenario's system. A method a
        scenario's system does not have is an error.
    jobs : int or None
        Libraries compiled at once (None: the machine's CPU count).
    say : callable
        Where the progress lines go.

    Returns
    -------
    BuildReport
        The libraries compiled, and the scenario methods that need none.

    Raises
    ------
    rrmpc.wire.errors.ConfigError
        An unknown scenario or a bad scenario file.
    rrmpc.wire.errors.CliError
        An unknown method, or the compiler failed.
    """
    t0 = time.monotonic()
    jobs = jobs or os.cpu_count() or 1
    needed: dict[Path, str] = {}  # library -> the first "scenario method" that needs it
    uncompiled: list[str] = []
    with solvers.collect_missing() as noted:
        for name in names or builtin_names():
            base = load_scenario(name)
            system = system_of(base)
            build = getattr(system, "build_controllers", None)
            unknown = [m for m in methods if m not in system.schema.methods]
            if unknown:
                raise CliError(f"{base.name}: unknown method {', '.join(unknown)} of the {system.name} system "
                               f"(its methods: {', '.join(system.schema.methods)})")
            for method in methods or system.schema.methods:
                scn = base.with_overrides(method=method)
                label = f"{base.name} {method}"
                if build is None or not scn.solver.path.endswith("-compiled"):
                    uncompiled.append(label)
                    continue
                build(_deferred(scn))
                for path in noted:
                    needed.setdefault(path, label)
    if not noted:
        say(f"rrmpc solvers build: nothing to compile: every library these controllers load is in {solvers.cache_dir()}"
            + (f"; {len(uncompiled)} scenario methods solve on an uncompiled path" if uncompiled else ""))
        return BuildReport((), tuple(uncompiled), time.monotonic() - t0)
    missing = sorted(noted)
    workers = max(1, min(jobs, len(missing)))
    say(f"rrmpc solvers build: compiling {len(missing)} NLP libraries, {workers} at a time, into "
        f"{solvers.cache_dir()} (about a minute each on a small machine)")
    done: list[Path] = []
    try:
        with multiprocessing.get_context("fork").Pool(workers, initializer=_worker_init, initargs=(noted,)) as pool:
            for path, seconds in pool.imap_unordered(_compile, missing):
                done.append(path)
                say(f"  [{len(done)}/{len(missing)}] {noted[path].name} of {needed[path]}: {seconds:.0f} s "
                    f"-> {path.name}")
    except RuntimeError as exc:  # no compiler, or it failed: its last line
        raise CliError(str(exc)) from None
    return BuildReport(tuple(done), tuple(uncompiled), time.monotonic() - t0)


__all__ = ["BuildReport", "build_solvers"]
