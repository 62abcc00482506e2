"""Tasks written in the scenario file, in closed loop (issue 32): a posture task on a redundant arm."""

from __future__ import annotations

import numpy as np
import pytest
import yaml

from hmpc_cli import api
from hmpc_cli.robots.model import RobotModel
from hmpc_cli.robots.robot import build_robot_setup
from tests.conftest import CONFIGS

pytest.importorskip("example_robot_data")


@pytest.mark.slow
def test_a_posture_task_holds_a_redundant_arms_null_space_like_the_built_in_one(tmp_path):
    """The Panda's seventh joint: with a posture task in the file (and so no built-in posture) every
    controller tracks as with the built-in one and keeps its null space on the posture at least as
    well (figures: docs/measurements/2026-12-17-structure.md)."""
    data = yaml.safe_load((CONFIGS / "examples" / "panda.yaml").read_text())
    n = len(data["robot"]["initial_q_rad"])
    data["tasks"].append({"kind": "posture", "kp": [100.0] * n, "kd": [20.0] * n, "mpc_weight": 1e-3})
    path = tmp_path / "panda_posture.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    short = {"simulation.duration_s": 2.0}
    built_in = api.run(CONFIGS / "examples" / "panda.yaml", overrides=short)
    written = api.run(path, overrides=short)
    runs = {"built-in": built_in, "written": written}
    model = RobotModel.controller_model(build_robot_setup(written.config))
    posture = np.array(data["robot"]["initial_q_rad"])
    for name in written.controllers:
        a = built_in.metrics.set_index("controller").loc[name]
        b = written.metrics.set_index("controller").loc[name]
        assert b["solver_failures"] == 0 and b["torque_hf_ratio"] < 1e-3, name
        for key in ("accumulated_position_error_m", "accumulated_orientation_error_rad"):
            assert b[key] <= 1.1 * a[key] + 1e-9, (name, key, a[key], b[key])
        # the null space: q's offset from the posture along the direction the 6 task rows leave free
        offsets = {label: _null_offsets(run.rollouts[name], model, posture) for label, run in runs.items()}
        assert offsets["written"].max() <= offsets["built-in"].max() + 1e-6, (name, offsets)
        assert offsets["written"][-1] < 0.01, (name, offsets["written"][-1])


def _null_offsets(rollout, model, posture: np.ndarray) -> np.ndarray:
    out = []
    for k in range(0, rollout.steps, 50):
        model.update_kinematics(rollout.q[k])
        free = np.linalg.svd(model.J)[2][-1]  # the Jacobian's null direction (7 joints, 6 rows)
        out.append(abs(free @ (rollout.q[k] - posture)))
    return np.array(out)
