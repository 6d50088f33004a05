"""The shape of the package: a core, shared layers beside it, two wings, the CLI.

Every import counts (module level, inside functions, under ``TYPE_CHECKING``, and
re-exports in ``__init__.py``): the graph of ``src/modularhil`` built here has an
edge a -> b for each module b that a names. ``import a.b`` and ``from a import b``
(b a submodule) name ``a.b``; ``from a.b import name`` names ``a.b``. Importing
``p.q.m`` also runs the ``__init__`` of ``p`` and ``p.q`` first, so those are edges
too (:data:`RUNS`), except for packages that enclose the importer (already running)
and the root package.
"""

from __future__ import annotations

import ast
import sys
from graphlib import CycleError, TopologicalSorter
from pathlib import Path

import modularhil

PKG = Path(modularhil.__file__).resolve().parent

CORE = {
    "modularhil",
    "modularhil.graph",
    "modularhil.graphfile",
    "modularhil.objectives",
    "modularhil.view",
    "modularhil.querying",
    "modularhil.answers",
    "modularhil.events",
    "modularhil.recovery",
    "modularhil.driver",
    "modularhil.method",
    "modularhil.evidence_aware",
    "modularhil.selectors",
}
"""The core: graph, objectives, selectors, querying algorithms, the round loop."""
SHARED = {
    "modularhil.calibration",
    "modularhil.workload",
    "modularhil.feedback",
    "modularhil.belief",
    "modularhil.planning",
    "modularhil.interfaces",
    "modularhil.pool",
    "modularhil.images",
    "modularhil.sqlitefiles",
    "modularhil.advisor",
}
"""Layers any robot uses, beside the core."""
WINGS = {
    "synthetic": {"modularhil.sim", "modularhil.experiments"},
    "feeding": {"modularhil.feeding"},
}
DEPLOYMENT = {"modularhil.ros"}
"""Running on a robot stack: above the wings (the feeding node plays the feeding wing)."""
CLI = {"modularhil.cli", "modularhil.__main__"}


def _modules() -> dict[str, tuple[Path, bool]]:
    out = {}
    for path in PKG.rglob("*.py"):
        parts = list(path.relative_to(PKG.parent).with_suffix("").parts)
        is_pkg = parts[-1] == "__init__"
        if is_pkg:
            parts = parts[:-1]
        out[".".join(parts)] = (path, is_pkg)
    return out


MODULES = _modules()


def _imports(name: str) -> set[str]:
    path, is_pkg = MODULES[name]
    here = name if is_pkg else name.rpartition(".")[0]
    named: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            named.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = here.split(".")[: len(here.split(".")) - node.level + 1]
                module = ".".join([*base, *([node.module] if node.module else [])])
            else:
                module = node.module or ""
            for a in node.names:
                sub = f"{module}.{a.name}"
                named.add(sub if sub in MODULES else module)
    return {m for m in named if m in MODULES and m != name}


GRAPH = {name: _imports(name) for name in MODULES}
"""What each module names."""


def _runs(name: str) -> set[str]:
    """What importing ``name``'s targets executes: each target and its enclosing
    packages' ``__init__`` (the ones not already running around ``name``)."""
    out = set()
    for target in GRAPH[name]:
        parts = target.split(".")
        for k in range(2, len(parts) + 1):
            pkg = ".".join(parts[:k])
            if pkg in MODULES and pkg != name and not name.startswith(pkg + "."):
                out.add(pkg)
    return out


RUNS = {name: _runs(name) for name in MODULES}


def layer(name: str) -> str:
    """Which part of the package a module belongs to."""
    if name == "modularhil":
        return "core"
    for layer_name, prefixes in (
        ("cli", CLI),
        ("core", CORE - {"modularhil"}),
        ("shared", SHARED),
        ("deployment", DEPLOYMENT),
        *WINGS.items(),
    ):
        for p in prefixes:
            if name == p or name.startswith(p + "."):
                return layer_name
    raise AssertionError(f"{name} belongs to no layer: add it to tests/test_architecture.py")


ALLOWED = {
    "core": {"core"},
    "shared": {"core", "shared"},
    "synthetic": {"core", "shared", "synthetic"},
    "feeding": {"core", "shared", "feeding"},
    "deployment": {"core", "shared", "feeding", "deployment"},
    "cli": {"core", "shared", "synthetic", "feeding", "deployment", "cli"},
}


def test_every_module_has_a_layer():
    for name in MODULES:
        layer(name)


def test_the_import_graph_has_no_cycle():
    """Neither in what modules name nor in what importing them runs (a package's
    ``__init__`` re-exporting a module that imports back into the package would make
    the first import of that module fail)."""
    for graph in (GRAPH, RUNS):
        try:
            TopologicalSorter(graph).prepare()
        except CycleError as e:
            raise AssertionError(f"import cycle: {' -> '.join(e.args[1])}") from None


def test_importing_a_module_runs_its_packages_init():
    """The run graph holds the implicit ``__init__`` of a target's package, but not
    the importer's own package (already running) nor the root."""
    study = "modularhil.feeding.study"
    assert "modularhil.interfaces.sessionlog" in GRAPH[study]
    assert "modularhil.interfaces" in RUNS[study]
    assert "modularhil.feeding" not in RUNS[study] and "modularhil" not in RUNS[study]


def test_arrows_point_inward():
    """Core <- shared layers <- wings <- CLI; the wings never import each other."""
    wrong = [
        f"{a} ({layer(a)}) imports {b} ({layer(b)})"
        for a, targets in GRAPH.items()
        for b in targets
        if layer(b) not in ALLOWED[layer(a)]
    ]
    assert not wrong, "\n".join(wrong)


def test_cli_commands_import_only_the_shared_cli_helpers():
    """The CLI package's sub-commands never import the package itself."""
    for name, targets in GRAPH.items():
        if name.startswith("modularhil.cli."):
            assert "modularhil.cli" not in targets, f"{name} imports modularhil.cli"


def test_no_module_climbs_back_up_into_its_own_package():
    """A module inside a package never imports that package's ``__init__`` (nor an
    enclosing one): re-exports are for users, and importing them from inside is how
    cycles start."""
    climbs = [
        f"{a} imports {b}"
        for a, targets in GRAPH.items()
        for b in targets
        if b != "modularhil" and a.startswith(b + ".") and MODULES[b][1]
    ]
    assert not climbs, "\n".join(climbs)


def test_one_gate_rule():
    """The AND/OR gate rule lives in :func:`modularhil.graph.gate_value` alone."""
    names = {"gate", "_gate", "_gate_value"}
    found = [
        f"{path.relative_to(PKG)}:{node.lineno} {node.name}"
        for path, _ in MODULES.values()
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8")))
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef) and node.name in names
    ]
    assert not found, found


def test_core_third_party_imports_are_light():
    allowed = {"numpy", "pyscipopt", "yaml", "modularhil"}
    stdlib = set(sys.stdlib_module_names) | {"__future__"}
    for name, (path, _) in MODULES.items():
        if layer(name) != "core":
            continue
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            mods = []
            if isinstance(node, ast.Import):
                mods = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module and not node.level:
                mods = [node.module]
            for m in mods:
                top = m.split(".")[0]
                assert top in allowed or top in stdlib, f"{name} imports {m}"


def test_public_api_is_reexported():
    for name in (
        "ModuleGraph",
        "Module",
        "GraphQuery",
        "BruteForce",
        "MIP",
        "RecoveryLoop",
        "QueryUntilConfidentWorkloadAware",
        "EpisodeRecord",
        "load_graph",
        "Method",
        "EvidenceAware",
    ):
        assert name in modularhil.__all__ and hasattr(modularhil, name)


def test_the_checker_sees_the_imports_that_matter():
    """The graph is not vacuous: it holds a function-level import and a re-export."""
    assert "modularhil.selectors.graph_query" in GRAPH["modularhil.selectors"]
    assert "modularhil.cli.synthetic" in GRAPH["modularhil.cli"]
    assert "modularhil.driver" in GRAPH["modularhil.recovery"]


def test_only_the_middleware_imports_rospy():
    """A ROS 2 port rewrites one file: no other module names a ROS 1 package."""
    ros1 = {"rospy", "rosgraph", "std_msgs", "sensor_msgs", "geometry_msgs", "std_srvs", "genpy"}
    for name, (path, _) in MODULES.items():
        if name == "modularhil.ros.middleware":
            continue
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            named = []
            if isinstance(node, ast.Import):
                named = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and not node.level and node.module:
                named = [node.module]
            for n in named:
                assert n.split(".")[0] not in ros1, (
                    f"{name} imports {n}: use modularhil.ros.middleware"
                )
