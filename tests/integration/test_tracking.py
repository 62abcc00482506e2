"""Short real simulations: both baselines track a slow path without payload to a few millimetres."""

import numpy as np
import pytest

from hmpc_cli.metrics import compute_metrics
from hmpc_cli.runner import simulate
from hmpc_cli.scenario import load_scenario
from tests.conftest import small_scenario


@pytest.fixture(scope="module")
def slow_config(tmp_path_factory):
    import yaml

    path = tmp_path_factory.mktemp("slow") / "slow.yaml"
    path.write_text(yaml.safe_dump(small_scenario()))
    return load_scenario(path)


@pytest.mark.parametrize("name", ["osc", "hierarchical_ik"])
def test_baseline_tracks_a_slow_path(slow_config, name):
    rollout = simulate(slow_config, name)
    m = compute_metrics(rollout)
    assert m["steps"] == 1800
    assert m["max_position_error_m"] < 1e-3
    assert m["max_orientation_error_rad"] < 5e-3
    assert m["saturated_steps"] == 0 and not m["velocity_fault"]
    # it ends where the path ends
    assert np.linalg.norm(rollout.position_error[-1]) < 1e-3


def test_osc_loses_tracking_when_the_payload_is_unknown(write_scenario):
    data = small_scenario(
        payload={"mass_kg": 5.0, "com_offset_m": [0, 0, 0.1], "size_m": [0.2, 0.2, 0.2], "known_fraction": 0.0}
    )
    config = load_scenario(write_scenario(data), ["simulation.duration_s=1.0"])
    unknown = compute_metrics(simulate(config, "osc"))
    known = compute_metrics(
        simulate(
            load_scenario(write_scenario(data), ["simulation.duration_s=1.0", "payload.known_fraction=1.0"]), "osc"
        )
    )
    assert unknown["accumulated_position_error_m"] > 3 * known["accumulated_position_error_m"]
