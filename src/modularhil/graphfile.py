"""The module-graph file format (JSON or YAML).

A user describes their robot's architecture in a file::

    {"expert_confidence": 1.0,
     "modules": [{"name": "food_type", "parents": ["state"], "gate": "AND",
                  "confidence": 0.9, "query_cost": 0.32}, ...]}

Top-level keys: ``modules`` (required, a non-empty list), ``expert_confidence``
(default 1.0), ``observations`` (what an answer reveals: ``changed-only``, the
default, or ``answers-reveal-inputs``; see :data:`~modularhil.graph.OBSERVATION_MODELS`),
``name``, ``description``. Module keys: ``name``, ``parents``
(``"state"`` for the state input), ``confidence`` and ``query_cost`` (required),
``gate`` (``AND`` or ``OR``, default ``AND``), ``expert_confidence`` (default: the
graph's), ``description``. Anything else is an error, so typos do not pass silently.
Every error is a :class:`~modularhil.graph.GraphError` whose message names the module.

Every field's type is checked before anything is converted: names, gates and
descriptions are strings, parents a name or a list of names, confidences and query
costs finite numbers (confidences in [0, 1], costs >= 0). A file is read only up to
:data:`MAX_FILE_BYTES`, nested at most :data:`MAX_DEPTH` levels (a graph file needs
five), and YAML aliases may expand it to at most :data:`MAX_VALUES` values, so a
hostile file (deep nesting, an alias bomb) is refused after bounded work.
"""

from __future__ import annotations

import functools
import json
import math
from pathlib import Path
from typing import Any

from modularhil.graph import OBSERVATION_MODELS, Gate, GraphError, Module, ModuleGraph

MAX_FILE_BYTES = 4 * 1024 * 1024
"""Largest graph file read (a 100-module file is about 20 KB)."""

MAX_DEPTH = 32
"""Deepest nesting of lists and objects (a graph file needs five levels)."""

MAX_NAME = 256
"""Longest module name (names appear in every error message and table)."""

MAX_VALUES = 1_000_000
"""Most values (scalars, lists, objects) a YAML file may hold with its aliases
expanded: a "billion laughs" file of a few hundred bytes expands to 10^9."""

_TOP_KEYS = {"modules", "expert_confidence", "observations", "name", "description"}
_MODULE_KEYS = {
    "name",
    "parents",
    "gate",
    "confidence",
    "query_cost",
    "expert_confidence",
    "description",
}
_REQUIRED = ("name", "parents", "confidence", "query_cost")


def _show(value: Any, limit: int = 40) -> str:
    """A short, safe description of a value for an error message (never the repr of
    a huge or deeply nested value)."""
    if value is None or isinstance(value, bool | int | float):
        return repr(value)
    if isinstance(value, str):
        text = repr(value)
        return text if len(text) <= limit else text[: limit - 4] + "...'"
    if isinstance(value, list):
        return f"a list of {len(value)}"
    if isinstance(value, dict):
        return f"an object with {len(value)} keys"
    return f"a {type(value).__name__}"


def _unknown_key(keys: Any, allowed: set[str]) -> Any:
    """The first key not in ``allowed`` (keys of any type, in a stable order), or None."""
    unknown = [k for k in keys if not (isinstance(k, str) and k in allowed)]
    return min(unknown, key=lambda k: (type(k).__name__, str(k))) if unknown else None


def _number(value: Any, what: str, where: str, unit: bool) -> float:
    """A finite number (in [0, 1] when ``unit``; >= 0 otherwise), checked before use."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise GraphError(f"{where}{what} must be a number, got {_show(value)}")
    try:
        x = float(value)
    except OverflowError:  # an integer too large for a float
        x = math.inf
    if unit and not (math.isfinite(x) and 0.0 <= x <= 1.0):  # NaN fails this too
        raise GraphError(f"{where}{what} must be in [0, 1], got {_show(value)}")
    if not unit and not (math.isfinite(x) and x >= 0.0):
        raise GraphError(f"{where}{what} must be >= 0 and finite, got {_show(value)}")
    return x


def _string(value: Any, what: str, where: str) -> str:
    if not isinstance(value, str):
        raise GraphError(f"{where}{what} must be a string, got {_show(value)}")
    return value


def _name(value: Any, what: str, where: str) -> str:
    if not isinstance(value, str):
        raise GraphError(f"{where}{what} must be a name (a string), got {_show(value)}")
    if len(value) > MAX_NAME:
        raise GraphError(f"{where}{what} {_show(value)} is longer than {MAX_NAME} characters")
    return value


def graph_from_dict(data: Any) -> ModuleGraph:
    """Validate plain data (as read from JSON/YAML) and build the graph."""
    if not isinstance(data, dict):
        raise GraphError("a graph file must hold an object with a 'modules' list")
    _check_depth(data)
    bad = _unknown_key(data, _TOP_KEYS)
    if bad is not None:
        raise GraphError(
            f"unknown top-level key {_show(bad)} (allowed: {', '.join(sorted(_TOP_KEYS))})"
        )
    mods = data.get("modules")
    if mods is None or (isinstance(mods, list) and not mods):
        raise GraphError("empty graph: 'modules' must list at least one module")
    if not isinstance(mods, list):
        raise GraphError("'modules' must be a list")
    name = _string(data.get("name", ""), "'name'", "")
    _string(data.get("description", ""), "'description'", "")
    ce = _number(data.get("expert_confidence", 1.0), "expert_confidence", "", unit=True)
    obs = data.get("observations", OBSERVATION_MODELS[0])
    if not isinstance(obs, str) or obs not in OBSERVATION_MODELS:
        raise GraphError(
            f"'observations' must be one of {', '.join(OBSERVATION_MODELS)}, got {_show(obs)}"
        )
    modules = [_module_from_dict(i, m) for i, m in enumerate(mods)]
    return ModuleGraph(tuple(modules), expert_confidence=ce, name=name, observations=obs)


def _module_from_dict(i: int, m: Any) -> Module:
    if not isinstance(m, dict):
        raise GraphError(f"module #{i + 1}: expected an object, got {_show(m)}")
    label = _name(m.get("name", f"#{i + 1}"), "name", f"module #{i + 1}: ")
    where = f"module {label!r}: "
    bad = _unknown_key(m, _MODULE_KEYS)
    if bad is not None:
        raise GraphError(
            f"{where}unknown key {_show(bad)} (allowed: {', '.join(sorted(_MODULE_KEYS))})"
        )
    for key in _REQUIRED:
        if key not in m:
            what = "missing parents" if key == "parents" else f"missing {key!r}"
            raise GraphError(f"{where}{what}")
    parents = m["parents"]
    if isinstance(parents, str):
        parents = [parents]
    if not isinstance(parents, list):
        raise GraphError(f"{where}parents must be a list of names, got {_show(parents)}")
    for p in parents:
        _name(p, "parent", where)
    gate = _string(m.get("gate", "AND"), "gate", where)
    if gate.strip().upper() not in ("AND", "OR"):
        raise GraphError(f"{where}unknown gate {_show(gate)} (expected 'AND' or 'OR')")
    expert = m.get("expert_confidence")
    return Module(
        name=label,
        parents=tuple(parents),
        gate=Gate.parse(gate, module=label),
        confidence=_number(m["confidence"], "confidence", where, unit=True),
        query_cost=_number(m["query_cost"], "query_cost", where, unit=False),
        expert_confidence=None
        if expert is None
        else _number(expert, "expert_confidence", where, unit=True),
        description=_string(m.get("description", ""), "description", where),
    )


def _check_depth(data: Any) -> None:
    """Refuse data nested more than :data:`MAX_DEPTH` levels (iteratively: no recursion)."""
    stack = [(data, 1)]
    while stack:
        value, depth = stack.pop()
        if depth > MAX_DEPTH:
            raise GraphError(f"nested more than {MAX_DEPTH} levels deep")
        if isinstance(value, dict):
            stack.extend((v, depth + 1) for v in value.values())
        elif isinstance(value, list):
            stack.extend((v, depth + 1) for v in value)


def load_graph(path: str | Path) -> ModuleGraph:
    """Read a graph from a ``.json`` or ``.yaml``/``.yml`` file.

    Raises :class:`GraphError` (one clear line) for anything wrong with the file.
    """
    p = Path(path)
    try:
        with p.open("rb") as f:
            raw = f.read(MAX_FILE_BYTES + 1)
    except FileNotFoundError:
        raise GraphError(f"{p}: no such file") from None
    except OSError as e:
        raise GraphError(f"{p}: cannot read ({e.__class__.__name__})") from None
    fmt = _format_of(p)
    if len(raw) > MAX_FILE_BYTES:
        raise GraphError(f"{p}: {_TOO_LARGE}")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        raise GraphError(f"{p}: cannot read (not UTF-8 text)") from None
    return graph_from_text(text, fmt=fmt, source=str(p))


_TOO_LARGE = f"larger than {MAX_FILE_BYTES // 2**20} MiB, too large for a graph file"


def graph_from_text(text: str, fmt: str = "json", source: str = "<text>") -> ModuleGraph:
    """Parse JSON or YAML text into a validated graph."""
    if len(text) > MAX_FILE_BYTES:
        raise GraphError(f"{source}: {_TOO_LARGE}")
    try:
        data = _parse(text, fmt, source)
    except RecursionError:
        raise GraphError(f"{source}: nested more than {MAX_DEPTH} levels deep") from None
    try:
        return graph_from_dict(data)
    except GraphError as e:
        raise GraphError(f"{source}: {e}") from None


def _parse(text: str, fmt: str, source: str) -> Any:
    if fmt == "json":
        try:
            return json.loads(text)
        except json.JSONDecodeError as e:
            raise GraphError(
                f"{source}: invalid JSON at line {e.lineno} column {e.colno}: {e.msg}"
            ) from None
    if fmt == "yaml":
        import yaml

        try:
            return yaml.load(text, Loader=_bounded_yaml_loader())  # a SafeLoader subclass
        except _YamlTooBig as e:
            raise GraphError(f"{source}: {e}") from None
        except yaml.YAMLError as e:
            mark = getattr(e, "problem_mark", None)
            where = f" at line {mark.line + 1}" if mark is not None else ""
            raise GraphError(f"{source}: invalid YAML{where}") from None
    raise GraphError(f"{source}: unknown format {fmt!r} (use json or yaml)")


class _YamlTooBig(Exception):
    """A YAML document nested too deeply, recursive, or too big with aliases expanded."""


@functools.cache
def _bounded_yaml_loader() -> Any:
    """A ``yaml.SafeLoader`` that checks the composed document before building any
    Python value: at most :data:`MAX_VALUES` values with aliases expanded (counted
    once per distinct node, so the check itself is bounded), at most
    :data:`MAX_DEPTH` levels, and no recursive aliases."""
    import yaml

    class BoundedSafeLoader(yaml.SafeLoader):
        def compose_document(self) -> Any:
            node = super().compose_document()
            _check_yaml_node(node)
            return node

    return BoundedSafeLoader


def _check_yaml_node(root: Any) -> None:
    import yaml

    def children(node: Any) -> list[Any]:
        if isinstance(node, yaml.SequenceNode):
            return list(node.value)
        if isinstance(node, yaml.MappingNode):
            return [x for pair in node.value for x in pair]
        return []

    size: dict[int, int] = {}
    depth: dict[int, int] = {}
    open_: set[int] = set()  # nodes entered and not finished: the current path
    stack: list[tuple[Any, bool]] = [(root, False)]
    while stack:
        node, finished = stack.pop()
        key = id(node)
        if finished:
            kids = children(node)
            size[key] = 1 + sum(size[id(c)] for c in kids)
            depth[key] = 1 + max((depth[id(c)] for c in kids), default=0)
            open_.discard(key)
            if size[key] > MAX_VALUES:
                raise _YamlTooBig(
                    f"more than {MAX_VALUES:,} values with YAML aliases expanded "
                    "(an alias bomb?); graph files need far fewer"
                )
            if depth[key] > MAX_DEPTH:
                raise _YamlTooBig(f"nested more than {MAX_DEPTH} levels deep")
            continue
        if key in size:
            continue
        if key in open_:
            raise _YamlTooBig("a recursive YAML alias (a value that contains itself)")
        open_.add(key)
        stack.append((node, True))
        stack.extend((c, False) for c in children(node) if id(c) not in size)


def save_graph(graph: ModuleGraph, path: str | Path) -> None:
    """Write a graph as JSON or YAML (by the file's suffix)."""
    p = Path(path)
    data = graph.to_dict()
    if _format_of(p) == "yaml":
        import yaml

        text = yaml.safe_dump(data, sort_keys=False)
    else:
        text = json.dumps(data, indent=2) + "\n"
    tmp = p.with_name(p.name + ".tmp")
    tmp.write_text(text, encoding="utf-8")
    tmp.replace(p)


def _format_of(p: Path) -> str:
    suffix = p.suffix.lower()
    if suffix in (".yaml", ".yml"):
        return "yaml"
    if suffix == ".json":
        return "json"
    raise GraphError(f"{p}: unknown file type {suffix or '(none)'!r} (use .json, .yaml or .yml)")
