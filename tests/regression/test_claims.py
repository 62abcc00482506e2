"""What the controllers must do, not only what they did: behavioural bounds on the CI-sized cases
with the shipped settings (issue 11). A controller that tracks well only because its torque rings
at the sampling rate, or an MPC worse than its own nominal where nothing binds, fails here.

- every controller: ``chatter_share`` ≤ 0.5 % (a bang-bang torque is 1.0), no failed QP, no
  divergence, no velocity fault (but the IK's through the singularity);
- 12 kg parcel (OSC saturates and loses its hierarchy): the dynamic MPC halves OSC's Σ‖e_pos‖, cuts
  its Σ‖e_ori‖ ten-fold, with torque steps ≤ 3 × OSC's on average, no failed QP, demanded torque
  within the limits; the kinematic MPC (its joint loop saturates) within 2 × of its IK nominal; the
  one-step QP (qp_osc: the torque limits without a horizon) halves OSC's Σ‖e_pos‖ but not its
  Σ‖e_ori‖, a hundred times the dynamic MPC's; on the 1 kg path it is OSC;
- 1 kg parcel, and robots from other packages' URDFs (xArm6, UR5 with its meshes, Kinova's j2s6s200
  read with its transmissions, the redundant Panda with its fingers locked: the kinematic MPC only, see
  docs/measured.md; KUKA's LBR iiwa from pybullet_data; nothing saturates): the dynamic MPC
  at least as good as OSC on both tasks, the kinematic MPC within 2 × of the IK on both;
- a real loop (configs/payload_realistic.yaml: one tick of delay the controllers are not told of, a
  200 Hz torque loop, noise, unknown friction; issue 27): the dynamic MPC's torque content above ~40 Hz
  (``torque_hf_ratio``, over the run and over its worst second) within 2 × OSC's or 2 % of the limit
  (``HF_FLOOR``: on the C2 reference OSC's fell to 0.2 % of it), at a limit on at most
  0.5 % of ticks more than OSC, with half OSC's Σ‖e_pos‖ and a tenth of its Σ‖e_ori‖; the kinematic
  MPC's and the one-step QP's within 2 × OSC's too; and the settings before issue 27 do limit-cycle there, and these bounds
  say so;
- redundant arms (Panda, iiwa): every controller's null space at rest when the hand rests, the iiwa's
  back where it started (the posture task of issue 29), at a cost to OSC of at most 5 % on either error;
- singularity: the IK's velocities fault, the kinematic MPC's do not; its measured accelerations stay
  within 1.5 × their limits (the IK's pass 10 ×: issue 28; measured 1.18 × and 49 ×) and come to rest
  after the pass (no accelerate-into-overshoot cycle); away from the pass (outside ±0.75 s of the IK's
  closest approach to q5 = 0: the acceleration-limited wrist needs ~0.6 s to finish its flip) it tracks
  within 2 × of the IK in position and orientation (measured: 1.01 ×, 1.00 ×);
- an easy path (the CI payload path 3.6 × slower, 1 kg: no limit binds, the kinematic MPC held to the
  acceleration limits): the kinematic MPC within 2 × of its IK nominal (measured 1.000 ×, 1.0005 ×).
"""

from __future__ import annotations

import numpy as np
import pytest

from hmpc_cli.metrics import compute_metrics
from tests.conftest import DYNAMIC_MPC_BEFORE_ISSUE_27
from tests.regression.cases import (
    ALL,
    BASELINES,
    CASES,
    CROCODDYL,
    CROCODDYL_OVERRIDES,
    MUJOCO,
    PAYLOAD_CASES,
    SINGULARITY_CASES,
    grouped,
    metrics,
    on,
    rollout,
)

pytestmark = pytest.mark.slow  # every case is a closed-loop simulation of seconds

CHATTER = 0.005


@pytest.mark.parametrize(
    "case, controller", [on(case, c) for case, (_, _, controllers) in CASES.items() for c in controllers]
)
def test_no_controller_chatters_faults_or_fails(case, controller):
    m = metrics(case, controller)
    assert m["chatter_share"] <= CHATTER, f"{case}/{controller}: chatter on {m['chatter_share']:.1%} of ticks"
    assert np.isnan(m["diverged_at_s"])
    if not case.startswith("singularity"):  # where the IK's velocity fault is the point
        assert not m["velocity_fault"], f"{case}/{controller}: velocity fault"
    assert m["solver_failures"] == 0, f"{case}/{controller}: {m['solver_failures']} failed QPs"


def _errors(case, controller):
    m = metrics(case, controller)
    return m["accumulated_position_error_m"], m["accumulated_orientation_error_rad"]


@pytest.mark.parametrize("case", [on(c) for c in PAYLOAD_CASES])
def test_dynamic_mpc_holds_the_hierarchy_osc_loses_under_the_parcel(case):
    mpc, osc = metrics(case, "dynamic_mpc"), metrics(case, "osc")
    (pos, ori), (pos_osc, ori_osc) = _errors(case, "dynamic_mpc"), _errors(case, "osc")
    assert osc["saturated_steps"] > 0  # the case is one where OSC saturates
    assert pos <= 0.5 * pos_osc and ori <= 0.1 * ori_osc
    assert mpc["torque_step_mean_ratio"] <= 3.0 * osc["torque_step_mean_ratio"]
    assert mpc["solver_failures"] == 0 and mpc["max_torque_ratio"] <= 1.0 + 1e-12


@grouped("payload_short")
def test_the_one_step_qp_keeps_the_position_task_and_only_the_horizon_holds_the_hierarchy():
    """Issue 34: is it the horizon or only the torque limits in a QP? qp_osc solves OSC's tasks with strict
    priority under the torque limits, one tick at a time: the higher task keeps what the limits allow, so
    it cuts OSC's position error (measured 0.36 x), but the orientation it loses like OSC (0.95 x): the
    dynamic MPC, seeing the saturation coming 40 ticks ahead, keeps both (measured 1/2800 of the one-step
    QP's orientation error, 0.37 x its position error)."""
    osc, qp, mpc = (metrics("payload_short", c) for c in ("osc", "qp_osc", "dynamic_mpc"))
    (pos, ori), (pos_osc, ori_osc) = _errors("payload_short", "qp_osc"), _errors("payload_short", "osc")
    pos_mpc, ori_mpc = _errors("payload_short", "dynamic_mpc")
    assert pos <= 0.5 * pos_osc, f"{pos:.4g} against OSC's {pos_osc:.4g}"
    assert ori >= 0.5 * ori_osc, f"{ori:.4g} against OSC's {ori_osc:.4g}: the one-step QP holds the orientation?"
    assert ori_mpc <= 0.01 * ori and pos_mpc <= 0.5 * pos
    assert qp["max_torque_ratio"] <= 1.0 + 1e-9 and qp["saturated_steps"] == 0  # it never asks beyond them
    assert qp["torque_step_max_ratio"] <= 3.0 * osc["torque_step_max_ratio"]
    assert mpc["solver_failures"] == qp["solver_failures"] == 0


@grouped("payload_short")
@pytest.mark.skipif(not CROCODDYL, reason="the optional extra crocoddyl is not installed")
def test_the_linear_mpc_tracks_better_than_crocoddyls_nonlinear_one():
    """Issue 34: how far is linearising along the nominal from solving the nonlinear problem? Crocoddyl's
    Box-FDDP, one real-time iteration a tick over the same 40 steps of 1 ms, the same tasks as costs and
    the torque limits as its bounds, holds the hierarchy OSC loses (measured 0.16 x and 0.02 x OSC's
    errors), but the dynamic MPC, linearised along its OSC nominal, tracks better on both tasks (0.84 x
    and 0.017 x Crocoddyl's; on the whole payload path 0.44 x and 0.017 x at 0.42 x its step time:
    experiments/baselines.py)."""
    croc = metrics("payload_short", "crocoddyl_mpc")
    (pos, ori), (pos_osc, ori_osc) = _errors("payload_short", "crocoddyl_mpc"), _errors("payload_short", "osc")
    pos_mpc, ori_mpc = _errors("payload_short", "dynamic_mpc")
    assert pos <= 0.5 * pos_osc and ori <= 0.1 * ori_osc, f"{pos:.4g} / {ori:.4g} against {pos_osc:.4g} / {ori_osc:.4g}"
    assert pos_mpc <= pos and ori_mpc <= 0.1 * ori, f"{pos_mpc:.4g} / {ori_mpc:.4g} against {pos:.4g} / {ori:.4g}"
    assert croc["max_torque_ratio"] <= 1.0 + 1e-9 and croc["solver_failures"] == 0


@pytest.mark.skipif(not CROCODDYL, reason="the optional extra crocoddyl is not installed")
def test_crocoddyls_real_time_iteration_rings_on_a_real_loop():
    """On the real loop (configs/payload_realistic.yaml: a tick of delay nobody is told of, a 200 Hz torque
    loop, noise, friction) the nonlinear MPC, re-planned from each measurement with nothing on its
    torque's rate, rings from the start as the dynamic MPC did before issue 27 (the wrist's torque content
    above ~40 Hz 0.36 of its limit in the first 2 s, 0.41 over the run): the bounds that hold the dynamic
    MPC catch it."""
    from hmpc_cli.runner import simulate
    from hmpc_cli.scenario import load_scenario

    path, _, _ = CASES["realistic"]
    window = ["simulation.duration_s=2", *CROCODDYL_OVERRIDES]
    croc = compute_metrics(simulate(load_scenario(path, window), "crocoddyl_mpc"))
    osc = compute_metrics(simulate(load_scenario(path, window), "osc"))
    failed = _loop_bounds(croc, osc)
    assert any(f.startswith("torque_hf_ratio") for f in failed), failed
    assert croc["torque_hf_ratio"] > 0.1 and croc["solver_failures"] == 0


@grouped("easy_short")
def test_where_nothing_binds_the_one_step_qp_is_osc():
    """Nothing binds on the 1 kg path: qp_osc's torque is OSC's every tick (its QPs' optimum where OSC's
    torque keeps every limit), so are its errors."""
    assert metrics("easy_short", "osc")["saturated_steps"] == 0
    assert _errors("easy_short", "qp_osc") == pytest.approx(_errors("easy_short", "osc"), rel=1e-12)


@grouped("payload_short")
@pytest.mark.parametrize("controller", ALL + BASELINES)
def test_no_controller_steps_its_torque_by_more_than_a_fifth_of_the_limit(controller):
    """The reference is C2 (quintic moves by default: issue 28), so no waypoint asks any controller for a
    torque step; with the paper's cubic moves OSC stepped 1.00 of J5's limit in one tick on this path."""
    m = metrics("payload_short", controller)
    assert m["torque_step_max_ratio"] <= 0.2, f"{controller}: {m['torque_step_max_ratio']:.3f} of a limit in one tick"


@pytest.mark.parametrize(
    "case",
    [
        on(c)
        for c in [
            "payload_short",
            "easy_short",
            "easy_slow",
            "xarm6",
            "ur5",
            "panda",
            "kinova",
            "iiwa",
            "baxter",
            "tiago",
        ]
    ],
)
def test_kinematic_mpc_is_as_good_as_its_nominal(case):
    (pos, ori), (pos_ik, ori_ik) = _errors(case, "kinematic_mpc"), _errors(case, "hierarchical_ik")
    assert pos <= 2.0 * pos_ik and ori <= 2.0 * ori_ik


@pytest.mark.parametrize(
    "case", [on(c) for c in ["easy_short", "xarm6", "ur5", "panda", "kinova", "iiwa", "baxter", "tiago"]]
)
def test_dynamic_mpc_is_at_least_as_good_as_osc_where_nothing_saturates(case):
    assert metrics(case, "osc")["saturated_steps"] == 0
    (pos, ori), (pos_osc, ori_osc) = _errors(case, "dynamic_mpc"), _errors(case, "osc")
    # where nothing binds the MPC's plan is its OSC nominal up to its small Q_d and torque terms, so
    # "as good" holds to 0.1 % (UR5: orientation 0.37701 against 0.37699 rad); on the 7-joint Panda
    # only with nominal_position_weight (without it 1.9 % above OSC's position error)
    assert pos <= 1.001 * pos_osc and ori <= 1.001 * ori_osc, (
        f"{case}: {pos:.5g} / {ori:.5g} against OSC's {pos_osc:.5g} / {ori_osc:.5g}"
    )


REDUNDANT = ["panda", "iiwa", "baxter", "tiago"]


@pytest.mark.parametrize("case, controller", [on(case, c) for case in REDUNDANT for c in ALL])
def test_a_redundant_arms_null_space_comes_to_rest(case, controller):
    """The hand rests at the end (Panda: 0.3 s; iiwa: 0.5 s, back at its start pose): the joints must
    too (with no null-space damping they drift on at ~0.1 rad/s), and the iiwa's where they started (the
    posture task; without it OSC's joints end 0.085 rad away, the kinematic MPC's 0.091 and still moving)."""
    r = rollout(case, controller)
    last = r.t >= r.t[-1] - 0.1
    assert np.abs(r.dq[last]).max() < 0.01
    if case == "iiwa":
        assert np.abs(r.q[-1] - r.q[0]).max() < 0.005


@pytest.mark.parametrize("case", [on(c) for c in REDUNDANT])
def test_the_posture_task_costs_osc_at_most_five_percent(case):
    from hmpc_cli.runner import simulate
    from hmpc_cli.scenario import load_scenario
    from tests.regression.cases import scenario_path

    _, overrides, _ = CASES[case]
    free = load_scenario(
        scenario_path(case),
        [*overrides, "controllers.osc.null_space_stiffness=0", "controllers.osc.null_space_damping=10"],
    )
    without = compute_metrics(simulate(free, "osc"))
    (pos, ori), pos_free, ori_free = (
        _errors(case, "osc"),
        *(without[k] for k in ("accumulated_position_error_m", "accumulated_orientation_error_rad")),
    )
    assert pos <= 1.05 * pos_free and ori <= 1.05 * ori_free, (
        f"{pos:.4g} / {ori:.4g} against {pos_free:.4g} / {ori_free:.4g}"
    )


@pytest.mark.parametrize("case", [on(c) for c in SINGULARITY_CASES])
def test_kinematic_mpc_passes_the_singularity_that_faults_the_ik(case):
    assert metrics(case, "hierarchical_ik")["velocity_fault"]
    assert not metrics(case, "kinematic_mpc")["velocity_fault"]
    ik, mpc = rollout(case, "hierarchical_ik"), rollout(case, "kinematic_mpc")
    t_pass = ik.t[np.argmin(np.abs(ik.q[:, 4]))]  # the IK's closest approach to q5 = 0
    away = np.abs(ik.t - t_pass) > 0.75
    for quantity in ("position_error", "orientation_error"):
        e_ik = np.linalg.norm(getattr(ik, quantity), axis=1)[away].sum()
        e_mpc = np.linalg.norm(getattr(mpc, quantity), axis=1)[away].sum()
        assert e_mpc <= 2.0 * e_ik, f"{quantity}: {e_mpc:.4g} against the IK's {e_ik:.4g} away from the pass"


@grouped("singularity")
def test_kinematic_mpc_keeps_its_acceleration_limits_through_the_singularity():
    assert metrics("singularity", "hierarchical_ik")["max_acceleration_ratio"] > 10.0  # the paper's baseline
    assert metrics("singularity", "kinematic_mpc")["max_acceleration_ratio"] <= 1.5
    mpc = rollout("singularity", "kinematic_mpc")
    limits = mpc.limits["acceleration_rad_s2"]
    # the last 0.4 s of the 0.5 s dwell at the end: the arm must be at rest (measured: 1e-4 of a limit;
    # without the terminal cost, 1.17: it cycles between its acceleration limits)
    settled = mpc.t[1:] >= mpc.t[-1] - 0.4
    acc = np.abs(np.diff(mpc.dq, axis=0) / mpc.dt)[settled] / limits
    assert acc.max() < 0.05, f"still {acc.max():.2f} of a limit in the final dwell: a limit cycle"


@pytest.mark.skipif(not MUJOCO, reason="the optional extra mujoco is not installed")
@pytest.mark.parametrize(
    "case, reference", [on("payload_short_mujoco", "payload_short"), on("singularity_mujoco", "singularity")]
)
def test_on_mujoco_the_ideal_plant_gives_pybullets_figures(case, reference):
    """Issue 35: both engines step the model's semi-implicit Euler, so on the ideal plant MuJoCo's closed
    loops are PyBullet's (the frozen references) to far below any claim's margin (measured: at most 7e-13
    relative over the guarded figures; the two part only where a joint limit or friction acts, which these
    paths never reach)."""
    import json
    from pathlib import Path

    refs = json.loads((Path(__file__).with_name("references.json")).read_text())[reference]
    for controller in CASES[case][2]:
        m = metrics(case, controller)
        for key in ("accumulated_position_error_m", "accumulated_orientation_error_rad", "max_torque_ratio"):
            assert m[key] == pytest.approx(refs[controller][key], rel=1e-8), f"{controller} {key}"


def test_the_papers_explicit_euler_rings_and_the_metrics_show_it():
    """The root cause of issue 11, kept visible: the paper's explicit Euler model in a feedback MPC at
    1 kHz flips the torque between its limits at almost every tick, and the metrics say so."""
    from hmpc_cli.metrics import compute_metrics
    from hmpc_cli.runner import simulate
    from hmpc_cli.scenario import load_scenario

    path, _, _ = CASES["payload_short"]
    d = "controllers.dynamic_mpc."
    paper = [f"{d}discretization=explicit", f"{d}task_jacobians=projected", f"{d}torque_rate_weight=0"]
    paper += DYNAMIC_MPC_BEFORE_ISSUE_27
    config = load_scenario(path, ["simulation.duration_s=1.0", f"{d}nominal_torque_weight=0", *paper])
    m = compute_metrics(simulate(config, "dynamic_mpc"))
    assert m["chatter_share"] > 0.5 and m["torque_step_mean_ratio"] > 1.0


# HF content a torque may have whatever OSC's: 2 % of the limit (RMS above ~40 Hz). With the cubic
# reference OSC's own was 0.026 (its waypoint steps), so "2 x OSC's" was the bound; on the C2 reference
# (issue 28) OSC's fell to 0.0018 and the dynamic MPC's to 0.0068 (0.011 over its worst second, the wrist:
# no peak, noise through its feedback). A limit cycle reads 0.58 (0.93 over its worst second).
HF_FLOOR = 0.02


def _loop_bounds(mpc: dict, osc: dict) -> list[str]:
    """What a real loop asks of a torque (issue 27), as the failures found."""
    failed = []
    for key in ("torque_hf_ratio", "torque_hf_peak_ratio"):
        if not mpc[key] <= max(2.0 * osc[key], HF_FLOOR):
            failed.append(f"{key} {mpc[key]:.3g} > 2 x OSC's {osc[key]:.3g} and > {HF_FLOOR:g}")
    if not mpc["torque_limit_share"] <= osc["torque_limit_share"] + 0.005:
        failed.append(f"at a limit on {mpc['torque_limit_share']:.2%} of ticks, OSC {osc['torque_limit_share']:.2%}")
    return failed


@grouped("realistic")
def test_a_real_loop_does_not_set_the_dynamic_mpc_ringing():
    mpc, osc = metrics("realistic", "dynamic_mpc"), metrics("realistic", "osc")
    assert not _loop_bounds(mpc, osc), _loop_bounds(mpc, osc)
    (pos, ori), (pos_osc, ori_osc) = _errors("realistic", "dynamic_mpc"), _errors("realistic", "osc")
    assert pos <= 0.5 * pos_osc and ori <= 0.1 * ori_osc, f"{pos:.4g} / {ori:.4g} against {pos_osc:.4g} / {ori_osc:.4g}"
    assert mpc["solver_failures"] == 0 and np.isnan(mpc["diverged_at_s"])
    for other in ("kinematic_mpc", "qp_osc"):
        assert metrics("realistic", other)["torque_hf_ratio"] <= max(2.0 * osc["torque_hf_ratio"], HF_FLOOR), other


def test_the_settings_before_issue_27_limit_cycle_on_a_real_loop_and_the_bounds_see_it():
    """The controller of commit 83d1675 (a 10-step horizon, no correction-rate weight, no torque
    reserve) on the same loop: the wrist torques swing between their limits at ~100 Hz from ~2 s on."""
    from hmpc_cli.runner import simulate
    from hmpc_cli.scenario import load_scenario

    path, _, _ = CASES["realistic"]
    window = ["simulation.duration_s=5"]
    mpc = compute_metrics(simulate(load_scenario(path, [*window, *DYNAMIC_MPC_BEFORE_ISSUE_27]), "dynamic_mpc"))
    osc = compute_metrics(simulate(load_scenario(path, window), "osc"))
    failed = _loop_bounds(mpc, osc)
    assert len(failed) == 3, failed  # every bound: the run's HF, its worst second's, the share at a limit
    assert mpc["torque_hf_peak_ratio"] > 0.3  # a large share of the limit, not a marginal excess
