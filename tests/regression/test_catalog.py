"""Every fixed-base arm of the usual packages loads and runs every controller (issue 29): for each arm
of tests/regression/catalog.py, one plant step (PyBullet's and MuJoCo's) is the model's semi-implicit Euler step to 1e-8, and the
small Cartesian move gives no velocity fault, no chatter, no failed QP and no divergence with every
controller. The table of what each needed and tracked: ``python experiments/catalog.py``
(docs/catalog.md)."""

from __future__ import annotations

from functools import cache

import numpy as np
import pytest

from hmpc_cli.metrics import compute_metrics
from hmpc_cli.robots.robot import build_robot_setup
from hmpc_cli.runner import simulate
from hmpc_cli.scenario import load_scenario
from tests.conftest import assert_plant_step_is_euler
from tests.regression.cases import ALL, MUJOCO
from tests.regression.catalog import CATALOG, catalog_scenario

pytestmark = pytest.mark.slow


@pytest.mark.parametrize("engine", ["pybullet", *(["mujoco"] if MUJOCO else [])])
@pytest.mark.parametrize("robot", list(CATALOG))
def test_one_plant_step_is_the_models_semi_implicit_euler_step(robot, engine):
    setup = build_robot_setup(load_scenario(catalog_scenario(robot)))
    assert_plant_step_is_euler(setup, robot, np.minimum(setup.limits.velocity_rad_s, 2.0), engine=engine)


@cache
def _metrics(robot: str, controller: str) -> dict:
    return compute_metrics(simulate(load_scenario(catalog_scenario(robot)), controller))


@pytest.mark.parametrize("robot, controller", [(r, c) for r in CATALOG for c in ALL])
def test_every_controller_moves_every_arm(robot, controller):
    m = _metrics(robot, controller)
    assert not m["velocity_fault"], f"{robot}/{controller}: velocity fault ({m['max_velocity_ratio']:.3g} x a limit)"
    assert m["chatter_share"] <= 0.005 and m["solver_failures"] == 0 and np.isnan(m["diverged_at_s"])
    assert m["accumulated_position_error_m"] < 0.1 * m["steps"] * 1e-3  # under 0.1 m on average: it tracks
