"""Tracking numbers of the CI-sized scenarios against stored references.

The figures come from real closed-loop simulations (PyBullet + the controllers), run through the
same path as ``hmpc run``. Tolerances are explicit per metric; compute times never enter. With the
pinned versions (constraints.txt) the simulation is deterministic, so the tolerances only absorb
floating-point differences between machines; a changed gain, limit, trajectory or controller moves
these numbers far outside them.

Regenerate deliberately, after a change that is *meant* to move the numbers (and say why in the
commit):  pytest tests/regression --regen-references
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from tests.regression.cases import CASES, REFERENCE_CASES, metrics

REFERENCES = Path(__file__).with_name("references.json")

# metric -> (relative tolerance, absolute tolerance)
TOLERANCES = {
    "accumulated_position_error_m": (1e-4, 1e-9),
    "accumulated_orientation_error_rad": (1e-4, 1e-9),
    "max_position_error_m": (1e-4, 1e-9),
    "max_orientation_error_rad": (1e-4, 1e-9),
    "max_torque_ratio": (1e-4, 1e-9),
    "max_velocity_ratio": (1e-4, 1e-9),
    "max_acceleration_ratio": (1e-3, 1e-6),
    "torque_step_mean_ratio": (1e-4, 1e-9),
    "torque_step_max_ratio": (1e-4, 1e-9),
    "chatter_share": (0, 1e-3),  # at most a few ticks (of ~4600)
    "torque_at_limit_share": (0, 1e-3),
    "solver_failures": (0, 0),
    "saturated_steps": (0.01, 1),
    "velocity_fault": (0, 0),
    "steps": (0, 0),
}


def compute_case(name: str) -> dict[str, dict]:
    return {c: {key: metrics(name, c)[key] for key in TOLERANCES} for c in CASES[name][2]}


def _load() -> dict:
    return json.loads(REFERENCES.read_text()) if REFERENCES.exists() else {}


@pytest.mark.parametrize("case", sorted(REFERENCE_CASES))
def test_tracking_numbers_match_the_references(case, request):
    measured = compute_case(case)
    if request.config.getoption("--regen-references"):
        refs = _load()
        refs[case] = measured
        REFERENCES.write_text(json.dumps(refs, indent=2, sort_keys=True) + "\n")
        pytest.skip(f"references of {case} rewritten")
    refs = _load()
    assert case in refs, f"no reference for {case}: run pytest tests/regression --regen-references"
    for controller, expected in refs[case].items():
        for key, ref_value in expected.items():
            rtol, atol = TOLERANCES[key]
            got = measured[controller][key]
            if isinstance(ref_value, bool):
                assert got == ref_value, f"{case}/{controller}/{key}: {got} != reference {ref_value}"
            else:
                assert got == pytest.approx(ref_value, rel=rtol, abs=atol), (
                    f"{case}/{controller}/{key}: {got} differs from the reference {ref_value} "
                    f"(rtol {rtol}, atol {atol})"
                )


def test_the_references_cover_every_case():
    refs = _load()
    assert sorted(refs) == sorted(REFERENCE_CASES)
    for case in REFERENCE_CASES:
        assert sorted(refs[case]) == sorted(CASES[case][2])
