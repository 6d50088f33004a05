"""A method: how a robot recovers, built from names in one place.

A method is one module selector + one querying algorithm with their parameters
(tau, lambda, eps) and the evidence-aware option; every command, study and grid
names its methods this way and builds them with :meth:`Method.build` (or
:meth:`Method.policy`, the pair as one :class:`~modularhil.driver.RecoveryPolicy`, the
form a planner that decides both which module to ask and whether to ask takes).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

from modularhil.driver import RecoveryPolicy, SelectThenAsk
from modularhil.querying import ALGORITHMS, QueryingAlgorithm, make_algorithm
from modularhil.selectors import (
    BEYOND_SELECTORS,
    SELECTORS,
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
    known-failure guard (:class:`~modularhil.evidence_aware.EvidenceAware`)."""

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
        """A fresh selector and querying algorithm (eps goes to GraphQuery only)."""
        params = {"eps": self.eps} if self.selector == "graph" else {}
        sel = make_selector(self.selector, **params)
        return sel, make_algorithm(self.algorithm, tau=self.tau, lam=self.lam)

    def policy(self) -> RecoveryPolicy:
        """The selector and the algorithm as one policy for :func:`~modularhil.driver.drive`."""
        return SelectThenAsk(*self.build())

    @property
    def label(self) -> str:
        text = f"{SELECTOR_LABELS[self.selector]} + {ALGORITHM_LABELS[self.algorithm]}"
        return text + (", evidence-aware" if self.evidence else "")

    def to_dict(self) -> dict[str, object]:
        d = asdict(self)
        if not self.evidence:
            del d["evidence"]  # the paper's methods keep their cell keys
        return d
