"""The posterior view: a belief's confidences handed to any selector."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Literal, Protocol

import numpy as np
import numpy.typing as npt

from modularhil.view import SelectionView

FloatArray = npt.NDArray[np.float64]


class FaultBelief(Protocol):
    """What :func:`posterior_view` reads from a belief over faulty modules."""

    def fault_probability(self) -> FloatArray: ...

    def confidence(self) -> FloatArray: ...

    def answer_validity(self, cache: Mapping[int, bool] | None = None) -> dict[int, float]: ...

    def success_probability(self, cache: Mapping[int, bool] | None = None) -> float: ...


def posterior_view(
    view: SelectionView,
    belief: FaultBelief,
    answered: Literal["validity", "expert"] = "validity",
) -> SelectionView:
    """A copy of ``view`` whose confidences are the belief's posterior ones.

    Unanswered modules (``view.asked`` False) get P(correct | evidence). An answered
    module's confidence is read by the selectors as the chance its current output is
    right, which for a cached answer is the posterior probability that the answer is
    task-correct (:meth:`~modularhil.belief.evidence.PackedBelief.answer_validity`):
    ``answered="validity"`` uses it as is; ``"expert"`` multiplies it by the expert
    confidence (the paper's number for answered modules, zeroed for answers known to
    be wrong). An answered module the belief's current cache does not hold keeps the
    view's confidence.

    Except where the expert is sure (c_expert = 1): such a module counts as certain. Its
    expert repeats the answer while the module's inputs stay as they are, and an
    answer above drops this one, so asking it again cannot fix it; the doubt about it
    is the doubt about the modules upstream, which their posteriors carry. (Counted at
    its validity instead, GraphQuery and QUC-WA asked it again and again -- a query
    edge cheaper than its uncertainty -- until the horizon.)

    Costs, gates, ``asked`` and ``t`` are copied unchanged.
    """
    if answered not in ("validity", "expert"):
        raise ValueError(f"answered must be 'validity' or 'expert', got {answered!r}")
    post = np.asarray(belief.confidence(), dtype=np.float64)
    if post.shape != (len(view),):
        raise ValueError(f"the belief has {post.size} modules but the view has {len(view)}")
    conf = view.confidence.astype(np.float64, copy=True)
    free = ~view.asked
    conf[free] = post[free]
    for m, v in belief.answer_validity().items():
        if not view.asked[m]:
            continue
        if view.expert_confidence[m] >= 1.0:
            # A sure expert repeats its answer while the module's inputs stay as they
            # are (and an answer above drops this one), so asking again cannot fix it:
            # its doubt belongs to the modules upstream, which carry it in the posterior.
            conf[m] = 1.0
        else:
            conf[m] = v if answered == "validity" else v * float(view.expert_confidence[m])
    return SelectionView(
        view.names,
        conf,
        view.cost.copy(),
        view.is_and.copy(),
        view.asked.copy(),
        view.expert_confidence.copy(),
        view.t,
        belief,
    )
