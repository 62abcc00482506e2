"""A strict YAML loader: duplicate keys are errors and ``1e-3`` is a number.

PyYAML follows YAML 1.1, where a float needs a dot (``1e-3`` would be the *string* "1e-3") and a
repeated key silently overwrites the first. Both are traps in a scenario file, so this loader fixes
them. It also bounds what a text may cost: at most ``MAX_TEXT_BYTES``, ``MAX_ALIASES`` aliases,
``MAX_DEPTH`` levels of nesting, and ``MAX_NODES`` values once aliases are expanded (an alias "bomb"
of a few hundred bytes would expand to billions). ``dump`` writes the resolved configuration back in
the same dialect.
"""

from __future__ import annotations

import re
from typing import Any

import yaml

from hmpc_cli.errors import ConfigError

_FLOAT = re.compile(
    r"""^(?:[-+]?(?:[0-9][0-9_]*)\.[0-9_]*(?:[eE][-+]?[0-9]+)?
    |[-+]?(?:[0-9][0-9_]*)(?:[eE][-+]?[0-9]+)
    |\.[0-9_]+(?:[eE][-+]?[0-9]+)?
    |[-+]?\.(?:inf|Inf|INF)
    |\.(?:nan|NaN|NAN))$""",
    re.X,
)


MAX_TEXT_BYTES = 1_000_000  # a scenario file is a few kB; the largest sensible one (long waypoint lists) ~100 kB
MAX_ALIASES = 1_000
MAX_NODES = 200_000
MAX_DEPTH = 50  # nesting levels; a scenario needs 5 (PyYAML composes recursively: 500 levels overflowed the stack)


class StrictLoader(yaml.SafeLoader):
    """SafeLoader that rejects duplicate keys, reads scientific notation as float and counts aliases."""

    def compose_node(self, parent, index):  # noqa: ANN001 - PyYAML's signature
        if self.check_event(yaml.events.AliasEvent):
            self.aliases_seen = getattr(self, "aliases_seen", 0) + 1
            if self.aliases_seen > MAX_ALIASES:
                mark = self.peek_event().start_mark
                raise ConfigError(f"line {mark.line + 1}: more than {MAX_ALIASES} aliases (*name)")
        self.depth = getattr(self, "depth", 0) + 1
        try:
            if self.depth > MAX_DEPTH:
                mark = self.peek_event().start_mark
                raise ConfigError(f"line {mark.line + 1}: nested more than {MAX_DEPTH} levels deep")
            return super().compose_node(parent, index)
        finally:
            self.depth -= 1


def _construct_mapping(loader: StrictLoader, node: yaml.MappingNode, deep: bool = False) -> dict:
    loader.flatten_mapping(node)
    mapping: dict[Any, Any] = {}
    for key_node, value_node in node.value:
        key = loader.construct_object(key_node, deep=deep)
        if key in mapping:
            line = key_node.start_mark.line + 1
            raise ConfigError(f"line {line}: duplicate key '{key}'")
        mapping[key] = loader.construct_object(value_node, deep=deep)
    return mapping


StrictLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _construct_mapping)
# Replace the YAML 1.1 float resolver with one that also accepts 1e-3 and 1E+5.
StrictLoader.yaml_implicit_resolvers = {
    k: [(tag, rx) for tag, rx in v if tag != "tag:yaml.org,2002:float"]
    for k, v in yaml.SafeLoader.yaml_implicit_resolvers.items()
}
StrictLoader.add_implicit_resolver("tag:yaml.org,2002:float", _FLOAT, list("-+0123456789."))


def expanded_size(data: Any, limit: int = MAX_NODES) -> int:
    """The number of values in ``data`` with every shared (aliased) part counted each time it is
    used, counted up to ``limit`` + 1 at most (so the count itself stays cheap)."""
    count, stack = 0, [data]
    while stack and count <= limit:
        node = stack.pop()
        count += 1
        if isinstance(node, dict):
            stack.extend(node.keys())
            stack.extend(node.values())
        elif isinstance(node, list):
            stack.extend(node)
    return count


def loads(text: str) -> Any:
    """Parse YAML text strictly; raises ConfigError (without a file name) on any problem."""
    if len(text) > MAX_TEXT_BYTES:
        raise ConfigError(f"{len(text)} characters; expected at most {MAX_TEXT_BYTES}")
    try:
        data = yaml.load(text, Loader=StrictLoader)  # noqa: S506 - StrictLoader derives from SafeLoader
        if expanded_size(data) > MAX_NODES:
            raise ConfigError(f"more than {MAX_NODES} values once its aliases are expanded")
        return data
    except ConfigError:
        raise
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f"line {mark.line + 1}, column {mark.column + 1}: " if mark is not None else ""
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise ConfigError(f"{where}not valid YAML ({problem})") from None


def dumps(data: Any) -> str:
    return yaml.safe_dump(data, sort_keys=False, default_flow_style=None, width=100)
