"""The core imports nothing from the applications (arrows point inward)."""

import ast
from pathlib import Path

import modularhil

PKG = Path(modularhil.__file__).resolve().parent
CORE = [
    "graph.py",
    "graphfile.py",
    "objectives.py",
    "view.py",
    "querying.py",
    "answers.py",
    "events.py",
    "recovery.py",
    "driver.py",
    *[f"selectors/{p.name}" for p in (PKG / "selectors").glob("*.py")],
]
APPLICATIONS = (
    "sim",
    "experiments",
    "feeding",
    "interfaces",
    "study",
    "cli",
    "calibration",
    "workload",
    "feedback",
)


def imported_modules(path):
    tree = ast.parse(path.read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            yield from (a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module:
            yield node.module


def test_core_does_not_import_applications():
    for rel in CORE:
        for mod in imported_modules(PKG / rel):
            if mod.startswith("modularhil."):
                top = mod.split(".")[1]
                assert top not in APPLICATIONS, f"{rel} imports {mod}"


def test_core_third_party_imports_are_light():
    allowed = {"numpy", "networkx", "pyscipopt", "yaml", "modularhil"}
    import sys

    stdlib = set(sys.stdlib_module_names) | {"__future__"}
    for rel in CORE:
        for mod in imported_modules(PKG / rel):
            top = mod.split(".")[0]
            assert top in allowed or top in stdlib, f"{rel} imports {mod}"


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
    ):
        assert name in modularhil.__all__ and hasattr(modularhil, name)
