"""Beliefs over which modules are faulty, learned during an episode (issue 7, part A).

The paper's confidences change only through queries. A belief conditions the prior
confidences on what the robot observes (:mod:`modularhil.belief.evidence`): answers,
read through the known gates, whether they differed from the module's own output,
and execution outcomes. :class:`ExactBelief` enumerates fault vectors (small graphs
or few uncertain modules); :class:`SampledBelief` uses particles (any size); both read
answer values as known (the ``answers-reveal-inputs`` observation model).
:class:`FilteredBelief` is exact under either model, answer values latent under
``changed-only``.
:func:`posterior_view` hands the posterior to every existing selector; both beliefs
are a :class:`~modularhil.evidence_aware.Belief`, so ``EvidenceAware(world, belief)``
puts one in front of any episode world.
"""

from __future__ import annotations

from modularhil.belief.evidence import (
    Answered,
    Evidence,
    Executed,
    InconsistentEvidenceError,
    PackedWorld,
    cache_after,
)
from modularhil.belief.exact import ExactBelief
from modularhil.belief.filtered import FilteredBelief
from modularhil.belief.posterior import FaultBelief, posterior_view
from modularhil.belief.sampled import SampledBelief

__all__ = [
    "Answered",
    "Evidence",
    "ExactBelief",
    "Executed",
    "FaultBelief",
    "FilteredBelief",
    "InconsistentEvidenceError",
    "PackedWorld",
    "SampledBelief",
    "cache_after",
    "posterior_view",
]
