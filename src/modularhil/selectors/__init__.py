"""The seven module selectors of the paper and a registry by command-line name."""

from __future__ import annotations

from typing import Any

from modularhil.selectors.base import TIE_TOL, ModuleSelector, earliest_min
from modularhil.selectors.binary_tree import BinaryTreeQuery
from modularhil.selectors.brute_force import BruteForce
from modularhil.selectors.confidence import ConfidenceQuery
from modularhil.selectors.graph_query import GraphQuery
from modularhil.selectors.hybrid import HybridQuery
from modularhil.selectors.mip import MIP
from modularhil.selectors.never import NeverQuery
from modularhil.selectors.topo import TopoQuery
from modularhil.selectors.value_of_information import ValueOfInformation

SELECTORS: dict[str, type[ModuleSelector]] = {
    cls.name: cls
    for cls in (
        NeverQuery,
        TopoQuery,
        ConfidenceQuery,
        BruteForce,
        MIP,
        BinaryTreeQuery,
        GraphQuery,
    )
}
"""Selector classes by their command-line name (the paper's seven)."""

BEYOND_SELECTORS: dict[str, type[ModuleSelector]] = {
    ValueOfInformation.name: ValueOfInformation,
    HybridQuery.name: HybridQuery,
}
"""Selectors beyond the paper (``voi`` needs the evidence-aware option's posterior view)."""


def make_selector(name: str, **params: Any) -> ModuleSelector:
    """Build a selector by name (``never``, ``topo``, ``confidence``, ``brute-force``,
    ``mip``, ``binary-tree``, ``graph``); ``params`` go to its constructor."""
    cls = SELECTORS.get(name) or BEYOND_SELECTORS.get(name)
    if cls is None:
        names = ", ".join([*SELECTORS, *BEYOND_SELECTORS])
        raise ValueError(f"unknown selector {name!r} (choose from {names})")
    return cls(**params)


__all__ = [
    "BEYOND_SELECTORS",
    "MIP",
    "SELECTORS",
    "TIE_TOL",
    "BinaryTreeQuery",
    "BruteForce",
    "ConfidenceQuery",
    "GraphQuery",
    "HybridQuery",
    "ModuleSelector",
    "NeverQuery",
    "TopoQuery",
    "ValueOfInformation",
    "earliest_min",
    "make_selector",
]
