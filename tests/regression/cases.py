"""The CI-sized simulations that the regression and the claim tests read, each run once per session.

A case is a scenario file, overrides and the controllers to simulate; ``metrics(case, controller)``
simulates on first use and caches the rollout's metrics (a payload_short dynamic MPC takes ~5 s)."""

from __future__ import annotations

from functools import cache

from hmpc_cli.config import load_scenario
from hmpc_cli.metrics import compute_metrics
from hmpc_cli.runner import Rollout, simulate
from tests.conftest import CONFIGS

ALL = ["osc", "hierarchical_ik", "kinematic_mpc", "dynamic_mpc"]
# case name -> (scenario file, overrides, controllers)
CASES = {
    # the 12 kg parcel's saturating cycle
    "payload_short": (CONFIGS / "ci" / "payload_short.yaml", [], ALL),
    # the same path with a 1 kg parcel: nothing saturates, so each MPC must be as good as its nominal
    "easy_short": (CONFIGS / "ci" / "payload_short.yaml", ["payload.mass_kg=1"], ALL),
    "singularity": (CONFIGS / "singularity.yaml", [], ["hierarchical_ik", "kinematic_mpc"]),
}
# the cases whose figures are frozen in references.json (the claim tests read every case)
REFERENCE_CASES = ("payload_short", "singularity")


@cache
def rollout(case: str, controller: str) -> Rollout:
    path, overrides, _ = CASES[case]
    return simulate(load_scenario(path, overrides), controller)


@cache
def metrics(case: str, controller: str) -> dict:
    return compute_metrics(rollout(case, controller))
