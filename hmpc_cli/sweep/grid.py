"""A sweep's grid: axes parsed and expanded into points, points into jobs (each distinct simulation
once), and the sweep's definition as ``sweep.yaml`` keeps it."""

from __future__ import annotations

import hashlib
import itertools
import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from hmpc_cli import yamlio
from hmpc_cli.errors import ConfigError
from hmpc_cli.overrides import MAX_AXIS_VALUES, is_axis, parse_values  # noqa: F401 - re-exported

MAX_POINTS_WITHOUT_CONFIRMATION = 100
MAX_POINTS = 100_000
MAX_RUN_NAME = 100  # characters of a point's folder name (then shortened, with a hash of the rest)


@dataclass
class SweepDefinition:
    config: str  # absolute path of the scenario file
    overrides: list[str]  # applied to every run
    axes: dict[str, list[Any]]  # in order
    zip: bool = False
    controllers: list[str] = field(default_factory=list)
    fingerprint: str | None = None  # of every point's resolved runs (``fingerprint``): a resume checks it
    plots: bool = True  # each point's PNGs and snapshots (the sweep's own plots are always written)

    def count(self) -> int:
        """The number of points, without listing them."""
        lengths = [len(v) for v in self.axes.values()]
        if not lengths:
            return 1
        if self.zip:
            return lengths[0] if len(set(lengths)) == 1 else 0
        return math.prod(lengths)

    def points(self) -> list[dict[str, Any]]:
        keys = list(self.axes)
        if not keys:
            return [{}]
        if self.zip:
            lengths = {len(v) for v in self.axes.values()}
            if len(lengths) != 1:
                raise ConfigError(f"--zip: the axes have different lengths {sorted(lengths)}")
            return [dict(zip(keys, values)) for values in zip(*self.axes.values())]
        return [dict(zip(keys, values)) for values in itertools.product(*self.axes.values())]

    def _fields(self) -> dict:
        return {
            "config": self.config,
            "overrides": self.overrides,
            "axes": self.axes,
            "zip": self.zip,
            "controllers": self.controllers,
            "fingerprint": self.fingerprint,
            "plots": self.plots,
        }

    @staticmethod
    def _checksum(fields: dict) -> str:
        import hashlib

        return hashlib.sha256(yamlio.dumps(fields).encode()).hexdigest()[:16]

    def dump(self) -> str:
        """The definition, with a checksum of itself: a resume tells an edited ``sweep.yaml`` from a
        changed scenario (both read "the scenario changed" before issue 30)."""
        fields = self._fields()
        return yamlio.dumps({**fields, "checksum": self._checksum(fields)})

    @classmethod
    def load(cls, path: Path) -> SweepDefinition:
        if not path.is_file():
            raise ConfigError(f"{path}: no sweep definition here (expected a sweep directory from hmpc sweep)")
        try:
            data = yamlio.loads(path.read_text())
        except (ConfigError, OSError, UnicodeDecodeError) as exc:
            raise ConfigError(f"{path}: not a valid sweep definition ({exc})") from None
        try:
            definition = cls(
                str(data["config"]),
                list(data["overrides"]),
                dict(data["axes"]),
                bool(data["zip"]),
                list(data["controllers"]),
                data.get("fingerprint"),
                bool(data.get("plots", True)),
            )
        except (KeyError, TypeError, AttributeError) as exc:
            raise ConfigError(f"{path}: not a valid sweep definition ({exc})") from None
        written = data.get("checksum")  # absent in the sweeps of earlier versions
        if written is not None and written != cls._checksum(definition._fields()):
            raise ConfigError(
                f"{path}: edited since the sweep started (its checksum does not match); restore it or start a new sweep"
            )
        return definition


def definition_from_args(
    config_path: Path, args: list[str], horizon: str | None, zip_axes: bool, chosen, given: dict | None = None
) -> SweepDefinition:
    """The sweep the command line asks for (``given``: axes already as lists of values, the API's).
    Refused: no axis, an axis given twice, a key that is both an axis and a fixed override, and an
    MPC's horizon set both by ``--horizon`` and by key."""
    axes: dict[str, list[Any]] = {}
    for key, values in (given or {}).items():
        if isinstance(values, (str, bytes)) or not isinstance(values, (list, tuple)) or not values:
            raise ConfigError(f"hmpc sweep: axis '{key}': expected a non-empty list of values, got {values!r}")
        axes[str(key)] = list(values)
    overrides: list[str] = []
    fixed: set[str] = set()
    if horizon is not None:
        if "horizon" in axes:
            raise ConfigError("hmpc sweep: the axis 'horizon' is given twice")
        axes["horizon"] = parse_values("--horizon", horizon)
    for text in args:
        if is_axis(text):
            key, spec = (part.strip() for part in text.split("=", 1))
            if key in axes:
                raise ConfigError(
                    f"hmpc sweep: the axis '{key}' is given twice (one axis per key: a,b,c lists them all)"
                )
            axes[key] = parse_values(key, spec)
        elif "=" in text:
            key = text.split("=", 1)[0].strip()
            if key in fixed:
                raise ConfigError(f"hmpc sweep: the override '{key}' is given twice")
            fixed.add(key)
            overrides.append(text)
        else:
            raise ConfigError(f"hmpc sweep: '{text}' is neither an axis (key=a..b, key=a,b) nor an override")
    if not axes:
        raise ConfigError("hmpc sweep: no axis given (e.g. --horizon 1..20 or payload.mass_kg=4,8,12)")
    for key in fixed & set(axes):
        raise ConfigError(f"hmpc sweep: '{key}' is both an axis and a fixed override; give one or the other")
    if "horizon" in axes:
        for key in [*axes, *fixed]:
            if re.fullmatch(r"controllers\.[^.]+\.horizon", key):
                raise ConfigError(f"hmpc sweep: '{key}' and --horizon both set that horizon; give one or the other")
    if zip_axes and len({len(v) for v in axes.values()}) > 1:
        lengths = ", ".join(f"{k}: {len(v)}" for k, v in axes.items())
        raise ConfigError(f"hmpc sweep: --zip needs axes of one length (got {lengths})")
    return SweepDefinition(str(Path(config_path).resolve()), overrides, axes, zip_axes, list(chosen or []))


def run_name(point: dict[str, Any]) -> str:
    """A point's folder name: its axis values, file-safe; a long one shortened with a hash."""
    if not point:
        return "base"
    parts = [f"{key}-{value}" for key, value in point.items()]
    name = re.sub(r"[^A-Za-z0-9_.,-]+", "", "_".join(parts)).lstrip(".-") or "point"
    if len(name) > MAX_RUN_NAME:
        digest = hashlib.sha256(yamlio.dumps(point).encode()).hexdigest()[:12]
        name = f"{name[: MAX_RUN_NAME - 13]}_{digest}"
    return name


def point_overrides(definition: SweepDefinition, point: dict[str, Any], horizon_controllers: list[str]) -> list[str]:
    from hmpc_cli.overrides import override_text

    out = list(definition.overrides)
    for key, value in point.items():
        if key == "horizon":
            out += [f"controllers.{name}.horizon={value}" for name in horizon_controllers]
        else:
            out.append(override_text(key, value))
    return out


def horizon_controllers(config, names: list[str]) -> list[str]:
    return [n for n in names if "horizon" in type(config.controllers[n]).model_fields]


@dataclass
class Job:
    name: str
    point: dict[str, Any]
    overrides: list[str]
    units: dict[str, str] = field(default_factory=dict)  # controller -> the key of its simulation
    plots: bool = True
    costs: dict[str, float] = field(default_factory=dict)  # controller -> its simulation's rough cost (order)


def unit_key(config, name: str, robot_text: str = "") -> str:
    """What controller ``name``'s run depends on: its own section of the resolved scenario and
    everything outside ``controllers`` (a run reads no other controller's settings), with the
    package version and the robot's description (``robot_text``). Points that agree on it share one
    simulation (e.g. OSC in a horizon sweep)."""
    from hmpc_cli import __version__
    from hmpc_cli.config import to_plain

    plain = to_plain(config)
    plain["controllers"] = {name: plain["controllers"][name]}
    plain.pop("name", None)
    robot = hashlib.sha256(robot_text.encode()).hexdigest()
    text = yamlio.dumps({"hmpc_cli": __version__, "robot": robot, "config": plain})
    return hashlib.sha256(text.encode()).hexdigest()[:24]


def plan_jobs(definition: SweepDefinition) -> tuple[Any, list[str], list[Job]]:
    """Validate the sweep (every point's config loads) and list its jobs."""
    from hmpc_cli.scenario import load_scenario, select_controllers
    from hmpc_cli.workers import cost

    base = load_scenario(definition.config, definition.overrides)
    names = select_controllers(base, definition.controllers, definition.config)
    with_horizon = horizon_controllers(base, names)
    if "horizon" in definition.axes and not with_horizon:
        raise ConfigError(f"{definition.config}: --horizon: none of {', '.join(names)} has a horizon")
    jobs = []
    robot_texts: dict = {}
    for point in definition.points():
        overrides = point_overrides(definition, point, with_horizon)
        config = load_scenario(definition.config, overrides)  # refuse a bad point before anything runs
        robot_key = config.robot.model_dump_json()
        if robot_key not in robot_texts:
            robot_texts[robot_key] = _robot_text(config)
        robot_text = robot_texts[robot_key]
        units = {name: unit_key(config, name, robot_text) for name in names}
        costs = {name: cost(config, name) for name in names}
        jobs.append(Job(run_name(point), point, overrides, units, definition.plots, costs))
    if len({j.name for j in jobs}) != len(jobs):
        raise ConfigError("the sweep has repeated points")
    return base, names, jobs


def _robot_text(config) -> str:
    from hmpc_cli.robots.robot import urdf_text

    try:
        return urdf_text(config.robot)
    except Exception:  # noqa: BLE001 - load_scenario has read it already; a key without it is still a key
        return ""


def fingerprint(jobs: list[Job]) -> str:
    """One hash of every point and the resolved runs it holds: a changed scenario or URDF changes it."""
    text = yamlio.dumps([[job.name, job.units] for job in jobs])
    return hashlib.sha256(text.encode()).hexdigest()[:24]
