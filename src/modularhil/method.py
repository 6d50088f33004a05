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
from modularhil.graph import OBSERVATION_MODELS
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
    "planner": "Planner",
}
PLANNER = "planner"
"""The planner's selector name: it decides which module to ask and whether at once
(:mod:`modularhil.planning`), so a method naming it ignores its algorithm."""
PLANNER_KINDS = ("auto", "exact", "rollout")
"""Which planner a planner method plays: ``exact`` (expectimin over belief states,
:class:`~modularhil.planning.PlannerPolicy`), ``rollout`` (one step of lookahead over a
base policy, :class:`~modularhil.planning.RolloutPolicy`), or ``auto``: exact while it
is tractable in the world played, the rollout beyond."""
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
    observations: str | None = None
    """What the evidence-aware belief may read (:data:`~modularhil.graph.OBSERVATION_MODELS`);
    None: what the world's graph declares."""
    task_weight: float = 10.0
    """The planner's price of a failed task, in query-cost units (planner only)."""
    planner: str = "auto"
    """Which planner (:data:`PLANNER_KINDS`; planner only)."""

    def __post_init__(self) -> None:
        known = [*SELECTORS, *BEYOND_SELECTORS, PLANNER]
        if self.selector not in known:
            raise ValueError(f"unknown selector {self.selector!r} (choose from {', '.join(known)})")
        if self.selector == PLANNER and not self.evidence:
            raise ValueError("the planner needs the evidence-aware option (evidence=True)")
        if self.observations is not None and self.observations not in OBSERVATION_MODELS:
            raise ValueError(
                f"unknown observations {self.observations!r} "
                f"(choose from {', '.join(OBSERVATION_MODELS)})"
            )
        if self.observations is not None and not self.evidence:
            raise ValueError("observations are read by the evidence-aware option only")
        if not self.task_weight >= 0 or self.task_weight == float("inf"):
            raise ValueError(f"task_weight must be a finite number >= 0, got {self.task_weight}")
        if self.planner not in PLANNER_KINDS:
            raise ValueError(
                f"unknown planner {self.planner!r} (choose from {', '.join(PLANNER_KINDS)})"
            )
        if self.planner != "auto" and self.selector != PLANNER:
            raise ValueError("planner= chooses the planner of the planner selector only")
        if self.selector == "voi" and not self.evidence:
            raise ValueError("the voi selector needs the evidence-aware option (evidence=True)")
        if self.algorithm not in ALGORITHMS:
            raise ValueError(
                f"unknown algorithm {self.algorithm!r} (choose from {', '.join(ALGORITHMS)})"
            )

    def build(self) -> tuple[ModuleSelector, QueryingAlgorithm]:
        """A fresh selector and querying algorithm (eps goes to GraphQuery only)."""
        if self.selector == PLANNER:
            raise ValueError("the planner is a policy, not a selector: build it in a world")
        params = {"eps": self.eps} if self.selector == "graph" else {}
        sel = make_selector(self.selector, **params)
        return sel, make_algorithm(self.algorithm, tau=self.tau, lam=self.lam)

    def policy(self) -> RecoveryPolicy:
        """The selector and the algorithm as one policy for :func:`~modularhil.driver.drive`."""
        return SelectThenAsk(*self.build())

    @property
    def label(self) -> str:
        if self.selector == PLANNER:
            kind = {"auto": "Planner", "exact": "Exact planner", "rollout": "Rollout planner"}
            text = f"{kind[self.planner]} (task weight {self.task_weight:g})"
        else:
            text = f"{SELECTOR_LABELS[self.selector]} + {ALGORITHM_LABELS[self.algorithm]}"
        text += ", evidence-aware" if self.evidence else ""
        return text + (f", {self.observations}" if self.observations else "")

    def to_dict(self) -> dict[str, object]:
        d = asdict(self)
        if not self.evidence:
            del d["evidence"]  # the paper's methods keep their cell keys
        if self.observations is None:
            del d["observations"]
        if self.selector != PLANNER:
            del d["task_weight"]
        if self.planner == "auto":
            del d["planner"]  # cell keys of earlier planner methods unchanged
        return d
