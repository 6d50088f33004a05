"""The grids behind every figure of the paper (Fig. 4 and the appendix figures).

Each :class:`FigureSpec` varies one variable of the world away from the paper's
defaults (N = 10, all-AND, 3 modules at 0.1 and the rest at 1.0, Q = 0.32,
c_expert = 1, beta = 0) and compares either the selectors (with QUC-WA) or the
querying algorithms (with GraphQuery). MIP is left out, as in the paper.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, replace
from typing import Any

from modularhil.method import Method
from modularhil.querying import ALGORITHMS
from modularhil.selectors import SELECTORS
from modularhil.sim.generator import STRUCTURES, WorldSetting

DEFAULT_WORLD = WorldSetting()

SELECTOR_NAMES = tuple(s for s in SELECTORS if s != "mip")
"""Every selector of the paper but MIP, which the figures leave out (as the paper does)."""
ALGORITHM_NAMES = tuple(ALGORITHMS)
"""Every querying algorithm of the paper."""
SELECTOR_SERIES = tuple(Method(s, "quc-wa") for s in SELECTOR_NAMES)
ALGORITHM_SERIES = tuple(Method("graph", a) for a in ALGORITHM_NAMES)
HETERO_SERIES = (Method("graph", "quc-wa"), Method("confidence", "quc-wa"))

CONFIDENCE_PAIRS = ((1.0, 0.1), (0.9, 0.2), (0.8, 0.3), (0.7, 0.4))
HETERO_PAIRS = ((0.8, 0.3), (0.7, 0.4), (0.75, 0.35), (0.65, 0.45), (0.6, 0.5))


@dataclass(frozen=True)
class Row:
    """One row of panels: a series of methods against the x variable."""

    title: str
    methods: tuple[Method, ...]
    fixed: dict[str, Any]
    """World parameters fixed for this row (beyond the defaults)."""


@dataclass(frozen=True)
class FigureSpec:
    name: str
    title: str
    variable: str
    """A WorldSetting field, or ``confidences`` for the (c_high, c_low) pair."""
    values: tuple[Any, ...]
    rows: tuple[Row, ...]

    def world(self, row: Row, value: Any) -> WorldSetting:
        params: dict[str, Any] = dict(row.fixed)
        if self.variable == "confidences":
            params["c_high"], params["c_low"] = value
        else:
            params[self.variable] = value
        return replace(DEFAULT_WORLD, **params)

    def cells(self) -> Iterator[tuple[WorldSetting, Method]]:
        for row in self.rows:
            for value in self.values:
                for m in row.methods:
                    yield self.world(row, value), m


def _two_rows() -> tuple[Row, Row]:
    return (
        Row("module selectors (Query-until-Confident-Workload-Aware)", SELECTOR_SERIES, {}),
        Row("querying algorithms (GraphQuery)", ALGORITHM_SERIES, {}),
    )


FIGURES: dict[str, FigureSpec] = {
    f.name: f
    for f in (
        FigureSpec(
            "num-modules",
            "Number of modules N",
            "modules",
            (3, 5, 10, 15, 18, 25, 50, 75, 100),
            _two_rows(),
        ),
        FigureSpec("structure", "Graph redundancy structure", "structure", STRUCTURES, _two_rows()),
        FigureSpec(
            "confidence",
            "Module confidences (c_high, c_low)",
            "confidences",
            CONFIDENCE_PAIRS,
            _two_rows(),
        ),
        FigureSpec(
            "query-cost", "Query cost q", "query_cost", (0.08, 0.16, 0.32, 0.64), _two_rows()
        ),
        FigureSpec(
            "expert", "Expert confidence c_expert", "expert", (1.0, 0.8, 0.6, 0.4), _two_rows()
        ),
        FigureSpec(
            "heterogeneity",
            "Module heterogeneity: query-cost variance beta",
            "beta",
            (0.0, 0.2, 0.4, 0.6),
            tuple(
                Row(f"confidences ({h:g}, {lo:g})", HETERO_SERIES, {"c_high": h, "c_low": lo})
                for h, lo in HETERO_PAIRS
            ),
        ),
    )
}

FIG4 = "fig4"
"""Fig. 4 is drawn from cells of the figures above (no cells of its own)."""
FIG4_SOURCES = ("num-modules", "structure", "confidence", "query-cost", "heterogeneity")

FIGURE_NAMES = (FIG4, *FIGURES)


def cells_for(names: tuple[str, ...] | None = None) -> list[tuple[WorldSetting, Method]]:
    """Unique (world, method) cells needed by the named figures (default: all)."""
    wanted: list[str] = []
    for name in names or FIGURE_NAMES:
        if name == FIG4:
            wanted.extend(FIG4_SOURCES)
        elif name in FIGURES:
            wanted.append(name)
        else:
            raise ValueError(f"unknown figure {name!r} (choose from {', '.join(FIGURE_NAMES)})")
    seen: dict[tuple[WorldSetting, Method], None] = {}
    for name in dict.fromkeys(wanted):
        for cell in FIGURES[name].cells():
            seen.setdefault(cell, None)
    return list(seen)


# ---- the evidence-aware study beyond the paper (experiments/beyond.py) ----------------

BEYOND_OVERLAP = ((1.0, 0.1), (0.9, 0.2), (0.8, 0.3), (0.7, 0.4), (0.6, 0.5))
BEYOND_EXPERTS = (1.0, 0.8, 0.6)


@dataclass(frozen=True)
class BeyondGrid:
    """The worlds of the evidence-aware study: the confidence-overlap pairs x the
    structures x c_expert, at N = 10 with 3 low modules and Q = 0.32."""

    overlap: tuple[tuple[float, float], ...] = BEYOND_OVERLAP
    structures: tuple[str, ...] = tuple(STRUCTURES)
    experts: tuple[float, ...] = BEYOND_EXPERTS
    modules: int = 10
    low: int = 3
    query_cost: float = 0.32

    def worlds(self) -> list[WorldSetting]:
        return [
            WorldSetting(self.modules, s, ch, cl, self.low, self.query_cost, 0.0, ce)
            for s in self.structures
            for ce in self.experts
            for ch, cl in self.overlap
        ]
