"""Dotted overrides and value specs, the command line's two small languages.

- ``parse_override("a.b.c=value")`` -> (["a", "b", "c"], the value read as YAML); ``apply_override``
  sets it in the scenario's data (list items by index); ``override_text`` writes one back.
- ``parse_values(key, spec)``: an axis of a sweep or of ``hmpc bench --horizon``: ``a..b``
  (integers, both ends included), ``a..b:step`` (both ends included when the step lands on b) or
  ``a,b,c`` (a list, any YAML values); ``is_axis`` tells ``key=SPEC`` from a plain override.
"""

from __future__ import annotations

import math
import re
from typing import Any

from hmpc_cli import yamlio
from hmpc_cli.errors import ConfigError

MAX_AXIS_VALUES = 10_000


def clip(text: str, limit: int = 80) -> str:
    """Text as a message quotes it: the start of it, however long."""
    return text if len(text) <= limit else text[: limit - 3] + "..."


def parse_override(text: str) -> tuple[list[str], Any]:
    """``a.b.c=value`` -> (['a', 'b', 'c'], parsed value); the value is read as YAML."""
    if "=" not in text:
        raise ConfigError(f"override '{clip(text)}': expected KEY=VALUE, e.g. simulation.duration_s=5")
    key, raw = text.split("=", 1)
    path = key.strip().split(".")
    if not all(path):
        raise ConfigError(f"override '{clip(text)}': the key '{key}' has an empty part")
    try:
        value = yamlio.loads(raw) if raw.strip() else None
    except ConfigError as exc:
        raise ConfigError(f"override '{clip(text)}': {exc}") from None
    return path, value


def override_text(key: str, value: Any) -> str:
    """``key=value`` as the command line writes it, ``value`` any YAML value (a list, a mapping)."""
    return f"{key}={yamlio.dumps(value).strip().removesuffix('...').strip()}"


def apply_override(data: dict, path: list[str], value: Any, text: str) -> None:
    node: Any = data
    for depth, part in enumerate(path[:-1]):
        if isinstance(node, list):
            node = _list_item(node, part, path[: depth + 1], text)
            continue
        if part not in node or node[part] is None:
            node[part] = {}
        elif not isinstance(node[part], (dict, list)):
            raise ConfigError(f"override '{clip(text)}': '{'.'.join(path[: depth + 1])}' is a value, not a section")
        node = node[part]
    last = path[-1]
    if isinstance(node, list):
        index = int(last) if last.isdigit() else None
        if index is None or index >= len(node):
            raise ConfigError(f"override '{clip(text)}': '{'.'.join(path)}' needs an index below {len(node)}")
        node[index] = value
    else:
        node[last] = value


def _list_item(node: list, part: str, where: list[str], text: str) -> Any:
    if not part.isdigit() or int(part) >= len(node):
        raise ConfigError(f"override '{clip(text)}': '{'.'.join(where)}' needs an index below {len(node)}")
    return node[int(part)]


_RANGE = re.compile(r"^\s*(?P<a>[-+0-9.eE]+)\s*\.\.\s*(?P<b>[-+0-9.eE]+)\s*(?::\s*(?P<step>[-+0-9.eE]+)\s*)?$")


def parse_values(key: str, spec: str) -> list[Any]:
    """The values of one axis (see the module docstring); ConfigError on an empty or absurd range."""
    match = _RANGE.match(spec)
    if match:
        a, b, step = match.group("a"), match.group("b"), match.group("step")
        try:
            numbers = [yamlio.loads(x) for x in (a, b) + ((step,) if step else ())]
        except ConfigError:
            numbers = [None]
        if not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in numbers):
            raise ConfigError(f"axis {key}: '{spec}' is not a range of numbers (expected a..b or a..b:step)")
        start, stop = numbers[0], numbers[1]
        if step is None:
            if not (isinstance(start, int) and isinstance(stop, int)):
                raise ConfigError(f"axis {key}: '{spec}' needs a step for non-integer ends (a..b:step)")
            increment: float = 1
        else:
            increment = numbers[2]
        if increment <= 0 or not math.isfinite(increment):
            raise ConfigError(f"axis {key}: the step of '{spec}' must be positive")
        if stop < start:
            raise ConfigError(f"axis {key}: '{spec}' is empty (the end {stop} is below the start {start})")
        count = int(math.floor((stop - start) / increment + 1e-9)) + 1
        if count > MAX_AXIS_VALUES:
            raise ConfigError(f"axis {key}: '{spec}' has {count} values (at most {MAX_AXIS_VALUES})")
        if all(isinstance(x, int) for x in numbers):
            return [start + k * int(increment) for k in range(count)]
        return [round(start + k * increment, 12) for k in range(count)]
    if "," in spec:
        parts = spec.split(",")
        if any(not part.strip() for part in parts):  # "1,,3" is a typo, not [1, 3]
            raise ConfigError(f"axis {key}: '{spec}' has an empty value (between or after its commas)")
        return [yamlio.loads(part) for part in parts]
    if ".." in spec:
        raise ConfigError(f"axis {key}: '{spec}' is not a range of numbers (expected a..b or a..b:step)")
    raise ConfigError(f"axis {key}: '{spec}' is neither a range (a..b, a..b:step) nor a list (a,b,c)")


def is_axis(text: str) -> bool:
    """``key=a..b`` or ``key=a,b`` (an axis) rather than a plain ``key=value`` override."""
    if "=" not in text:
        return False
    spec = text.split("=", 1)[1]
    return ".." in spec or ("," in spec and not spec.strip().startswith(("[", "{")))


def split_names(values: list[str] | None, option: str) -> list[str] | None:
    """``-c a,b -c c`` → [a, b, c]: every list option takes commas, repeats, or both (None: none
    given). An empty name (``-c ''``, ``-c a,``) is refused: it would otherwise mean "all"."""
    if not values:
        return None
    parts = [part.strip() for value in values for part in value.split(",")]
    if any(not part for part in parts):
        raise ConfigError(f"{option}: an empty name in {', '.join(repr(v) for v in values)}")
    return parts
