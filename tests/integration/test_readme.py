"""The README's two fresh-machine commands and CI's command stay in step."""

from tests.conftest import REPO

MAIN = "pip install -c constraints.txt -e . && hmpc run configs/payload.yaml"
TESTS = 'pip install -c constraints.txt -e ".[dev]" && python -m pytest -n auto'


def test_readme_shows_the_two_commands():
    readme = (REPO / "README.md").read_text()
    assert MAIN in readme
    assert TESTS in readme


def test_ci_runs_the_readme_test_command():
    lines = (REPO / ".ci" / "run").read_text().splitlines()
    assert TESTS in lines


def test_the_keys_table_names_every_schema_key_and_no_other():
    """issue 32: the README's keys table cannot drift from the schema: every field of each section's
    models is named in its row, and every name in a row's code spans is a field, a value one of them
    takes (a Literal's), or a controller or task kind."""
    import re
    import typing
    from pathlib import Path

    from hmpc_cli import config as schema

    readme = (Path(__file__).resolve().parents[2] / "README.md").read_text()
    table = readme[readme.index("| section | keys |") : readme.index("The resolved `config.yaml`")]
    rows = {}
    for line in table.splitlines()[2:]:
        cells = line.split("|")
        if len(cells) >= 3:
            rows[cells[1].strip()] = cells[2]
    sections = {
        "`robot`": [schema.RobotConfig, schema.PositionLimits],
        "`payload`": [schema.PayloadConfig],
        "`tasks`": list(schema.TASK_MODELS.values()),
        "`joint_impedance`": [schema.JointImpedanceConfig],
        "`position_loop`": [schema.PositionLoopConfig],
        "`simulation`": [schema.SimulationConfig],
        "`plant`": [schema.PlantConfig, schema.SensorNoiseConfig],
        "`trajectory`": [schema.TrajectoryConfig, schema.WaypointConfig],
        "`controllers`": [*schema.CONTROLLER_MODELS.values(), schema.ObserverConfig],
    }

    def literals(annotation) -> set[str]:
        if typing.get_origin(annotation) is typing.Literal:
            return {str(a) for a in typing.get_args(annotation)}
        return (
            set().union(*[literals(a) for a in typing.get_args(annotation)]) if typing.get_args(annotation) else set()
        )

    kinds = set(schema.CONTROLLER_KINDS) | set(schema.TASK_KINDS)
    every = {f for models in sections.values() for m in models for f in m.model_fields} | set(
        schema.ScenarioConfig.model_fields
    )
    dotted = re.compile(r"[a-z_][a-z0-9_]*(?:\.[a-z0-9_]+)+")
    for section, models in sections.items():
        paths = re.compile(r"[\w.-]*/[\w./-]*|[\w-]+\.(?:yaml|py|md|csv|png|urdf)\b")  # files, not keys
        spans = [paths.sub("", span) for span in re.findall(r"`([^`]+)`", rows[section])]
        for path in (p for span in spans for p in dotted.findall(span)):  # a key of another section
            assert set(path.split(".")) <= every | kinds, f"{section}: '{path}' is not a key of the schema"
        named = {w for span in spans for w in re.findall(r"[a-z_][a-z0-9_]*", dotted.sub("", span))}
        fields = {f for m in models for f in m.model_fields}
        values = {v for m in models for f in m.model_fields.values() for v in literals(f.annotation)}
        assert not fields - named, f"{section}: not in the README's keys table: {sorted(fields - named)}"
        unknown = (
            named
            - fields
            - values
            - kinds
            - {"true", "false", "null", "none", "package", "results", "name", "joint", "transmission", "_"}
        )
        assert not unknown, f"{section}: the README names keys the schema does not have: {sorted(unknown)}"
