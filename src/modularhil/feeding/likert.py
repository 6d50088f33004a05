"""A documented model of the four Likert answers a simulated participant would give.

THE SCORES IT MAKES ARE A MODEL, NOT DATA. After each method block a participant of
the paper's study rated, on 1-5: mental/physical demand of being queried, effort to
make the robot pick up food, the robot's success, and satisfaction with how it
balanced acting alone against asking (paper, appendix "User Study Metrics"). The
simulation has no people, so :func:`modelled_questionnaires` turns what each
simulated participant experienced in a block (:class:`BlockExperience`) into such
ratings, the way an ordered-probit model does: a latent score per item, plus a
participant-level offset (how this person uses the scale, the same in every block)
and a block-level residual, cut at fixed thresholds 1.5, 2.5, 3.5, 4.5.

Latent scores (per bite, so the number of plates does not matter):

- demand = demand_base + demand_per_cost * query cost per bite
  + demand_per_timeout * timeouts per bite (the query cost is the workload model's,
  :mod:`modularhil.feeding.workload`, scaled by the person's workload_scale);
- effort = effort_base + effort_per_question * questions per bite
  + effort_per_failure * failed attempts per bite;
- subjective success = success_base + success_per_rate * success rate
  - success_per_failure * failed attempts per bite;
- satisfaction = satisfaction_base + satisfaction_per_success * success rate
  - satisfaction_per_demand * (demand - demand_base).

The values are anchors, not fits (docs/participant-model.md): each item's scale ends
are tied to what the protocol can produce, and nothing is tuned to the paper's
results. Vary them with :meth:`LikertModel.scaled`.
"""

from __future__ import annotations

import statistics
import zlib
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import asdict, dataclass, field, fields, replace
from typing import Any

import numpy as np

from modularhil.feeding.modules import MODULE_NAMES
from modularhil.feeding.workload import BITE_ACQUISITION_TYPES, bite_acquisition_workload
from modularhil.interfaces.sessionlog import LIKERT

THRESHOLDS = (1.5, 2.5, 3.5, 4.5)
"""Fixed cut points of the latent axis: a latent score in (2.5, 3.5] is a 3."""


def full_chain_cost() -> float:
    """The workload model's cost of asking each of the four modules once (1.28 with
    the default table): the demand anchor."""
    workload = bite_acquisition_workload()
    return float(sum(workload.predict(BITE_ACQUISITION_TYPES[m], 0) for m in MODULE_NAMES))


@dataclass(frozen=True)
class BlockExperience:
    """What one participant experienced in one method block (all its plates)."""

    participant: str
    method: str
    block: int = 0
    """The block's position in the participant's order (from 0)."""
    plates: tuple[str, ...] = ()
    questions: Mapping[str, int] = field(default_factory=dict)
    """Questions put to the participant by module (answered or not)."""
    query_cost: float = 0.0
    """Sum of those questions' costs (the workload model's, the person's scale)."""
    answered: int = 0
    unanswered: int = 0
    """Questions that got no answer in time (timeouts)."""
    executions: int = 0
    failed_attempts: int = 0
    bites: int = 0
    successes: int = 0
    response_times: Mapping[str, float | int | None] = field(default_factory=dict)
    """The answered questions' virtual response times: n, total_s, mean_s,
    median_s, max_s."""

    def __post_init__(self) -> None:
        if self.bites < 0 or self.successes < 0 or self.successes > self.bites:
            raise ValueError("need 0 <= successes <= bites")
        for name in ("answered", "unanswered", "executions", "failed_attempts"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0")
        if self.query_cost < 0:
            raise ValueError("query_cost must be >= 0")

    @property
    def asked(self) -> int:
        return int(sum(self.questions.values()))

    def per_bite(self, x: float) -> float:
        return x / self.bites if self.bites else 0.0

    @property
    def success_rate(self) -> float:
        return self.successes / self.bites if self.bites else 0.0

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["plates"] = list(self.plates)
        d["questions"] = dict(self.questions)
        d["response_times"] = dict(self.response_times)
        return d


def response_time_summary(times: Sequence[float]) -> dict[str, float | int | None]:
    """n, total, mean, median and max of response times (None without any)."""
    if not times:
        return {"n": 0, "total_s": 0.0, "mean_s": None, "median_s": None, "max_s": None}
    return {
        "n": len(times),
        "total_s": float(sum(times)),
        "mean_s": float(statistics.fmean(times)),
        "median_s": float(statistics.median(times)),
        "max_s": float(max(times)),
    }


@dataclass(frozen=True)
class LikertModel:
    """The Likert response model's parameters (formulas: the module docstring;
    sources: docs/participant-model.md). All are latent-scale points (1-5)."""

    demand_base: float = 1.0
    """Demand with no questions: the scale's floor ("not at all demanding")."""
    demand_per_cost: float = field(default_factory=lambda: 3.0 / full_chain_cost())
    """Per unit of query cost per bite: asking each module once per bite (cost 1.28)
    reaches 4 ("very"), the anchor; 3 / 1.28 = 2.34."""
    demand_per_timeout: float = 1.0
    """Per timed-out question per bite: a missed question is time pressure (TLX's
    temporal demand); assumption: one point."""
    effort_base: float = 1.0
    """Effort when the robot needs nothing: the floor."""
    effort_per_question: float = 0.5
    """Per question per bite: the four questions of a full chain every bite add two
    points (to 3, "moderate"); anchor."""
    effort_per_failure: float = 1.0
    """Per failed attempt per bite: three failed attempts on every bite (the
    protocol's worst) add three points (to 4); anchor."""
    success_base: float = 1.0
    """Subjective success when no bite is acquired: the floor."""
    success_per_rate: float = 4.0
    """Times the success rate: a rating linear in the share of bites acquired spans
    the scale (none 1, all 5); anchor."""
    success_per_failure: float = 0.5
    """Minus, per failed attempt per bite: a bite needing retries looks less
    successful; assumption: half a point."""
    satisfaction_base: float = 1.0
    """Satisfaction when nothing is acquired and nothing asked: the floor."""
    satisfaction_per_success: float = 4.0
    """Times the success rate, as subjective success (the task is the point)."""
    satisfaction_per_demand: float = 0.5
    """Minus, per point of modelled demand above its floor: the question asks for
    the balance of acting and asking; assumption: asking weighs half as much as
    succeeding."""
    participant_sd: float = 0.5
    """sd of a participant's own offset per item, the same in every block (scale-use
    response styles; Baumgartner & Steenkamp 2001): half a point."""
    residual_sd: float = 0.5
    """sd of the block-level noise per item (single-item ratings retest with
    reliability ~0.7-0.8 at an item sd of ~1): half a point."""

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if not np.isfinite(v):
                raise ValueError(f"{f.name} must be finite, got {v!r}")
        if self.participant_sd < 0 or self.residual_sd < 0:
            raise ValueError("participant_sd and residual_sd must be >= 0")

    @classmethod
    def parameter_names(cls) -> tuple[str, ...]:
        """The numeric parameters (what :meth:`scaled` can vary)."""
        return tuple(f.name for f in fields(cls))

    def scaled(self, name: str, factor: float) -> LikertModel:
        """This model with parameter ``name`` multiplied by ``factor``."""
        if name not in self.parameter_names():
            raise ValueError(
                f"unknown Likert-model parameter {name!r} (choose from "
                f"{', '.join(self.parameter_names())})"
            )
        return replace(self, **{name: float(getattr(self, name)) * float(factor)})

    def to_dict(self) -> dict[str, float]:
        return {f.name: float(getattr(self, f.name)) for f in fields(self)}

    def latent(self, b: BlockExperience) -> dict[str, float]:
        """The four items' latent scores before noise."""
        demand = (
            self.demand_base
            + self.demand_per_cost * b.per_bite(b.query_cost)
            + self.demand_per_timeout * b.per_bite(b.unanswered)
        )
        failures = b.per_bite(b.failed_attempts)
        return {
            "mental_physical_demand": demand,
            "effort": self.effort_base
            + self.effort_per_question * b.per_bite(b.asked)
            + self.effort_per_failure * failures,
            "subjective_success": self.success_base
            + self.success_per_rate * b.success_rate
            - self.success_per_failure * failures,
            "satisfaction": self.satisfaction_base
            + self.satisfaction_per_success * b.success_rate
            - self.satisfaction_per_demand * (demand - self.demand_base),
        }


def rating(latent: float) -> int:
    """The 1-5 answer of a latent score (fixed :data:`THRESHOLDS`)."""
    return 1 + sum(latent > t for t in THRESHOLDS)


def _normals(seed: int, *keys: str) -> np.ndarray:
    ss = np.random.SeedSequence([int(seed), 0x71CE, *(zlib.crc32(k.encode()) for k in keys)])
    return np.random.default_rng(ss).standard_normal(len(LIKERT))


def modelled_questionnaires(
    blocks: Iterable[BlockExperience], model: LikertModel, seed: int
) -> list[dict[str, Any]]:
    """One modelled questionnaire per block: participant, method, the four
    :data:`~modularhil.interfaces.sessionlog.LIKERT` items (ints 1-5) and
    ``modelled=True``. Deterministic given ``seed``: a participant's offsets depend on
    (seed, participant) only and a block's residuals on (seed, participant, method),
    so every model variant and method shares the same draws."""
    rows = []
    for b in blocks:
        offset = model.participant_sd * _normals(seed, "participant", b.participant)
        noise = model.residual_sd * _normals(seed, "block", b.participant, b.method)
        latent = model.latent(b)
        row: dict[str, Any] = {"participant": b.participant, "method": b.method}
        for i, item in enumerate(LIKERT):
            row[item] = rating(latent[item] + float(offset[i]) + float(noise[i]))
        row["modelled"] = True
        rows.append(row)
    return rows


def scores_of(row: Mapping[str, Any]) -> dict[str, int]:
    """The four items of a questionnaire row (for the session log)."""
    return {x: int(row[x]) for x in LIKERT}
