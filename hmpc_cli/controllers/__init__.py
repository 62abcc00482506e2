"""Controller registry: build a controller from its configuration."""

from __future__ import annotations

import numpy as np

from hmpc_cli.config import (
    CrocoddylMpcConfig,
    DynamicMpcConfig,
    HierarchicalIkConfig,
    KinematicMpcConfig,
    OscConfig,
    QpOscConfig,
    ScenarioConfig,
)
from hmpc_cli.controllers.base import Command, Controller, RobotState, StepStats, TaskStack
from hmpc_cli.controllers.dynamic_mpc import DynamicMpc
from hmpc_cli.controllers.hierarchical_ik import HierarchicalIk
from hmpc_cli.controllers.kinematic_mpc import KinematicMpc
from hmpc_cli.controllers.osc import Osc
from hmpc_cli.controllers.qp_osc import QpOsc
from hmpc_cli.robots.model import RobotModel
from hmpc_cli.robots.robot import JointLimits
from hmpc_cli.trajectories import Reference

__all__ = ["Command", "Controller", "RobotState", "StepStats", "TaskStack", "build_controller"]


def build_controller(
    name: str,
    scenario: ScenarioConfig,
    model: RobotModel,
    reference: Reference,
    limits: JointLimits,
    end_index: int,
) -> Controller:
    """The controller ``name`` of the scenario. ``end_index``: the tick at which the reference
    trajectory comes to its final rest (MPCs put their terminal box there)."""
    cfg = scenario.controllers[name]
    tasks = list(scenario.tasks)
    dt = scenario.simulation.dt_s
    robot = scenario.robot
    rest = robot.posture_rad if robot.posture_rad is not None else robot.initial_q_rad
    posture = np.array(rest, float) if rest is not None else np.zeros(model.n)  # a redundant arm's null space's
    if isinstance(cfg, OscConfig):
        return Osc(name, cfg, tasks, model, reference, posture)
    if isinstance(cfg, CrocoddylMpcConfig):
        from hmpc_cli.controllers.crocoddyl_mpc import CrocoddylMpc  # the optional extra: imported where used

        return CrocoddylMpc(name, cfg, tasks, model, reference, limits, dt, posture)
    if isinstance(cfg, QpOscConfig):
        return QpOsc(name, cfg, tasks, model, reference, limits, dt, posture)
    if isinstance(cfg, HierarchicalIkConfig):
        return HierarchicalIk(name, cfg, tasks, model, reference, dt, posture)
    if isinstance(cfg, KinematicMpcConfig):
        return KinematicMpc(name, cfg, tasks, model, reference, limits, dt, end_index, posture)
    if isinstance(cfg, DynamicMpcConfig):
        return DynamicMpc(name, cfg, tasks, model, reference, limits, scenario.joint_impedance, dt, end_index, posture)
    raise TypeError(f"no controller for {type(cfg).__name__}")  # unreachable: the schema lists the kinds
