"""Reading a scenario file: ``load_scenario(path, overrides)`` — the YAML read strictly, the dotted
overrides applied, the schema (``hmpc_cli.config``) validated, then the checks that need the robot's
URDF (joint counts, problem sizes, run length) and the solvers' settings. Errors come out as one line
naming the file, the key and what was expected."""

from __future__ import annotations

import difflib
import math
import reprlib
from pathlib import Path
from typing import Any

from pydantic import BaseModel, ValidationError

from hmpc_cli import yamlio
from hmpc_cli.config import (
    CONTROLLER_KINDS,
    CONTROLLER_MODELS,
    MAX_STEPS,
    TASK_KINDS,
    TASK_MODELS,
    ScenarioConfig,
    resolve_delays,
)
from hmpc_cli.errors import ConfigError, SolverError
from hmpc_cli.overrides import apply_override, clip, override_text, parse_override  # noqa: F401 - re-exported


def _field_names_at(loc: tuple, data: Any) -> list[str]:
    """The valid keys of the model at ``loc`` (for 'did you mean' suggestions)."""
    model: Any = ScenarioConfig
    for part in loc[:-1]:
        if model == "tasks":  # part: the task's index; its kind picks the model
            tasks = data.get("tasks") if isinstance(data, dict) else None
            task = tasks[part] if isinstance(tasks, list) and isinstance(part, int) and part < len(tasks) else None
            model = TASK_MODELS.get(task.get("kind")) if isinstance(task, dict) else None
            if model is None:
                return []
            continue
        if isinstance(part, int):
            continue
        if model is ScenarioConfig and part == "tasks":
            model = "tasks"
            continue
        if model is ScenarioConfig and part == "controllers":
            model = "controllers"
            continue
        if model == "controllers":
            kind = (data.get("controllers", {}).get(part) or {}).get("kind", part)
            model = CONTROLLER_MODELS.get(kind)
            if model is None:
                return []
            continue
        if part in CONTROLLER_KINDS:
            continue
        field = model.model_fields.get(part) if isinstance(model, type) else None
        if field is None:
            return []
        model = _model_in(field.annotation)
        if model is None:
            return []
    return list(model.model_fields) if isinstance(model, type) else []


def _model_in(annotation: Any) -> Any:
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return annotation
    for arg in getattr(annotation, "__args__", ()) or ():
        found = _model_in(arg)
        if found is not None:
            return found
    return None


_SHORT = reprlib.Repr()  # (keyword arguments only from Python 3.12)
_SHORT.maxlevel, _SHORT.maxdict, _SHORT.maxlist, _SHORT.maxtuple = 2, 4, 6, 6
_SHORT.maxstring, _SHORT.maxother, _SHORT.maxlong = 60, 60, 40


def short_repr(value: Any) -> str:
    """A value as a message shows it: bounded however large the input (never the whole of it)."""
    return _SHORT.repr(value)


# the names pydantic gives the branches of a union type in an error's location: not keys of the file
_UNION_BRANCHES = {"bool", "int", "float", "str", "list", "dict", "constrained-float", "constrained-int",
                   "function-after", "function-before", "function-wrap", "function-plain", "nullable"}  # fmt: skip
_UNION_WORDS = {"bool": "true/false", "int": "a whole number", "float": "a number", "str": "text", "list": "a list",
                "constrained-float": "a number", "constrained-int": "a whole number", "dict": "a mapping"}  # fmt: skip


def _format_errors(exc: ValidationError, data: Any) -> str:
    msgs = []
    unions: dict[str, list[str]] = {}  # key -> the types its union would take (one message, not one per branch)
    for err in exc.errors():
        # a tagged union's tag (a controller's or a task's kind) in the location: not a key of the file
        loc = tuple(p for i, p in enumerate(err["loc"]) if not (i == 2 and err["loc"][0] in ("controllers", "tasks")))

        def _is_branch(part) -> bool:
            return str(part) in _UNION_BRANCHES or "[" in str(part)

        branch = str(loc[-1]) if loc and _is_branch(loc[-1]) else None  # the value itself is of no branch's type
        loc = tuple(p for p in loc if not _is_branch(p))
        key = ".".join(str(p) for p in loc) or "(top level)"
        kind = err["type"]
        if branch is not None and kind.endswith(("_type", "_parsing")):
            if key not in unions:
                unions[key] = []
                msgs.append((key, err.get("input")))
            unions[key].append(_UNION_WORDS.get(branch.split("[")[0], branch))
            continue
        if kind == "extra_forbidden":
            known = _field_names_at(loc, data)
            close = difflib.get_close_matches(str(loc[-1]), known, n=1)
            if close:
                hint = f"; did you mean '{close[0]}'?"
            else:
                hint = f"; expected one of {', '.join(known)}" if known else ""
            msgs.append(f"{key}: unknown key{hint}")
        elif kind == "missing":
            msgs.append(f"{key}: required key is missing")
        elif kind == "union_tag_invalid":
            tag = err.get("ctx", {}).get("tag")
            kinds = TASK_KINDS if loc and loc[0] == "tasks" else CONTROLLER_KINDS
            msgs.append(f"{key}.kind: '{tag}' is not one of {', '.join(kinds)}")
        elif kind == "union_tag_not_found":
            kinds = TASK_KINDS if loc and loc[0] == "tasks" else CONTROLLER_KINDS
            msgs.append(f"{key}.kind: required key is missing (one of {', '.join(kinds)})")
        else:
            value = err.get("input")
            shown = f" (got {short_repr(value)})" if not isinstance(value, (dict, list)) or len(value) <= 6 else ""
            msg = err["msg"]
            msg = msg[0].lower() + msg[1:] if msg else msg
            msg = msg.replace("input should be", "must be").replace("value error, ", "")
            msgs.append(f"{key}: {msg}{shown}")
    for i, msg in enumerate(msgs):
        if isinstance(msg, tuple):
            key, value = msg
            msgs[i] = f"{key}: must be {' or '.join(dict.fromkeys(unions[key]))} (got {short_repr(value)})"
    return msgs[0] if len(msgs) == 1 else msgs[0] + f" (and {len(msgs) - 1} more: " + "; ".join(msgs[1:]) + ")"


def _prepare_controllers(data: dict) -> None:
    ctrl = data.get("controllers")
    if isinstance(ctrl, dict):
        for name, settings in list(ctrl.items()):
            if settings is None:
                ctrl[name] = settings = {}
            if isinstance(settings, dict):
                settings.setdefault("kind", name)


def load_scenario(path: str | Path, overrides: list[str] | tuple[str, ...] = ()) -> ScenarioConfig:
    """Read, override and validate a scenario file. Raises ConfigError naming file, key and value."""
    path = Path(path)
    if not path.exists():
        raise ConfigError(f"{path}: no such file")
    if not path.is_file():
        raise ConfigError(f"{path}: not a file")
    try:
        size = path.stat().st_size
        if size > yamlio.MAX_TEXT_BYTES:
            raise ConfigError(
                f"{path}: {size / 1e6:.1f} MB; a scenario file is expected to be at most "
                f"{yamlio.MAX_TEXT_BYTES / 1e6:g} MB"
            )
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{path}: cannot be read ({exc})") from None
    try:
        data = yamlio.loads(text)
    except ConfigError as exc:
        raise ConfigError(f"{path}: {exc}") from None
    if data is None:
        raise ConfigError(f"{path}: the file is empty; expected a scenario mapping (name, robot, tasks, ...)")
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: expected a mapping of keys at the top level, got {type(data).__name__}")
    data.setdefault("name", path.stem)
    for text_override in overrides:
        try:
            key_path, value = parse_override(text_override)
            apply_override(data, key_path, value, text_override)
        except ConfigError as exc:
            raise ConfigError(f"{path}: {exc}") from None
    _prepare_controllers(data)
    try:
        config = ScenarioConfig.model_validate(data)
    except ValidationError as exc:
        raise ConfigError(f"{path}: {_format_errors(exc, data)}") from None
    urdf = config.robot.urdf
    if urdf is not None and not urdf.startswith("package://") and not Path(urdf).is_absolute():
        robot = config.robot.model_copy(update={"urdf": str((path.parent / config.robot.urdf).resolve())})
        config = config.model_copy(update={"robot": robot})
    if config.robot.package_dirs:
        dirs = [str((path.parent / d).resolve()) for d in config.robot.package_dirs]
        missing = [d for d, full in zip(config.robot.package_dirs, dirs) if not Path(full).is_dir()]
        if missing:
            raise ConfigError(f"{path}: robot.package_dirs: '{missing[0]}' is not a folder")
        robot = config.robot.model_copy(update={"package_dirs": dirs})
        config = config.model_copy(update={"robot": robot})
    check_joint_counts(config, path)
    check_solver_settings(config, path)
    check_extras(config, path)
    needs_impedance = [n for n, c in config.controllers.items() if c.kind == "dynamic_mpc"]
    if needs_impedance and config.joint_impedance is None:
        raise ConfigError(
            f"{path}: joint_impedance: required by the dynamic MPC '{needs_impedance[0]}' (kp, kd per joint)"
        )
    return resolve_delays(config)


def check_extras(config: ScenarioConfig, path: Path) -> None:
    """An engine or a controller whose library is an optional extra (simulation.engine: mujoco,
    crocoddyl_mpc) needs it installed: one line that names the extra, when the file is read."""
    import importlib.util

    if config.simulation.engine == "mujoco" and importlib.util.find_spec("mujoco") is None:
        from hmpc_cli.mujoco_simulator import MISSING as NO_MUJOCO

        raise ConfigError(f"{path}: {NO_MUJOCO}")
    for name, controller in config.controllers.items():
        if controller.kind == "crocoddyl_mpc" and importlib.util.find_spec("crocoddyl") is None:
            from hmpc_cli.controllers.crocoddyl_mpc import MISSING

            raise ConfigError(f"{path}: controllers.{name}: {MISSING}")


def check_solver_settings(config: ScenarioConfig, path: Path) -> None:
    """Every MPC's ``solver_settings`` must be ones its solver takes (tried on a small QP, once per
    load, not in the schema: a config built in code is not solved at)."""
    from hmpc_cli import qp

    for name, controller in config.controllers.items():
        settings = getattr(controller, "solver_settings", None)
        if not settings:
            continue
        try:
            qp.check_solver_settings(controller.solver, dict(settings))
        except SolverError as exc:
            raise ConfigError(f"{path}: controllers.{name}.solver_settings: {exc}") from None


def joint_count(config: ScenarioConfig) -> int:
    """The number of actuated joints of the scenario's robot, read from its URDF."""
    from hmpc_cli.robots.robot import count_actuated_joints, urdf_text

    return count_actuated_joints(urdf_text(config.robot), config.robot.locked_joints, config.robot.ee_frame)


def check_joint_counts(config: ScenarioConfig, path: Path) -> None:
    """Every per-joint list must have one value per joint of the robot."""
    try:
        n = joint_count(config)
    except Exception as exc:  # noqa: BLE001 - any failure to read the URDF is a config error here
        key = "" if str(exc).startswith("robot.") else "robot.urdf: "
        raise ConfigError(f"{path}: {key}{exc}") from None
    if n == 0:
        raise ConfigError(
            f"{path}: robot: no moving joint left (every revolute, continuous or prismatic joint of the URDF is "
            "in robot.locked_joints or mimics another)"
        )
    lists: dict[str, list | None] = {
        "robot.initial_q_rad": config.robot.initial_q_rad,
        "robot.posture_rad": config.robot.posture_rad,
        "robot.torque_limits_nm": config.robot.torque_limits_nm,
        "robot.velocity_limits_rad_s": config.robot.velocity_limits_rad_s,
        "robot.acceleration_limits_rad_s2": config.robot.acceleration_limits_rad_s2,
    }
    if config.robot.position_limits_rad is not None:
        lists["robot.position_limits_rad.lower"] = config.robot.position_limits_rad.lower
    if config.joint_impedance is not None:
        lists["joint_impedance.kp"] = config.joint_impedance.kp
        lists["joint_impedance.kd"] = config.joint_impedance.kd
    for i, wp in enumerate(config.trajectory.waypoints):
        lists[f"trajectory.waypoints.{i}.q_rad"] = wp.q_rad
    for i, task in enumerate(config.tasks):
        if task.kind == "posture":  # joint space: a gain (and a target) per joint
            lists[f"tasks.{i}.kp"], lists[f"tasks.{i}.kd"] = task.kp, task.kd
            lists[f"tasks.{i}.target_rad"] = task.target_rad
    plant = config.plant
    for key, value in (
        ("plant.damping_nm_s_rad", plant.damping_nm_s_rad),
        ("plant.friction_nm", plant.friction_nm),
        ("plant.sensor_noise.q_rad", plant.sensor_noise.q_rad),
        ("plant.sensor_noise.dq_rad_s", plant.sensor_noise.dq_rad_s),
        ("plant.sensor_noise.encoder_resolution_rad", plant.sensor_noise.encoder_resolution_rad),
    ):
        if isinstance(value, list):
            lists[key] = value
    for name, ctrl in config.controllers.items():
        for key, value in ctrl:  # every per-joint weight given as a list
            if isinstance(value, list) and key.endswith("_weight"):
                lists[f"controllers.{name}.{key}"] = value
    for key, values in lists.items():
        if values is not None and len(values) != n:
            raise ConfigError(f"{path}: {key}: has {len(values)} values, the robot has {n} joints")
    check_length(config, path)
    check_problem_sizes(config, path, n)


MAX_DENSE_QP_BYTES = 2e9
DENSE_SOLVERS = ("daqp", "quadprog")


def check_problem_sizes(config: ScenarioConfig, path: Path, n: int) -> None:
    """The MPCs whose QP is held as dense matrices (the condensed dynamic MPC; the kinematic MPC
    with a dense solver) need ~(nN)² doubles several times over: refused past 2 GB, with the remedy."""
    for name, ctrl in config.controllers.items():
        horizon = getattr(ctrl, "horizon", None)
        if horizon is None:
            continue
        size = n * horizon
        if ctrl.kind == "dynamic_mpc" and ctrl.formulation == "condensed":
            needed, remedy = 8 * 11 * size**2, "formulation: stagewise (or auto)"
        elif ctrl.kind == "kinematic_mpc" and ctrl.solver in DENSE_SOLVERS:
            needed, remedy = 8 * 4 * size**2, "formulation: stagewise (or auto), or solver: clarabel"
        else:
            continue
        if needed > MAX_DENSE_QP_BYTES:
            raise ConfigError(
                f"{path}: controllers.{name}.horizon: {horizon} on {n} joints needs ~{needed / 1e9:.1f} GB of dense "
                f"QP data; at most {MAX_DENSE_QP_BYTES / 1e9:g} GB (a shorter horizon, or {remedy})"
            )


def simulated_duration(config: ScenarioConfig) -> float:
    """Seconds one rollout simulates: ``simulation.duration_s``, else the trajectory's own (summed in
    the order the path's moves are laid out, ``PosePath.from_poses``, so the two agree to the bit)."""
    if config.simulation.duration_s is not None:
        return config.simulation.duration_s
    t = config.trajectory.start_dwell_s
    for w in config.trajectory.waypoints:
        t += w.duration_s + w.dwell_s
    return t


def simulated_steps(config: ScenarioConfig) -> int:
    """Ticks one rollout simulates (at least one)."""
    return max(1, int(round(simulated_duration(config) / config.simulation.dt_s)))


def check_length(config: ScenarioConfig, path: Path) -> None:
    """At least one tick, at most ``MAX_STEPS``: the simulated time against the tick."""
    dt = config.simulation.dt_s
    duration = simulated_duration(config)
    if config.simulation.duration_s is not None:
        key = "simulation.duration_s"
    else:
        key = "trajectory (its waypoints' duration_s and dwell_s: simulation.duration_s is not set)"
    if not math.isfinite(duration):
        raise ConfigError(f"{path}: {key}: must be finite")
    if duration < dt * (1 - 1e-9):
        raise ConfigError(f"{path}: {key}: {duration:g} s is shorter than one tick (simulation.dt_s = {dt:g} s)")
    steps = duration / dt
    if steps > MAX_STEPS:
        raise ConfigError(
            f"{path}: {key}: {duration:g} s at simulation.dt_s = {dt:g} s is {steps:.3g} ticks; "
            f"expected at most {MAX_STEPS} (split the study, or a longer dt_s)"
        )


def select_controllers(config: ScenarioConfig, chosen: list[str] | None, path: str | Path) -> list[str]:
    """The controllers to run: those of ``--controller`` (in order, once each), else all of the file."""
    available = list(config.controllers)
    if not chosen:
        return available
    unknown = [c for c in chosen if c not in config.controllers]
    if unknown:
        close = difflib.get_close_matches(unknown[0], available, n=1)
        hint = f"; did you mean '{close[0]}'?" if close else ""
        raise ConfigError(
            f"{path}: --controller: '{unknown[0]}' is not a controller of this scenario "
            f"(available: {', '.join(available)}){hint}"
        )
    return list(dict.fromkeys(chosen))
