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
