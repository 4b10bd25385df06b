"""A lockstep run in one process: the very same nodes and conductor, composed on a memory bus.

The in-process harness has no node logic of its own. It builds every role's node through
the system registry, exactly as each role process does, wires them and the orchestrator's
`Conductor` to one `MemoryBus`, and drives the lockstep clock; "waiting" for a phase is
draining the bus. Every message still goes through the wire codec, signed and verified
with an in-memory key ring per role (`rrmpc.wire.auth`) unless the scenario is insecure. So for one scenario
and seed, `run_in_process` gives a recording bit-identical to `rrmpc run` over Zenoh: the
determinism tests compare one implementation on two buses.
"""

from __future__ import annotations

import time
from collections.abc import Callable

from rrmpc.orchestrator.conductor import Conductor
from rrmpc.orchestrator.system import Sink, system_of
from rrmpc.scenario import Scenario
from rrmpc.wire.auth import compromised_senders, generate_keyrings, insecure_requested
from rrmpc.wire.bus import MemoryBus
from rrmpc.wire.errors import RunError
from rrmpc.wire.keys import ROLE_ORCHESTRATOR, Keys
from rrmpc.wire.runtime import RoleRuntime

#: The run id of in-process runs (no other run can share a memory bus).
IN_PROCESS_RUN_ID = "in-process"


def run_in_process(scn: Scenario, timings: dict[str, float] | None = None) -> Sink:
    """Run ``scn`` to the end in lockstep on a memory bus; returns its recording.

    Parameters
    ----------
    scn : Scenario
        The resolved scenario (its clock is taken as lockstep).
    timings : dict, optional
        Filled with ``build_s`` (building every node) and ``steps_s`` (the steps) of wall time.

    Returns
    -------
    Sink
        The system's recording of every step (``arrays()``, ``finish(out_dir, wall_s)``).
    """
    if scn.clock != "lockstep":
        raise ValueError("the in-process harness runs only the lockstep clock")
    system = system_of(scn)
    layout = system.layout(scn)
    bus = MemoryBus()
    sink = system.sink(scn)
    rings = None
    if not insecure_requested(scn):
        compromised = compromised_senders(scn.attack_plan().compromised_edges, layout.roles)
        rings = generate_keyrings(IN_PROCESS_RUN_ID, layout.roles, layout.receivers, compromised=compromised)
    conductor = Conductor(Keys(IN_PROCESS_RUN_ID), bus, layout, sink, scn.steps,
                          ring=rings[ROLE_ORCHESTRATOR] if rings else None)
    runtimes = [RoleRuntime(role, IN_PROCESS_RUN_ID, bus, ring=rings[role] if rings else None)
                for role in layout.roles]
    t0 = time.perf_counter()
    for rt in runtimes:
        rt.steps = scn.steps
        system.build_node(rt.role, rt, scn)
        rt.ready()
    t1 = time.perf_counter()

    def wait(done: Callable[[], bool], what: str, _timeout_s: float) -> None:
        bus.drain()
        if not done():
            raise RunError(f"in-process run stalled waiting for {what}")

    wait(conductor.all_ready, "every role to be ready", 0.0)
    conductor.run_lockstep(wait, 0.0)
    if timings is not None:
        timings.update(build_s=t1 - t0, steps_s=time.perf_counter() - t1)
    conductor.stop("done")
    bus.drain()
    return sink
