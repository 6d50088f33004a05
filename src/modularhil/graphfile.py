"""The module-graph file format (JSON or YAML).

A user describes their robot's architecture in a file::

    {"expert_confidence": 1.0,
     "modules": [{"name": "food_type", "parents": ["state"], "gate": "AND",
                  "confidence": 0.9, "query_cost": 0.32}, ...]}

Top-level keys: ``modules`` (required, a non-empty list), ``expert_confidence``
(default 1.0), ``name``, ``description``. Module keys: ``name``, ``parents``
(``"state"`` for the state input), ``confidence`` and ``query_cost`` (required),
``gate`` (``AND`` or ``OR``, default ``AND``), ``expert_confidence`` (default: the
graph's), ``description``. Anything else is an error, so typos do not pass silently.
Every error is a :class:`~modularhil.graph.GraphError` whose message names the module.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from modularhil.graph import Gate, GraphError, Module, ModuleGraph

_TOP_KEYS = {"modules", "expert_confidence", "name", "description"}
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


def graph_from_dict(data: Any) -> ModuleGraph:
    """Validate plain data (as read from JSON/YAML) and build the graph."""
    if not isinstance(data, dict):
        raise GraphError("a graph file must hold an object with a 'modules' list")
    unknown = sorted(set(data) - _TOP_KEYS)
    if unknown:
        raise GraphError(
            f"unknown top-level key {unknown[0]!r} (allowed: {', '.join(sorted(_TOP_KEYS))})"
        )
    mods = data.get("modules")
    if mods is None or (isinstance(mods, list) and not mods):
        raise GraphError("empty graph: 'modules' must list at least one module")
    if not isinstance(mods, list):
        raise GraphError("'modules' must be a list")
    modules = [_module_from_dict(i, m) for i, m in enumerate(mods)]
    name = data.get("name", "")
    if not isinstance(name, str):
        raise GraphError("'name' must be a string")
    ce = data.get("expert_confidence", 1.0)
    if isinstance(ce, bool) or not isinstance(ce, int | float):
        raise GraphError(f"expert_confidence must be a number in [0, 1], got {ce!r}")
    if not 0.0 <= float(ce) <= 1.0:  # NaN fails this too
        raise GraphError(f"expert_confidence must be in [0, 1], got {ce!r}")
    return ModuleGraph(tuple(modules), expert_confidence=float(ce), name=name)


def _module_from_dict(i: int, m: Any) -> Module:
    if not isinstance(m, dict):
        raise GraphError(f"module #{i + 1}: expected an object, got {m!r}")
    label = m.get("name", f"#{i + 1}")
    if not isinstance(label, str):
        raise GraphError(f"module #{i + 1}: name must be a string, got {label!r}")
    unknown = sorted(set(m) - _MODULE_KEYS)
    if unknown:
        raise GraphError(
            f"module {label!r}: unknown key {unknown[0]!r} "
            f"(allowed: {', '.join(sorted(_MODULE_KEYS))})"
        )
    for key in _REQUIRED:
        if key not in m:
            what = "missing parents" if key == "parents" else f"missing {key!r}"
            raise GraphError(f"module {label!r}: {what}")
    parents = m["parents"]
    if isinstance(parents, str):
        parents = [parents]
    if not isinstance(parents, list):
        raise GraphError(f"module {label!r}: parents must be a list of names")
    cost = m["query_cost"]
    if cost is None or callable(cost):
        raise GraphError(f"module {label!r}: query_cost must be a number, got {cost!r}")
    return Module(
        name=m["name"],
        parents=tuple(parents),
        gate=Gate.parse(m.get("gate", "AND"), module=label),
        confidence=m["confidence"],
        query_cost=cost,
        expert_confidence=m.get("expert_confidence"),
        description=str(m.get("description", "")),
    )


def load_graph(path: str | Path) -> ModuleGraph:
    """Read a graph from a ``.json`` or ``.yaml``/``.yml`` file.

    Raises :class:`GraphError` (one clear line) for anything wrong with the file.
    """
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise GraphError(f"{p}: no such file") from None
    except (IsADirectoryError, PermissionError, UnicodeDecodeError) as e:
        raise GraphError(f"{p}: cannot read ({e.__class__.__name__})") from None
    return graph_from_text(text, fmt=_format_of(p), source=str(p))


def graph_from_text(text: str, fmt: str = "json", source: str = "<text>") -> ModuleGraph:
    """Parse JSON or YAML text into a validated graph."""
    if fmt == "json":
        try:
            data = json.loads(text)
        except json.JSONDecodeError as e:
            raise GraphError(
                f"{source}: invalid JSON at line {e.lineno} column {e.colno}: {e.msg}"
            ) from None
    elif fmt == "yaml":
        import yaml

        try:
            data = yaml.safe_load(text)
        except yaml.YAMLError as e:
            mark = getattr(e, "problem_mark", None)
            where = f" at line {mark.line + 1}" if mark is not None else ""
            raise GraphError(f"{source}: invalid YAML{where}") from None
    else:
        raise GraphError(f"{source}: unknown format {fmt!r} (use json or yaml)")
    try:
        return graph_from_dict(data)
    except GraphError as e:
        raise GraphError(f"{source}: {e}") from None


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
