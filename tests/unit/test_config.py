import pytest

from hmpc_cli.config import to_plain
from hmpc_cli.errors import ConfigError
from hmpc_cli.scenario import load_scenario
from tests.conftest import CONFIGS, small_scenario


@pytest.mark.parametrize("name", ["payload.yaml", "singularity.yaml", "ci/payload_short.yaml", "examples/panda.yaml"])
def test_shipped_scenarios_validate(name):
    from hmpc_cli.robots.robot import build_robot_setup

    config = load_scenario(CONFIGS / name)
    assert config.controllers
    assert build_robot_setup(config).n == len(config.robot.initial_q_rad)  # the URDF found, its joints counted


def test_overrides_apply_and_parse_values(write_scenario):
    path = write_scenario(small_scenario())
    config = load_scenario(
        path, ["simulation.duration_s=0.5", "tasks.0.kp=[1, 2, 3]", "controllers.osc.svd_threshold=1e-6"]
    )
    assert config.simulation.duration_s == 0.5
    assert config.tasks[0].kp == [1, 2, 3]
    assert config.controllers["osc"].svd_threshold == 1e-6


def test_payload_override_creates_the_section(write_scenario):
    config = load_scenario(write_scenario(small_scenario()), ["payload.mass_kg=8"])
    assert config.payload.mass_kg == 8 and config.payload.known_fraction == 1.0


def _error(path, overrides=()):
    with pytest.raises(ConfigError) as info:
        load_scenario(path, list(overrides))
    message = str(info.value)
    assert "\n" not in message
    assert message.startswith(str(path))
    return message


def test_unknown_key_suggests_the_right_one(write_scenario):
    data = small_scenario()
    data["simulation"]["durration_s"] = 3
    assert "simulation.durration_s: unknown key; did you mean 'duration_s'?" in _error(write_scenario(data))


def test_unknown_override_key_suggests(write_scenario):
    msg = _error(write_scenario(small_scenario()), ["payload.mas_kg=3"])
    assert "payload.mas_kg: unknown key; did you mean 'mass_kg'?" in msg


def test_unknown_controller_setting_suggests(write_scenario):
    msg = _error(write_scenario(small_scenario()), ["controllers.osc.svd_treshold=1"])
    assert "controllers.osc.svd_treshold: unknown key; did you mean 'svd_threshold'?" in msg


def test_unknown_controller_kind(write_scenario):
    msg = _error(write_scenario(small_scenario(controllers={"ocs": {}})))
    assert "controllers.ocs.kind: 'ocs' is not one of osc, hierarchical_ik" in msg


def test_wrong_type(write_scenario):
    msg = _error(write_scenario(small_scenario()), ["simulation.dt_s=fast"])
    assert "simulation.dt_s" in msg and "'fast'" in msg


def test_nan_is_refused(write_scenario):
    msg = _error(write_scenario(small_scenario()), ["tasks.0.mpc_weight=.nan"])
    assert "tasks.0.mpc_weight" in msg and "finite" in msg


def test_negative_duration_is_refused(write_scenario):
    msg = _error(write_scenario(small_scenario()), ["simulation.duration_s=-1"])
    assert "simulation.duration_s: must be greater than 0 (got -1" in msg


def test_list_length_must_match_the_joints(write_scenario):
    msg = _error(write_scenario(small_scenario()), ["robot.torque_limits_nm=[1, 2, 3]"])
    assert "robot.torque_limits_nm: has 3 values, the robot has 6 joints" in msg


def test_gain_list_must_have_three_values(write_scenario):
    msg = _error(write_scenario(small_scenario()), ["tasks.1.kd=[1, 2]"])
    assert "tasks.1.kd" in msg and "at least 3" in msg


def test_missing_required_key(write_scenario):
    data = small_scenario()
    del data["tasks"]
    assert "tasks: required key is missing" in _error(write_scenario(data))


def test_missing_empty_and_garbage_files(tmp_path, write_scenario):
    assert "no such file" in _error(tmp_path / "nope.yaml")
    assert "the file is empty" in _error(write_scenario("", "empty.yaml"))
    assert "not valid YAML" in _error(write_scenario("robot: [1, 2\n  x: }", "garbage.yaml"))
    assert "expected a mapping" in _error(write_scenario("- 1\n- 2\n", "list.yaml"))
    assert "duplicate key 'robot'" in _error(write_scenario("robot: 1\nrobot: 2\n", "dup.yaml"))


def test_override_without_equals(write_scenario):
    assert "expected KEY=VALUE" in _error(write_scenario(small_scenario()), ["simulation.duration_s"])


def test_robot_needs_exactly_one_source(write_scenario):
    data = small_scenario()
    data["robot"]["urdf"] = "x.urdf"
    assert "exactly one of 'model'" in _error(write_scenario(data))


def test_urdf_path_is_relative_to_the_scenario(write_scenario, tmp_path):
    from hmpc_cli.robots.catalog import builtin_urdf_path

    (tmp_path / "arm.urdf").write_text(builtin_urdf_path("rs007n").read_text())
    data = small_scenario()
    data["robot"] = {
        "urdf": "arm.urdf",
        "initial_q_rad": data["robot"]["initial_q_rad"],
        "acceleration_limits_rad_s2": [1, 1, 1, 1, 1, 1],
    }
    config = load_scenario(write_scenario(data))
    assert config.robot.urdf == str((tmp_path / "arm.urdf").resolve())


def test_wrong_solver_settings_name_the_file_key_and_setting():
    from hmpc_cli.qp import available_solvers

    path = CONFIGS / "payload.yaml"
    clarabel = "controllers.dynamic_mpc.solver=clarabel"
    config = load_scenario(path, [clarabel, "controllers.dynamic_mpc.solver_settings.iterative_refinement_enable=true"])
    assert config.controllers["dynamic_mpc"].solver_settings == {"iterative_refinement_enable": True}
    # solver: auto (riccati for the stage-wise form auto picks, daqp for the condensed form) checks the
    # settings against the solver it picks
    with pytest.raises(ConfigError, match="riccati has no setting iterative_refinement_enable"):
        load_scenario(path, ["controllers.dynamic_mpc.solver_settings.iterative_refinement_enable=true"])
    condensed = "controllers.dynamic_mpc.formulation=condensed"
    with pytest.raises(ConfigError, match="daqp rejects these settings"):
        load_scenario(path, [condensed, "controllers.dynamic_mpc.solver_settings.iterative_refinement_enable=true"])
    with pytest.raises(ConfigError) as err:
        load_scenario(path, [clarabel, "controllers.dynamic_mpc.solver_settings.refinement=true"])
    msg = str(err.value)
    assert "payload.yaml" in msg and "controllers.dynamic_mpc.solver_settings: clarabel" in msg and "refinement" in msg
    with pytest.raises(ConfigError, match="max_iter"):
        load_scenario(
            path,
            ["controllers.kinematic_mpc.solver=clarabel", "controllers.kinematic_mpc.solver_settings.max_iter=many"],
        )
    if "quadprog" in available_solvers():
        with pytest.raises(ConfigError, match="quadprog has no setting eps"):
            load_scenario(
                path, ["controllers.kinematic_mpc.solver=quadprog", "controllers.kinematic_mpc.solver_settings.eps=1"]
            )


def test_solver_auto_picks_by_formulation_and_records_the_choice():
    """auto: the stage-wise form with riccati at every horizon (issue 33: the fastest from N = 1, hmpc
    bench); a dense solver named alone takes its dense form."""
    path = CONFIGS / "payload.yaml"
    for horizon in (1, 10, 40):
        config = load_scenario(path, [f"controllers.dynamic_mpc.horizon={horizon}"])
        for name in ("dynamic_mpc", "kinematic_mpc"):
            assert (config.controllers[name].formulation, config.controllers[name].solver) == ("stagewise", "riccati")
    config = load_scenario(path, ["controllers.dynamic_mpc.formulation=condensed"])
    assert config.controllers["dynamic_mpc"].solver == "daqp"
    named = load_scenario(path, ["controllers.dynamic_mpc.solver=daqp", "controllers.kinematic_mpc.solver=daqp"])
    assert named.controllers["dynamic_mpc"].formulation == "condensed"
    assert named.controllers["kinematic_mpc"].formulation == "sparse"
    sparse = load_scenario(
        path, ["controllers.dynamic_mpc.formulation=sparse", "controllers.kinematic_mpc.solver=auto"]
    )
    assert sparse.controllers["dynamic_mpc"].solver == "clarabel"
    assert sparse.controllers["kinematic_mpc"].solver == "riccati"
    chosen = load_scenario(path, ["controllers.dynamic_mpc.solver=clarabel"])
    assert chosen.controllers["dynamic_mpc"].solver == "clarabel"
    assert to_plain(named)["controllers"]["dynamic_mpc"]["formulation"] == "condensed"  # what config.yaml records


def test_one_table_says_which_forms_each_mpc_has_and_which_solvers_take_them():
    """issue 32: config validation, auto, the controllers' FORMS, bench and the registry read one table."""
    from hmpc_cli.bench import FORMULATIONS as BENCH_FORMS
    from hmpc_cli.cli import SOLVER_CHOICES
    from hmpc_cli.config import DynamicMpcConfig, KinematicMpcConfig
    from hmpc_cli.controllers import dynamic_qp, kinematic_qp
    from hmpc_cli.formulations import AUTO, FORMULATIONS, SOLVERS
    from hmpc_cli.qp import SOLVERS as REGISTRY_SOLVERS

    assert set(FORMULATIONS["dynamic_mpc"]) == set(dynamic_qp.FORMS)
    assert set(FORMULATIONS["kinematic_mpc"]) == set(kinematic_qp.FORMS)
    assert SOLVER_CHOICES == REGISTRY_SOLVERS == SOLVERS
    assert set(BENCH_FORMS) == {f for forms in FORMULATIONS.values() for f in forms} | {"paper"}
    for cls in (KinematicMpcConfig, DynamicMpcConfig):
        kind = cls.model_fields["kind"].default
        for formulation, form in FORMULATIONS[kind].items():  # auto takes the form's auto solver
            assert cls(formulation=formulation).solver == form.auto
            for solver in SOLVERS:
                if solver in form.solvers:
                    cls(formulation=formulation, solver=solver)
                else:
                    with pytest.raises(ValueError):
                        cls(formulation=formulation, solver=solver)
        assert cls(horizon=AUTO[kind].stagewise_from).formulation == "stagewise"
        if AUTO[kind].stagewise_from > 1:
            assert cls(horizon=AUTO[kind].stagewise_from - 1).formulation == AUTO[kind].dense
        assert cls(solver=FORMULATIONS[kind][AUTO[kind].dense].auto).formulation == AUTO[kind].dense
