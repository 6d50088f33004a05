"""The planner as a recovery policy: it decides both which module to ask and whether.

:class:`PlannerPolicy` is a :class:`~modularhil.driver.RecoveryPolicy`: at every
decision it reads the belief the evidence-aware option put in the view
(:class:`~modularhil.belief.filtered.FilteredBelief`) and takes the planner's first
action from it. With ``lookahead`` None the planner is the exact optimum
(:class:`~modularhil.planning.exact.ExactPlanner`, solved once per episode and then
read); with a number it re-plans that many steps ahead at every decision, each
branch then valued as "execute now and stop", so it never does worse than executing
now (see docs/planning.md for what each costs and reaches).
"""

from __future__ import annotations

from modularhil.belief.filtered import FilteredBelief
from modularhil.planning.exact import ExactPlanner
from modularhil.querying import RoundState
from modularhil.view import SelectionView


class PlannerPolicy:
    """Plan with ``task_weight`` (the price of a failed task in query-cost units).

    ``horizon``: the episode's T (default 2N, N counting the state, as in the
    synthetic study); ``lookahead``: steps of lookahead (None: exact);
    ``max_states``: the exact planner's budget per episode; ``attempt_weight``: the
    price of each failed attempt (:class:`~modularhil.planning.exact.ExactPlanner`).
    """

    def __init__(
        self,
        task_weight: float = 10.0,
        lookahead: int | None = 2,
        horizon: int | None = None,
        max_states: int = 2_000_000,
        attempt_weight: float = 0.0,
    ) -> None:
        if not task_weight >= 0:
            raise ValueError(f"task_weight must be >= 0, got {task_weight}")
        if not 0 <= attempt_weight < float("inf"):
            raise ValueError(f"attempt_weight must be a finite number >= 0, got {attempt_weight}")
        self.task_weight = float(task_weight)
        self.attempt_weight = float(attempt_weight)
        self.lookahead = lookahead
        self.horizon = horizon
        self.max_states = max_states
        self._planner: ExactPlanner | None = None

    def _planner_for(self, belief: FilteredBelief, view: SelectionView) -> ExactPlanner:
        """One planner per graph: its memo holds values of belief states, which stay
        true across decisions and episodes of the same graph."""
        p = self._planner
        if p is None or p.graph is not belief.graph or list(p.costs) != view.cost.tolist():
            n = len(belief.graph.order)
            p = ExactPlanner(
                belief.graph,
                self.horizon if self.horizon is not None else 2 * (n + 1),
                self.task_weight,
                costs=view.cost,
                prior=belief.world.prior_confidence,
                expert=belief.world.expert,
                observations=belief.observations,
                max_states=self.max_states,
                lookahead=self.lookahead,
                attempt_weight=self.attempt_weight,
            )
            self._planner = p
        elif self.lookahead is not None and p.states > self.max_states // 2:
            p.forget()  # bounded memory: a lookahead re-plans what it needs
        return p

    @property
    def planner(self) -> ExactPlanner | None:
        """The planner of the last graph played (its memo holds that graph's values)."""
        return self._planner

    def next_query(self, state: RoundState, view: SelectionView) -> int | None:
        belief = view.belief
        if not isinstance(belief, FilteredBelief):
            raise ValueError(
                "the planner needs the evidence-aware option with an exact belief "
                "(FilteredBelief) in the view"
            )
        return self._planner_for(belief, view).action(belief, view.t)

    def stop_after_query(self, state: RoundState, view: SelectionView) -> bool:
        return False  # next_query decides: ask again, or None to execute

    def __repr__(self) -> str:
        return (
            f"PlannerPolicy(task_weight={self.task_weight!r}, lookahead={self.lookahead!r}, "
            f"horizon={self.horizon!r}, attempt_weight={self.attempt_weight!r})"
        )
