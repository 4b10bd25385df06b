"""A third system as a plug-in: a double integrator with one MPC controller (not in the thesis).

It shows what adding a system takes: a scenario section (`SystemSchema`), a plant core for
the plant node, a controller node, a recording (`Sink`) and a `System` tying them together.
Register it for a run with ``RRMPC_SYSTEMS=toy_system:SYSTEM`` (this file on PYTHONPATH).
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Annotated, Any

import casadi as ca
import numpy as np

from rrmpc.attacker.core import AttackerCore
from rrmpc.attacker.node import AttackerNode
from rrmpc.orchestrator.system import Layout
from rrmpc.plant.actuator_buffer import ActuatorBuffer
from rrmpc.plant.node import PlantNode
from rrmpc.scenario import SystemSchema, attack_plan_from_scenario
from rrmpc.scenario.checks import integer, number, vector
from rrmpc.wire.errors import PacketError
from rrmpc.wire.messages import Array, from_wire, payload_arrays, payload_shapes, to_wire
from rrmpc.wire.packets import decode
from rrmpc.wire.runtime import Node, RoleRuntime

SC, CA, CONTROLLER = "di/sc", "di/ca", "controller/di"


@dataclasses.dataclass(frozen=True)
class ToyConfig:
    initial_state: tuple[float, float]
    sample_period_s: float
    horizon_steps: int

    @classmethod
    def from_section(cls, s: dict[str, Any]) -> ToyConfig:
        return cls(tuple(s["initial_state"]), s["sample_period_s"], s["horizon_steps"])  # type: ignore[arg-type]


SCHEMA = SystemSchema(name="toy", section="toy", methods=("mpc",), to_config=ToyConfig.from_section,
                      spec={"initial_state": (vector(2), [1.0, 0.0]), "sample_period_s": (number(0.01), 0.1),
                            "horizon_steps": (integer(1, 50), 10)}, edges=lambda cfg: [SC, CA])


def step(x: Any, u: Any, dt: float) -> Any:
    """The one model: p+ = p + dt v + dt^2/2 u, v+ = v + dt u (numpy or CasADi)."""
    return ca.vertcat(x[0] + dt * x[1] + 0.5 * dt**2 * u, x[1] + dt * u) if isinstance(x, ca.MX) else \
        np.array([x[0] + dt * x[1] + 0.5 * dt**2 * u, x[1] + dt * u])


@dataclasses.dataclass(frozen=True)
class State:
    x: Annotated[np.ndarray, Array(float, 2)]


@dataclasses.dataclass(frozen=True)
class Inputs:
    u: Annotated[np.ndarray, Array(float, None)]


@dataclasses.dataclass(frozen=True)
class Actuation:
    u_applied: float
    x_next: Annotated[np.ndarray, Array(float, 2)]
    late_packets: int


class ToyPlant:
    command = Inputs

    def __init__(self, cfg: ToyConfig) -> None:
        self.x, self.sample_period_s = np.array(cfg.initial_state, dtype=float), cfg.sample_period_s
        self.buffer = ActuatorBuffer(n_inputs=1, mode="sequence", exhausted_fallback="zero")
        self.actuators = {CA: self.buffer}

    def measure(self) -> dict[str, State]:
        return {SC: State(self.x.copy())}

    def actuate(self, k: int) -> Actuation:
        u = float(np.clip(self.buffer.command(k)[0][0], -1.0, 1.0))
        self.x = step(self.x, u, self.sample_period_s)
        return Actuation(u, self.x.copy(), 0)


class ToyController(Node):
    """min sum p^2 + v^2 + 0.1 u^2 over N steps, |u| <= 1, solved with IPOPT every step."""

    def __init__(self, rt: RoleRuntime, cfg: ToyConfig) -> None:
        super().__init__(rt)
        n, dt = cfg.horizon_steps, cfg.sample_period_s
        u, x0 = ca.MX.sym("u", n), ca.MX.sym("x0", 2)
        x, cost = x0, 0
        for i in range(n):
            x = step(x, u[i], dt)
            cost += x[0] ** 2 + x[1] ** 2 + 0.1 * u[i] ** 2
        self.solver = ca.nlpsol("toy", "ipopt", {"x": u, "p": x0, "f": cost},
                                {"print_time": False, "ipopt.print_level": 0, "ipopt.sb": "yes"})
        self.n, self.dt, self.x = n, dt, {}
        rt.subscribe(rt.keys.rx(SC), self.on_measurement)

    def on_measurement(self, key: str, payload: bytes) -> None:
        try:
            pkt = decode(payload, run_id=self.rt.keys.run_id, edge=SC, expected=payload_shapes(State),
                         ring=self.rt.ring)  # the run's packets are authenticated (MAC verified first)
        except PacketError as exc:
            self.rt.drops.drop(SC, exc)
            return
        self.x[pkt.k] = pkt.arrays["x"]
        self.rt.status("received", edge=SC, k=pkt.k)

    def on_tick(self, k: int, phase: str) -> None:
        if phase != "control":
            return
        x = self.x.pop(k, None)
        if x is not None:
            u = np.array(self.solver(x0=np.zeros(self.n), p=x, lbx=-1.0, ubx=1.0)["x"]).ravel()
            self.rt.send(CA, k, k * self.dt, payload_arrays(Inputs(u)))
        self.rt.status("phase_done", k=k, phase="control", sent={CA: x is not None})


class ToySink:
    def __init__(self, scn: Any) -> None:
        self.scn, self.dt = scn, scn.config.sample_period_s
        self.x, self.u, self.jammed = [list(scn.config.initial_state)], [], []

    @property
    def completed(self) -> int:
        return len(self.u)

    def check(self, phase: str, body: dict[str, Any]) -> None:
        if phase == "actuate":
            from_wire(Actuation, body.get("record"))

    def record(self, k: int, done: dict[tuple[str, str], dict[str, Any]], dropped: set[str]) -> dict[str, Any]:
        act = from_wire(Actuation, done[("plant", "actuate")]["record"])
        self.x.append(act.x_next.tolist())
        self.u.append(act.u_applied)
        self.jammed.append(CA in dropped or SC in dropped)
        return to_wire(act)

    def progress_fields(self) -> dict[str, int]:
        return {"attacked": sum(self.jammed)}

    def solve_ms(self) -> np.ndarray:
        return np.zeros(0)

    def arrays(self) -> dict[str, np.ndarray]:
        return {"x": np.array(self.x), "u": np.array(self.u), "jammed": np.array(self.jammed, dtype=bool)}

    def finish(self, out_dir: Path, wall_s: float) -> dict[str, Any]:
        np.savez(out_dir / "trajectory.npz", **self.arrays())
        x = np.array(self.x)
        return {"system": "toy", "method": self.scn.method, "steps": self.completed,
                "attacked_steps": int(sum(self.jammed)), "rms_position_m": float(np.sqrt(np.mean(x[:, 0] ** 2))),
                "final_position_m": float(x[-1, 0]), "wall_s": wall_s}


class ToySystem:
    name, schema, headline = "toy", SCHEMA, "rms_position_m"
    summary_keys = ("rms_position_m", "final_position_m", "attacked_steps", "wall_s")

    def layout(self, scn: Any) -> Layout:
        return Layout(roles=("plant", CONTROLLER, "attacker"),
                      phases=(("sense", ("plant",)), ("control", (CONTROLLER,)), ("actuate", ("plant",))),
                      receivers={SC: (CONTROLLER,), CA: ("plant",)}, senders={SC: "plant", CA: CONTROLLER})

    def build_node(self, role: str, rt: RoleRuntime, scn: Any) -> Node:
        if role == "plant":
            return PlantNode(rt, ToyPlant(scn.config))
        if role == "attacker":
            return AttackerNode(rt, AttackerCore(attack_plan_from_scenario(scn)))
        return ToyController(rt, scn.config)

    def findings(self, scn: Any) -> None:
        return None

    def sink(self, scn: Any) -> ToySink:
        return ToySink(scn)

    def figures(self, scn: Any, runs: dict[str, Path], out_dir: Path) -> None:
        summary = {m: json.loads((d / "metrics.json").read_text())["rms_position_m"] for m, d in runs.items()}
        (out_dir / "toy_summary.json").write_text(json.dumps(summary))


SYSTEM = ToySystem()
