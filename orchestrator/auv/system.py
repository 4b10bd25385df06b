"""The AUV as a `System`: plant, remote controller and attacker proxy; phases sense, control, actuate."""

from __future__ import annotations

from pathlib import Path

from rrmpc.agents.build import auv_controller_from_scenario
from rrmpc.agents.detector import auv_detector_from_scenario
from rrmpc.agents.node import AuvControllerNode
from rrmpc.attacker.core import AttackerCore
from rrmpc.attacker.node import AttackerNode
from rrmpc.orchestrator.auv.recording import AuvSink
from rrmpc.orchestrator.system import Layout
from rrmpc.plant.build import AuvPlantCore, auv_plant_from_scenario
from rrmpc.plant.node import PlantNode
from rrmpc.scenario import Scenario, attack_plan_from_scenario
from rrmpc.scenario.auv import AUV_SYSTEM
from rrmpc.wire.keys import AUV_CA, AUV_SC, ROLE_ATTACKER, ROLE_CONTROLLER_AUV, ROLE_PLANT
from rrmpc.wire.runtime import Node, RoleRuntime


class AuvSystem:
    """Chapter 2: the AUV tracks a reference through the remote controller (Algorithm 1)."""

    name = "auv"
    summary_keys = ("pos_rmse_m", "pos_max_err_m", "attacked_steps", "torque_violations", "buffer_exhausted_steps",
                    "infeasible_solves", "solve_ms_p50", "solve_ms_p99", "wall_s")
    schema = AUV_SYSTEM
    headline = "pos_rmse_m"

    def layout(self, scn: Scenario) -> Layout:
        return Layout(
            roles=(ROLE_PLANT, ROLE_CONTROLLER_AUV, ROLE_ATTACKER),
            phases=(("sense", (ROLE_PLANT,)), ("control", (ROLE_CONTROLLER_AUV,)), ("actuate", (ROLE_PLANT,))),
            receivers={AUV_SC: (ROLE_CONTROLLER_AUV,), AUV_CA: (ROLE_PLANT,)},
            senders={AUV_SC: ROLE_PLANT, AUV_CA: ROLE_CONTROLLER_AUV},
        )

    def build_node(self, role: str, rt: RoleRuntime, scn: Scenario) -> Node:
        if role == ROLE_PLANT:
            return PlantNode(rt, AuvPlantCore(*auv_plant_from_scenario(scn)))
        if role == ROLE_ATTACKER:
            return AttackerNode(rt, AttackerCore(attack_plan_from_scenario(scn)))
        if role == ROLE_CONTROLLER_AUV:
            return AuvControllerNode(rt, auv_controller_from_scenario(scn), scn.auv_config.sample_period_s,
                                     realtime=scn.clock == "realtime", detector=auv_detector_from_scenario(scn),
                                     deadline_fraction=scn.realtime.deadline_fraction,
                                     send_margin_s=scn.realtime.send_margin_s)
        raise ValueError(f"unknown role {role!r} of an AUV run")

    def build_controllers(self, scn: Scenario) -> None:
        """Build the AUV controller of ``scn`` as its role does (`rrmpc.orchestrator.solver_build`)."""
        auv_controller_from_scenario(scn)

    def findings(self, scn: Scenario) -> None:
        """The AUV has no run-level checks of its own (its design is the thesis's, section 2.4)."""

    def sink(self, scn: Scenario) -> AuvSink:
        return AuvSink(scn)

    def figures(self, scn: Scenario, runs: dict[str, Path], out_dir: Path) -> None:
        from rrmpc.orchestrator.auv.figures import compare_figures  # the plotting stack only when asked

        compare_figures(scn, runs, out_dir)


SYSTEM = AuvSystem()
