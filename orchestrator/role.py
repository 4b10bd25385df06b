"""One role process: ``python -m rrmpc.orchestrator.role --role ROLE --run-id RUN [--connect EP]``.

The process joins the run's Zenoh router, asks the orchestrator for the resolved
scenario, builds the node of its role through the system registry (the same node
objects the in-process harness composes on a memory bus), reports ready and serves the
node's handlers until the clock says "stop". Roles: ``plant``, ``attacker``, and the
system's controllers (``controller/auv``, ``controller/veh/<i>``, ...).
SIGINT/SIGTERM end it cleanly; bad configuration exits 2 with one line.
``--keys FILE`` is the role's key ring of the run (written by the orchestrator into the run
directory's ``secrets/``); without it the role's packets are unauthenticated (insecure run).
"""

from __future__ import annotations

import argparse
import logging

from rrmpc.orchestrator.system import registry, system_of
from rrmpc.scenario import scenario_from_text
from rrmpc.wire.auth import KeyRing
from rrmpc.wire.runtime import RoleRuntime, role_arg_parser, run_role
from rrmpc.wire.session import zenoh_config_from_args


def main(args: argparse.Namespace) -> None:
    """Join the run as ``args.role`` and serve until the orchestrator stops the run."""
    ring = KeyRing.read(args.keys) if args.keys is not None else None
    if ring is None:
        logging.getLogger(f"rrmpc.{args.role}").warning("no --keys: this role's packets are not authenticated")
    with RoleRuntime.join(args.role, args.run_id, zenoh_config_from_args(args), ring=ring) as rt:
        info = rt.fetch_scenario()
        registry()  # every system's section is known to the loader
        scn = scenario_from_text(info["scenario_toml"], "scenario from the orchestrator")
        system = system_of(scn)
        roles = system.layout(scn).roles
        if args.role not in roles:
            raise ValueError(f"role {args.role} is not part of this '{scn.system}' run (roles: {', '.join(roles)})")
        system.startup_checks(args.role, scn, logging.getLogger(f"rrmpc.{args.role}"))
        system.build_node(args.role, rt, scn)
        rt.ready()
        rt.serve()


def _parser() -> argparse.ArgumentParser:
    parser = role_arg_parser("rrmpc.orchestrator.role", "One role of a run (plant, attacker or a controller).")
    parser.add_argument("--role", required=True, help="plant, attacker, controller/auv, controller/veh/<i>, ...")
    parser.add_argument("--keys", help="this role's key ring file of the run (secrets/<role>.keys.json)")
    return parser


if __name__ == "__main__":
    run_role(main, _parser())
