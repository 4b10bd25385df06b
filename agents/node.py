"""Zenoh adapter of a controller role: `python -m agents.node --run-id RUN --role controller/auv`.

AUV controller per step k (section 2.3.3, Algorithm 1):
  rx(auv/sc)          the measurement x(k) arrives (unless jammed)
  tick(k, "control")  solve (2.18), transform to F^a(.|k), publish the whole sequence on
                      tx(auv/ca); without a measurement for k nothing is sent
In the realtime clock the controller solves as soon as the measurement arrives.
"""

from __future__ import annotations

import argparse
import numpy as np

from agents.build import auv_controller_from_scenario, control_record
from orchestrator.scenario import scenario_from_text
from wire.keys import AUV_CA, AUV_SC, ROLE_CONTROLLER_AUV
from wire.packets import DataPacket, PacketError, decode, encode
from wire.runtime import RoleRuntime, pid, role_arg_parser, run_role
from wire.session import zenoh_config_from_args

STATE_SHAPE = {"x": (6,)}


def main(args: argparse.Namespace) -> None:
    if args.role != ROLE_CONTROLLER_AUV:
        raise ValueError(f"unknown controller role {args.role!r} (this version has only {ROLE_CONTROLLER_AUV})")
    rt = RoleRuntime(args.role, args.run_id, zenoh_config_from_args(args))
    try:
        info = rt.fetch_scenario()
        scn = scenario_from_text(info["scenario_toml"], "scenario from the orchestrator")
        controller = auv_controller_from_scenario(scn.data)
        dt = scn.auv["sample_period_s"]
        realtime = scn.clock == "realtime"
        rt.subscribe(rt.keys.rx(AUV_SC), "sc")
        rt.status("ready", pid=pid(), zid=str(rt.session.zid()))
        measurements: dict[int, np.ndarray] = {}
        step_now = 0  # the latest step the clock announced

        def control(k: int) -> None:
            x = measurements.pop(k, None)
            out = controller.step(k, x)
            sent = out is not None
            if sent:
                rt.publish(rt.keys.tx(AUV_CA), encode(DataPacket(
                    run_id=rt.keys.run_id, sender=args.role, edge=AUV_CA, k=k, t_gen=k * dt,
                    arrays={"F": np.asarray(out.torque_sequence, dtype=float)},
                    meta={"status": out.status})))
            rt.status("phase_done", k=k, phase="control", sent={AUV_CA: sent},
                      control=control_record(out) if sent else None)

        while True:
            item = rt.next()
            if item is None:
                continue
            if item.tag == "sc":
                try:
                    pkt = decode(item.payload, run_id=rt.keys.run_id, edge=AUV_SC, k_now=step_now,
                                 max_past_steps=0, max_future_steps=1, expected=STATE_SHAPE)
                except PacketError as exc:
                    rt.drops.drop(AUV_SC, exc)
                    rt.status("drop", edge=AUV_SC, reason=exc.reason)
                    continue
                measurements[pkt.k] = np.array(pkt.arrays["x"], dtype=float)
                rt.status("received", edge=AUV_SC, k=pkt.k)
                if realtime:
                    control(pkt.k)
                continue
            msg = rt.control(item)
            if msg is None:
                continue
            kind, body = msg
            if kind == "stop":
                return
            if kind == "tick":
                step_now = max(step_now, int(body["k"]))
                # Measurements older than the current step are stale: a real-time deadline miss.
                for old in [s for s in measurements if s < step_now]:
                    del measurements[old]
                if body["phase"] == "control" and not realtime:
                    control(int(body["k"]))
    finally:
        rt.close()


def _parser() -> argparse.ArgumentParser:
    parser = role_arg_parser("agents.node", "A controller role (the remote AUV controller).")
    parser.add_argument("--role", default=ROLE_CONTROLLER_AUV, help="controller role name")
    return parser


if __name__ == "__main__":
    run_role(main, _parser())
