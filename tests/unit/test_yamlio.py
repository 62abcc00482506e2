import pytest

from hmpc_cli import yamlio
from hmpc_cli.errors import ConfigError


def test_scientific_notation_is_a_number():
    data = yamlio.loads("a: 1e-3\nb: 2E+2\nc: -1.5e-4\nd: 1.0\ne: '1e-3'\nf: 10")
    assert data == {"a": 1e-3, "b": 200.0, "c": -1.5e-4, "d": 1.0, "e": "1e-3", "f": 10}
    assert isinstance(data["a"], float)


def test_duplicate_key_is_refused_with_its_line():
    with pytest.raises(ConfigError, match=r"line 3: duplicate key 'a'"):
        yamlio.loads("a: 1\nb: 2\na: 3\n")


def test_nested_duplicate_key_is_refused():
    with pytest.raises(ConfigError, match="duplicate key 'x'"):
        yamlio.loads("top:\n  x: 1\n  x: 2\n")


def test_garbage_is_a_config_error():
    with pytest.raises(ConfigError, match="not valid YAML"):
        yamlio.loads("a: [1, 2\nb: }")
