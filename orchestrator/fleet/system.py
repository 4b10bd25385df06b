"""The vehicle fleet as a `System`: plant, one controller per vehicle, attacker; phases sense, mode, control, actuate."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from rrmpc.agents.build import (
    DESIGN_DIR_ENV,
    fleet_designs,
    prebuild_vehicle_controllers,
    vehicle_controller_from_scenario,
    vehicle_design_of,
    write_designs,
)
from rrmpc.agents.detector import vehicle_detector_from_scenario
from rrmpc.agents.node import VehicleControllerNode
from rrmpc.agents.theory import run_findings
from rrmpc.agents.vehicle_mpc import release_prebuilt
from rrmpc.attacker.core import AttackerCore
from rrmpc.attacker.node import AttackerNode
from rrmpc.orchestrator.fleet.recording import FleetSink
from rrmpc.orchestrator.system import Layout
from rrmpc.plant.build import FleetPlantCore, fleet_plant_from_scenario
from rrmpc.plant.node import PlantNode
from rrmpc.scenario import Scenario, VehicleConfig, attack_plan_from_scenario
from rrmpc.scenario.fleet import FLEET_SYSTEM
from rrmpc.wire.keys import (
    ROLE_ATTACKER,
    ROLE_PLANT,
    neighbour_edge,
    vehicle_controller_role,
    vehicle_edge,
)
from rrmpc.wire.runtime import Node, RoleRuntime


def _listeners(vehicles: Sequence[VehicleConfig], i: int) -> list[int]:
    """The agents that receive from agent i (those with i in their N_j)."""
    return [j for j, veh in enumerate(vehicles, start=1) if i in veh.neighbors]


class FleetSystem:
    """Chapter 3: distributed MPC of a vehicle fleet (Algorithm 2), one process per vehicle."""

    name = "fleet"
    summary_keys = ("ds_mean_m", "dv_mean_mps", "dual_mode_step", "final_in_omega_star", "attacked_edge_steps",
                    "state_violations", "input_violations", "infeasible_solves", "solve_ms_p50", "solve_ms_p99",
                    "wall_s")
    schema = FLEET_SYSTEM
    headline = "ds_mean_m"

    def layout(self, scn: Scenario) -> Layout:
        vehicles = scn.fleet_config.vehicles
        controllers = tuple(vehicle_controller_role(i) for i in range(1, len(vehicles) + 1))
        receivers: dict[str, tuple[str, ...]] = {}
        senders: dict[str, str] = {}
        for i, veh in enumerate(vehicles, start=1):
            me = vehicle_controller_role(i)
            receivers[vehicle_edge(i, "sc")] = (me,)
            senders[vehicle_edge(i, "sc")] = ROLE_PLANT
            receivers[vehicle_edge(i, "ca")] = (ROLE_PLANT,)
            senders[vehicle_edge(i, "ca")] = me
            for j in veh.neighbors:
                receivers[neighbour_edge(j, i)] = (me,)
                senders[neighbour_edge(j, i)] = vehicle_controller_role(j)
        return Layout(
            roles=(ROLE_PLANT, *controllers, ROLE_ATTACKER),
            phases=(("sense", (ROLE_PLANT,)), ("mode", controllers), ("control", controllers),
                    ("actuate", (ROLE_PLANT,))),
            receivers=receivers,
            senders=senders,
            flag_roles=controllers,
        )

    def build_node(self, role: str, rt: RoleRuntime, scn: Scenario) -> Node:
        fleet = scn.fleet_config
        if role == ROLE_PLANT:
            plant, buffers = fleet_plant_from_scenario(scn)
            return PlantNode(rt, FleetPlantCore(plant, buffers, fleet.sample_period_s))
        if role == ROLE_ATTACKER:
            return AttackerNode(rt, AttackerCore(attack_plan_from_scenario(scn)))
        i = self._agent(role, scn)
        vehicles = fleet.vehicles
        controller = vehicle_controller_from_scenario(scn, i, vehicle_design_of(scn, i))
        return VehicleControllerNode(rt, controller, i, list(vehicles[i - 1].neighbors), _listeners(vehicles, i),
                                     fleet.sample_period_s, realtime=scn.clock == "realtime",
                                     detector=vehicle_detector_from_scenario(scn, i),
                                     deadline_fraction=scn.realtime.deadline_fraction,
                                     send_margin_s=scn.realtime.send_margin_s,
                                     initial_state=vehicles[i - 1].initial_state)

    def findings(self, scn: Scenario) -> dict[str, Any]:
        """The conditions of Assumptions 6/8 and Theorems 1/2 on every vehicle, once per run
        (`rrmpc.agents.theory.run_findings`): one summary line and the run's ``design.json``."""
        return run_findings(scn, fleet_designs(scn.fleet_config))

    def role_environment(self, scn: Scenario, directory: Path) -> dict[str, str]:
        """Each distinct vehicle design computed once, into ``directory``, for the local role processes.

        Parameters
        ----------
        scn : Scenario
            The run's scenario.
        directory : Path
            A private directory of the run (removed with it).

        Returns
        -------
        dict of str to str
            The environment of the role processes: `DESIGN_DIR_ENV`, where each vehicle
            controller reads its design (`rrmpc.agents.build.write_designs`).
        """
        write_designs(scn.fleet_config, directory)
        return {DESIGN_DIR_ENV: str(directory)}

    def warm_role_process(self, scn: Scenario) -> None:
        """In the run's zygote, before it forks the roles: what every vehicle controller builds, once.

        Each distinct design and controller NLP (`rrmpc.agents.build.prebuild_vehicle_controllers`).

        Parameters
        ----------
        scn : Scenario
            The run's scenario.
        """
        prebuild_vehicle_controllers(scn)

    def build_controllers(self, scn: Scenario) -> None:
        """Build every vehicle controller's NLPs of ``scn`` as the roles do (`rrmpc.orchestrator.solver_build`)."""
        prebuild_vehicle_controllers(scn)

    def role_process_built(self, scn: Scenario) -> None:
        """In a role process, once its node is built: drop the controller NLPs the zygote built
        for the other vehicles (`rrmpc.agents.vehicle_mpc.release_prebuilt`).

        Parameters
        ----------
        scn : Scenario
            The run's scenario.
        """
        release_prebuilt()

    def sink(self, scn: Scenario) -> FleetSink:
        return FleetSink(scn)

    def figures(self, scn: Scenario, runs: dict[str, Path], out_dir: Path) -> None:
        from rrmpc.orchestrator.fleet.figures import fleet_compare_figures  # the plotting stack only when asked

        fleet_compare_figures(scn, runs, out_dir)

    @staticmethod
    def _agent(role: str, scn: Scenario) -> int:
        m = scn.fleet_config.size
        for i in range(1, m + 1):
            if role == vehicle_controller_role(i):
                return i
        raise ValueError(f"unknown role {role!r} of a fleet run with vehicles 1..{m}")


SYSTEM = FleetSystem()
