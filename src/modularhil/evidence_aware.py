"""The evidence-aware option: one wrapper that puts a belief between a world and its
selectors (beyond the paper).

The paper's confidences change only through queries. With the option on, a belief
over which modules are faulty learns from what the robot observes (answers, whether
they corrected a module's output, execution outcomes), and:

- the selectors and querying algorithms see the belief's *posterior* confidences:
  :class:`EvidenceAware` wraps any :class:`~modularhil.driver.EpisodeWorld` the way
  Gymnasium's ``ObservationWrapper`` wraps an environment -- :meth:`~EvidenceAware.view`
  is the belief's transform of the world's view, every action passes through;
- the querying algorithm is wrapped in
  :class:`~modularhil.querying.KnownFailureGuard`, which never executes while the
  belief says execution must fail (:meth:`~EvidenceAware.guard`).

The wrapper does not say what evidence is: each world hands its own observations to
:meth:`Belief.observe` (the real-robot loop its events, the synthetic world the
answers read through its gates), and the belief that fits the world interprets them.
"""

from __future__ import annotations

from typing import Any, Protocol, TypeVar

from modularhil.driver import EpisodeWorld
from modularhil.querying import KnownFailureGuard, QueryingAlgorithm
from modularhil.view import SelectionView

E_contra = TypeVar("E_contra", contravariant=True)


class Belief(Protocol[E_contra]):
    """A belief over which modules are faulty, as the evidence-aware option uses it."""

    def observe(self, evidence: E_contra) -> None:
        """Condition on one piece of the world's evidence."""
        ...

    def view(self, view: SelectionView) -> SelectionView:
        """``view`` with the posterior confidences of the modules not yet answered."""
        ...

    def success_now(self) -> float:
        """P(executing the current action succeeds | the evidence so far)."""
        ...


class EvidenceAware:
    """An episode world whose selectors see the belief's posterior view."""

    def __init__(self, world: EpisodeWorld, belief: Belief[Any]) -> None:
        self.world = world
        self.belief = belief

    @property
    def t(self) -> int:
        return self.world.t

    @t.setter
    def t(self, value: int) -> None:
        self.world.t = value

    def view(self) -> SelectionView:
        return self.belief.view(self.world.view())

    def query(self, module: int, cost: float, compute_s: float) -> bool:
        return self.world.query(module, cost, compute_s)

    def execute(self, compute_s: float) -> bool:
        return self.world.execute(compute_s)

    def success_now(self) -> float:
        return self.belief.success_now()

    def guard(self, algorithm: QueryingAlgorithm) -> KnownFailureGuard:
        """``algorithm``, never executing while the belief says execution must fail."""
        return KnownFailureGuard(algorithm, self.belief.success_now)
