"""Shared fixtures: small scenario files written on the fly."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

REPO = Path(__file__).resolve().parents[1]
CONFIGS = REPO / "configs"


def small_scenario(**changes) -> dict:
    """An RS007N scenario without payload on a slow, short path (both baselines)."""
    data = {
        "name": "small",
        "robot": {"model": "rs007n", "initial_q_rad": [0.0, 0.6, -1.2, 0.0, -1.3, 0.0]},
        "tasks": [
            {"kind": "position", "kp": [100, 100, 100], "kd": [20, 20, 20], "mpc_weight": 10},
            {"kind": "orientation", "kp": [50, 50, 50], "kd": [14, 14, 14], "mpc_weight": 10},
        ],
        "simulation": {"dt_s": 0.001},
        "trajectory": {
            "start_dwell_s": 0.1,
            "waypoints": [
                {"position_m": [0.1, 0.5, 0.45], "rpy_rad": [3.14159, 0.0, 0.3], "duration_s": 1.5, "dwell_s": 0.2}
            ],
        },
        "controllers": {"osc": {}, "hierarchical_ik": {}},
    }
    for key, value in changes.items():
        data[key] = value
    return data


@pytest.fixture
def write_scenario(tmp_path: Path):
    def write(data: dict | str, name: str = "scenario.yaml") -> Path:
        path = tmp_path / name
        path.write_text(data if isinstance(data, str) else yaml.safe_dump(data, sort_keys=False))
        return path

    return write


def pytest_addoption(parser):
    parser.addoption(
        "--regen-references",
        action="store_true",
        default=False,
        help="rewrite tests/regression/references.json from fresh simulations (do this on purpose only)",
    )
