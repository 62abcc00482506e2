"""Controller registry: build a controller from its configuration."""

from __future__ import annotations

from hmpc_cli.config import HierarchicalIkConfig, OscConfig, ScenarioConfig
from hmpc_cli.controllers.base import Command, Controller, RobotState, StepStats, TaskStack
from hmpc_cli.controllers.hierarchical_ik import HierarchicalIk
from hmpc_cli.controllers.osc import Osc
from hmpc_cli.robots.model import RobotModel
from hmpc_cli.trajectories import Reference

__all__ = ["Command", "Controller", "RobotState", "StepStats", "TaskStack", "build_controller"]


def build_controller(name: str, scenario: ScenarioConfig, model: RobotModel, reference: Reference) -> Controller:
    cfg = scenario.controllers[name]
    tasks = list(scenario.tasks)
    if isinstance(cfg, OscConfig):
        return Osc(name, cfg, tasks, model, reference)
    if isinstance(cfg, HierarchicalIkConfig):
        return HierarchicalIk(name, cfg, tasks, model, reference, scenario.simulation.dt_s)
    raise TypeError(f"no controller for {type(cfg).__name__}")  # unreachable: the schema lists the kinds
