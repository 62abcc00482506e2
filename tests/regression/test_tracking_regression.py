"""Tracking numbers of the CI-sized scenarios against stored references.

The figures come from real closed-loop simulations (PyBullet + the controllers), run through the
same path as ``hmpc run``; compute times never enter. Each figure's tolerance is measured, not
guessed: ``experiments/regression_spread.py`` re-simulates every case under other OpenBLAS kernels,
numpy without AVX-512 / AVX2, one and two BLAS threads and a ±1e-12 rad initial state, and writes
``tolerances.json`` (a few times the largest deviation, with a floor of 1e-8 relative; counts
exact). So a red test means the arithmetic of a controller, a gain, a limit or the trajectory
changed, not the CPU; ``test_mutations.py`` checks that such changes are caught.

Regenerate deliberately, after a change that is *meant* to move the numbers (and say why in the
commit), then re-measure the tolerances:

    pytest tests/regression --regen-references && python experiments/regression_spread.py
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from tests.regression.cases import CASES, REFERENCE_CASES, UNREFERENCED, metrics, on

REFERENCES = Path(__file__).with_name("references.json")
TOLERANCE_FILE = Path(__file__).with_name("tolerances.json")

# the figures frozen per case and controller
FIGURES = [
    "accumulated_position_error_m",
    "accumulated_orientation_error_rad",
    "max_position_error_m",
    "max_orientation_error_rad",
    "max_torque_ratio",
    "max_velocity_ratio",
    "max_acceleration_ratio",
    "torque_step_mean_ratio",
    "torque_step_max_ratio",
    "chatter_share",
    "torque_at_limit_share",
    "torque_hf_ratio",
    "torque_limit_share",
    "solver_failures",
    "saturated_steps",
    "velocity_fault",
    "steps",
]


def compute_case(name: str) -> dict[str, dict]:
    return {c: {key: metrics(name, c)[key] for key in FIGURES} for c in CASES[name][2] if c not in UNREFERENCED}


def _load() -> dict:
    return json.loads(REFERENCES.read_text()) if REFERENCES.exists() else {}


def _tolerances() -> dict:
    return json.loads(TOLERANCE_FILE.read_text()) if TOLERANCE_FILE.exists() else {"tolerances": {}, "excluded": {}}


def violations(case: str, measured: dict[str, dict]) -> list[str]:
    """What in ``measured`` (controller -> figure -> value) lies outside the references' tolerances;
    figures the spread study excluded are not compared."""
    refs, tol = _load(), _tolerances()
    found = []
    for controller, got_figures in measured.items():
        for figure, ref_value in refs[case][controller].items():
            if figure in tol["excluded"].get(case, {}).get(controller, {}):
                continue
            limit = tol["tolerances"][case][controller][figure]["tolerance"]
            got = float(got_figures[figure])
            if math.isnan(got) and math.isnan(float(ref_value)):
                continue
            if not abs(got - float(ref_value)) <= limit:
                found.append(
                    f"{case}/{controller}/{figure}: {got:.10g} differs from the reference {float(ref_value):.10g} "
                    f"by {abs(got - float(ref_value)):.3g} (tolerance {limit:.3g})"
                )
    return found


@pytest.mark.slow
@pytest.mark.parametrize("case", [on(c) for c in sorted(REFERENCE_CASES)])
def test_tracking_numbers_match_the_references(case, request):
    measured = compute_case(case)
    if request.config.getoption("--regen-references"):
        refs = _load()
        refs[case] = measured
        REFERENCES.write_text(json.dumps(refs, indent=2, sort_keys=True) + "\n")
        pytest.skip(f"references of {case} rewritten: now run python experiments/regression_spread.py")
    assert case in _load(), f"no reference for {case}: run pytest tests/regression --regen-references"
    problems = violations(case, measured)
    assert not problems, "\n".join(problems)


def test_the_references_cover_every_case():
    refs = _load()
    assert sorted(refs) == sorted(REFERENCE_CASES)
    for case in REFERENCE_CASES:
        assert sorted(refs[case]) == sorted(c for c in CASES[case][2] if c not in UNREFERENCED)
        for controller in refs[case]:
            assert sorted(refs[case][controller]) == sorted(FIGURES)


def test_every_reference_figure_has_a_measured_tolerance():
    """The tolerances belong to these references: same figures, same values (else re-run
    experiments/regression_spread.py after regenerating them)."""
    refs, tol = _load(), _tolerances()
    for case, per_controller in refs.items():
        for controller, expected in per_controller.items():
            measured = tol["tolerances"].get(case, {}).get(controller, {})
            excluded = tol["excluded"].get(case, {}).get(controller, {})
            for figure, value in expected.items():
                entry = measured.get(figure) or excluded.get(figure)
                assert entry is not None, (
                    f"{case}/{controller}/{figure}: no tolerance; run experiments/regression_spread.py"
                )
                assert entry["reference"] == pytest.approx(float(value), rel=1e-12, abs=1e-300, nan_ok=True), (
                    f"{case}/{controller}/{figure}: tolerances.json was measured around {entry['reference']}, the "
                    f"reference is {value}; run experiments/regression_spread.py"
                )


def test_the_tracking_errors_are_guarded_in_every_case():
    """The figures CI exists to guard are never excluded as too noisy: if the spread study excludes
    an accumulated error, the controller behind it depends on the last bits of its arithmetic."""
    excluded = _tolerances()["excluded"]
    for case, per_controller in excluded.items():
        for controller, figures in per_controller.items():
            for figure in ("accumulated_position_error_m", "accumulated_orientation_error_rad"):
                assert figure not in figures, (
                    f"{case}/{controller}/{figure} moves by {figures[figure]['spread']:.3g} when only the arithmetic "
                    "changes (experiments/regression_spread.py): an ill-conditioned controller, not a reference"
                )
