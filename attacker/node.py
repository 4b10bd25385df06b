"""Zenoh adapter of the attacker proxy: `python -m rrmpc.attacker.node --run-id RUN [--connect EP]`.

The proxy is the only subscriber of every tx key. For each packet it reads the edge from
the key and the step k from the packet, asks the seeded plan whether the edge is jammed
at k, and either republishes the original bytes unchanged on the edge's rx key or drops
them. It reports each decision on the control plane (the orchestrator's barrier and
ground truth); receivers never see these reports.
"""

from __future__ import annotations

import argparse

from rrmpc.attacker.core import AttackerCore
from rrmpc.scenario import attack_plan_from_scenario, scenario_from_text
from rrmpc.wire.keys import ROLE_ATTACKER
from rrmpc.wire.errors import PacketError
from rrmpc.wire.packets import decode
from rrmpc.wire.runtime import RoleRuntime, pid, role_arg_parser, run_role
from rrmpc.wire.session import zenoh_config_from_args


def main(args: argparse.Namespace) -> None:
    rt = RoleRuntime(ROLE_ATTACKER, args.run_id, zenoh_config_from_args(args))
    try:
        info = rt.fetch_scenario()
        scn = scenario_from_text(info["scenario_toml"], "scenario from the orchestrator")
        core = AttackerCore(attack_plan_from_scenario(scn.data))
        rt.subscribe(rt.keys.tx_all(), "tx")
        rt.status("ready", pid=pid(), zid=str(rt.session.zid()))
        while True:
            item = rt.next()
            if item is None:
                continue
            if item.tag == "tx":
                try:
                    edge = rt.keys.edge_from_tx_key(item.key)
                except ValueError as exc:
                    rt.drops.drop(item.key, str(exc), code="bad_key")
                    continue
                try:
                    # Only the header matters here; full validation happens at the receiver too.
                    pkt = decode(item.payload, run_id=rt.keys.run_id, edge=edge, max_past_steps=None)
                except PacketError as exc:
                    rt.drops.drop(edge, exc)
                    rt.status("drop", edge=edge, reason=exc.reason)
                    continue
                forwarded = bool(core.forward(edge, pkt.k))
                if forwarded:
                    rt.publish(rt.keys.rx(edge), item.payload)
                rt.status("decision", edge=edge, k=pkt.k, forwarded=forwarded)
                continue
            msg = rt.control(item)
            if msg is not None and msg[0] == "stop":
                return
    finally:
        rt.close()


if __name__ == "__main__":
    run_role(main, role_arg_parser("rrmpc.attacker.node", "The attacker proxy: forwards or drops every packet."))
