import pytest

from hmpc_cli.errors import ConfigError
from hmpc_cli.sweep import SweepDefinition, is_axis, parse_values, run_name


@pytest.mark.parametrize(
    ("spec", "values"),
    [
        ("1..5", [1, 2, 3, 4, 5]),
        ("3..3", [3]),
        ("0..10:5", [0, 5, 10]),
        ("0..9:5", [0, 5]),
        ("0.5..1.5:0.5", [0.5, 1.0, 1.5]),
        ("1e-3..3e-3:1e-3", [0.001, 0.002, 0.003]),
        ("4,8,12", [4, 8, 12]),
        ("0.1, 0.2", [0.1, 0.2]),
        ("clarabel,daqp", ["clarabel", "daqp"]),
        ("true,false", [True, False]),
    ],
)
def test_ranges_and_lists(spec, values):
    assert (
        parse_values("k", spec) == pytest.approx(values)
        if all(isinstance(v, float) for v in values)
        else parse_values("k", spec) == values
    )


@pytest.mark.parametrize(
    ("spec", "message"),
    [
        ("20..1", "is empty"),
        ("a..b", "not a range of numbers"),
        ("1..5:0", "must be positive"),
        ("1..5:-1", "must be positive"),
        ("0.5..2", "needs a step"),
        ("1..100000000", "at most"),
        ("fast", "neither a range"),
    ],
)
def test_bad_ranges_are_refused(spec, message):
    with pytest.raises(ConfigError, match=message):
        parse_values("payload.mass_kg", spec)


def test_axes_and_plain_overrides_are_told_apart():
    assert is_axis("payload.mass_kg=4,8") and is_axis("x=1..3") and is_axis("x=a..b")
    assert not is_axis("simulation.duration_s=5") and not is_axis("tasks.0.kp=[1, 2, 3]")


def test_grid_and_zip():
    d = SweepDefinition("c.yaml", [], {"horizon": [1, 2], "payload.mass_kg": [4, 8, 12]})
    points = d.points()
    assert len(points) == 6 and points[0] == {"horizon": 1, "payload.mass_kg": 4}
    assert points[-1] == {"horizon": 2, "payload.mass_kg": 12}
    z = SweepDefinition("c.yaml", [], {"horizon": [1, 2, 3], "payload.mass_kg": [4, 8, 12]}, zip=True)
    assert z.points() == [
        {"horizon": 1, "payload.mass_kg": 4},
        {"horizon": 2, "payload.mass_kg": 8},
        {"horizon": 3, "payload.mass_kg": 12},
    ]
    with pytest.raises(ConfigError, match="different lengths"):
        SweepDefinition("c.yaml", [], {"a": [1, 2], "b": [1]}, zip=True).points()
    assert run_name({"horizon": 10, "payload.mass_kg": 8.5}) == "horizon-10_payload.mass_kg-8.5"


def test_definition_round_trips(tmp_path):
    d = SweepDefinition("/x/c.yaml", ["simulation.duration_s=1"], {"horizon": [1, 2]}, False, ["osc"])
    (tmp_path / "sweep.yaml").write_text(d.dump())
    assert SweepDefinition.load(tmp_path / "sweep.yaml") == d
