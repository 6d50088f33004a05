"""A method = one module selector + one querying algorithm (+ their parameters)."""

from __future__ import annotations

from dataclasses import asdict, dataclass

from modularhil.querying import ALGORITHMS, QueryingAlgorithm, make_algorithm
from modularhil.selectors import (
    BEYOND_SELECTORS,
    SELECTORS,
    GraphQuery,
    ModuleSelector,
    make_selector,
)

SELECTOR_LABELS = {
    "never": "NeverQuery",
    "topo": "TopoQuery",
    "confidence": "ConfidenceQuery",
    "brute-force": "BruteForce",
    "mip": "MIP",
    "binary-tree": "BinaryTreeQuery",
    "graph": "GraphQuery",
    "voi": "ValueOfInformation",
    "hybrid": "HybridQuery",
}
ALGORITHM_LABELS = {
    "execute-first": "Execute-First",
    "query-then-execute": "Query-then-Execute",
    "quc": "Query-until-Confident",
    "quc-wa": "Query-until-Confident-Workload-Aware",
    "query-for-all": "Query-For-All",
}


@dataclass(frozen=True, order=True)
class Method:
    """A selector/algorithm pair by command-line names, with tau, lambda and eps."""

    selector: str = "graph"
    algorithm: str = "quc-wa"
    tau: float = 0.5
    lam: float = 1.0
    eps: float = 1.0
    evidence: bool = False
    """The evidence-aware option (beyond the paper): posterior confidences and the
    known-failure guard (:mod:`modularhil.sim.evidence_episode`)."""

    def __post_init__(self) -> None:
        if self.selector not in SELECTORS and self.selector not in BEYOND_SELECTORS:
            names = ", ".join([*SELECTORS, *BEYOND_SELECTORS])
            raise ValueError(f"unknown selector {self.selector!r} (choose from {names})")
        if self.selector == "voi" and not self.evidence:
            raise ValueError("the voi selector needs the evidence-aware option (evidence=True)")
        if self.algorithm not in ALGORITHMS:
            raise ValueError(
                f"unknown algorithm {self.algorithm!r} (choose from {', '.join(ALGORITHMS)})"
            )

    def build(self) -> tuple[ModuleSelector, QueryingAlgorithm]:
        sel = GraphQuery(eps=self.eps) if self.selector == "graph" else make_selector(self.selector)
        return sel, make_algorithm(self.algorithm, tau=self.tau, lam=self.lam)

    @property
    def label(self) -> str:
        text = f"{SELECTOR_LABELS[self.selector]} + {ALGORITHM_LABELS[self.algorithm]}"
        return text + (", evidence-aware" if self.evidence else "")

    def to_dict(self) -> dict[str, object]:
        d = asdict(self)
        if not self.evidence:
            del d["evidence"]  # the paper's methods keep their cell keys
        return d
