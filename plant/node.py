"""Zenoh adapter of the plant role: `python -m plant.node --run-id RUN [--connect EP]`.

Per step k (DESIGN.md section 3):
  tick(k, "sense")    the sensor publishes x(k) on tx(auv/sc)
  rx(auv/ca)          a torque sequence stamped k arrives (unless jammed): into the buffer
  tick(k, "actuate")  the buffer picks F(k) (2.24)/(2.25), saturates, the physics step to x(k+1)
A packet stamped for a step already actuated is late: dropped and counted (a deadline miss).
"""

from __future__ import annotations

import argparse

import numpy as np

from orchestrator.scenario import scenario_from_text
from plant.actuator_buffer import SOURCE_FRESH
from plant.auv_plant import saturate
from plant.build import auv_plant_from_scenario
from wire.keys import AUV_CA, AUV_SC, ROLE_PLANT
from wire.packets import DataPacket, PacketError, decode, encode
from wire.runtime import RoleRuntime, pid, role_arg_parser, run_role
from wire.session import zenoh_config_from_args

TORQUE_SHAPE = {"F": (None, 3)}


def main(args: argparse.Namespace) -> None:
    rt = RoleRuntime(ROLE_PLANT, args.run_id, zenoh_config_from_args(args))
    try:
        info = rt.fetch_scenario()
        scn = scenario_from_text(info["scenario_toml"], "scenario from the orchestrator")
        plant, buffer = auv_plant_from_scenario(scn.data)
        dt = plant.config.sample_period_s
        rt.subscribe(rt.keys.rx(AUV_CA), "ca")
        rt.status("ready", pid=pid(), zid=str(rt.session.zid()))
        actuated = -1  # last step actuated
        late = 0  # deadline misses on auv/ca
        while True:
            item = rt.next()
            if item is None:
                continue
            if item.tag == "ca":
                try:
                    pkt = decode(item.payload, run_id=rt.keys.run_id, edge=AUV_CA, k_now=actuated + 1,
                                 max_past_steps=0, max_future_steps=1, expected=TORQUE_SHAPE)
                except PacketError as exc:
                    if exc.code == "past_step":
                        late += 1  # arrived after its actuation deadline
                    rt.drops.drop(AUV_CA, exc)
                    rt.status("drop", edge=AUV_CA, reason=exc.reason)
                    continue
                buffer.receive(pkt.k, np.asarray(pkt.arrays["F"]))
                rt.status("received", edge=AUV_CA, k=pkt.k)
                continue
            msg = rt.control(item)
            if msg is None:
                continue
            kind, body = msg
            if kind == "stop":
                return
            if kind != "tick":
                continue
            k, phase = int(body["k"]), body["phase"]
            if phase == "sense":
                x = plant.measure()
                rt.publish(rt.keys.tx(AUV_SC), encode(DataPacket(
                    run_id=rt.keys.run_id, sender=ROLE_PLANT, edge=AUV_SC, k=k, t_gen=k * dt,
                    arrays={"x": x}, meta={})))
                rt.status("phase_done", k=k, phase=phase, sent={AUV_SC: True})
            elif phase == "actuate":
                F_cmd, source = buffer.command(k)
                F_app, sat = saturate(F_cmd, plant.config.params)
                x_next = plant.step(F_app)
                actuated = k
                rt.status("phase_done", k=k, phase=phase, sent={}, record={
                    "F_commanded": F_cmd.tolist(), "F_applied": F_app.tolist(), "saturated": sat,
                    "source": source, "fresh": source == SOURCE_FRESH, "x_next": x_next.tolist(),
                    "exhausted_total": buffer.exhausted_steps, "late_packets": late,
                })
    finally:
        rt.close()


if __name__ == "__main__":
    run_role(main, role_arg_parser("plant.node", "The AUV plant: physics, actuator buffer, sensor."))
