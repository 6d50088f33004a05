"""The population the simulated participants are drawn from: one table of numbers.

Every parameter of how a simulated person answers lives in :class:`ParticipantModel`,
with its value, its meaning and where the value comes from (docs/participant-model.md
has the same table). Nothing here is fitted to the paper's results: slip rates are
of the order human-reliability and touch-input studies report, response times are
built from the Keystroke-Level Model, Hick-Hyman and Fitts' laws and serial visual
search, and what no study pins down (fatigue, lapses) is a stated assumption meant
to be varied.

Response times are log-normal: a participant's time for a question of kind ``k`` is
``median_k * speed * (1 + fatigue_time_rate * n) * exp(rt_sigma * z)``, ``z ~ N(0, 1)``,
with ``n`` the questions already put to them in the method block. Slips (and lapses)
happen with probability ``rate * (1 + fatigue_slip_rate * n)``, capped at
``max_slip``. A lapse, or a time beyond ``timeout_s``, is no answer (a timeout).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields
from typing import Any

import numpy as np

from modularhil.feeding.modules import FeedingModule

KLM_MENTAL_S = 1.35
"""Card, Moran & Newell (1980/1983), Keystroke-Level Model: the M operator."""


@dataclass(frozen=True)
class ParticipantModel:
    """The simulated population (see the module docstring for the formulas)."""

    # -- slips: P(a wrong answer) per question kind; Beta(mean, concentration) -------
    food_slip_mean: float = 0.01
    """Naming a wrong food (one of ~3 large labelled buttons). THERP (Swain & Guttmann
    1983) gives ~0.001-0.003 for selecting a wrong, well-labelled control; raised to
    0.01 for touch input under the study's resistance bands (assumption)."""
    skill_slip_mean: float = 0.02
    """Naming a wrong skill: the same selection error plus a judgement a lay person
    can get wrong (skewer vs scoop); assumption: twice the food slip."""
    box_slip_mean: float = 0.03
    """A wrong box (tapping another item, or a sloppy box): touch-target error rates
    of a few percent for ~1 cm targets (Parhi, Karlson & Bederson 2006)."""
    points_slip_mean: float = 0.05
    """Sloppy skill-parameter points: two precise taps on a crop, the query the
    workload model calls hard; assumption: the highest of the four."""
    slip_concentration: float = 50.0
    """Beta concentration a + b of each slip rate across people (sd of a 0.03 rate
    ~0.024): assumption, people differ by a factor of a few."""
    wrong_item_share: float = 0.5
    """Share of box slips that land on another item (the rest: a sloppy box);
    assumption."""
    sloppy_factor: float = 4.0
    """A sloppy box or point's tap sd, in multiples of the person's jitter;
    assumption."""
    max_slip: float = 0.5
    """Cap on what fatigue can raise a slip or lapse probability to (keeps it a
    probability; a person's own rate above it stays as it is)."""

    # -- tap noise and workload scaling (uniform ranges across people) ---------------
    box_jitter_px: tuple[float, float] = (2.0, 7.0)
    """sd of each tapped box corner, plate-image pixels (the project's earlier
    defaults; a 1-2 mm touch sd at the tablet's scale)."""
    point_jitter_px: tuple[float, float] = (1.5, 5.0)
    """sd of each tapped skill-parameter point (as above, on the zoomed crop)."""
    workload_scale: tuple[float, float] = (0.8, 1.2)
    """Multiplies every query cost: how demanding this person finds queries
    (assumption: +-20% around the workload model's prediction)."""

    # -- response times ---------------------------------------------------------------
    mental_s: float = KLM_MENTAL_S
    """Reading the question and preparing the answer: KLM's M operator, 1.35 s."""
    hick_a_s: float = 0.2
    """Hick-Hyman intercept: RT = a + b log2(n + 1) over n options (Hick 1952;
    Hyman 1953)."""
    hick_b_s: float = 0.15
    """Hick-Hyman slope, s per bit (~150 ms/bit in Hick's and Hyman's data)."""
    fitts_a_s: float = 0.2
    """Fitts' law intercept: MT = a + b ID (Fitts 1954; MacKenzie 1992)."""
    fitts_b_s: float = 0.15
    """Fitts' law slope, s per bit (MacKenzie 1992 reviews 0.1-0.25 s/bit)."""
    button_bits: float = 2.0
    """ID of a tap on a large answer or confirm button (D/W ~ 3)."""
    corner_bits: float = 3.0
    """ID of a box-corner tap on an item (~1 cm target across the image, D/W ~ 7)."""
    point_bits: float = 4.0
    """ID of a precise skill-parameter point on the crop (D/W ~ 15)."""
    search_s_per_item: float = 0.04
    """Serial visual search for the item to box, s per item on the plate, half the
    items inspected on average (inefficient-search slopes of 20-50 ms/item,
    Wolfe 1998)."""
    rt_sigma: float = 0.35
    """Log-sd of a person's response times (log-normal fits of choice RTs have
    ~0.2-0.5; Luce 1986; Ulrich & Miller 1993)."""
    speed_sigma: float = 0.2
    """Log-sd of the personal speed factor across people (assumption: ~20%
    between-person differences in movement and decision time)."""

    # -- fatigue -----------------------------------------------------------------------
    fatigue_slip_rate: float = 0.01
    """Slip and lapse probabilities grow by this fraction per question already put
    in the block (assumption: the time-on-task decline of vigilance, Mackworth
    1948, without a published rate for this task; vary it)."""
    fatigue_time_rate: float = 0.005
    """Response times grow by this fraction per question already put (assumption,
    as above)."""

    # -- timeouts ------------------------------------------------------------------------
    timeout_s: float = 30.0
    """The interface's timeout with the "act" policy: the interfaces' retry default
    (TimeoutPolicy.retry_after_s, 30 s); live sessions wait forever by default."""
    lapse_mean: float = 0.005
    """P(no answer at all) per question: looking away, chewing (assumption);
    Beta(mean, concentration) across people."""

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            values = v if isinstance(v, tuple) else (v,)
            if not all(math.isfinite(x) and x >= 0 for x in values):
                raise ValueError(f"{f.name} must be finite and >= 0, got {v!r}")
        for name in (
            "food_slip_mean",
            "skill_slip_mean",
            "box_slip_mean",
            "points_slip_mean",
            "lapse_mean",
        ):
            if not getattr(self, name) < 1:
                raise ValueError(f"{name} must be < 1")
        if not self.slip_concentration > 0 or not self.timeout_s > 0:
            raise ValueError("slip_concentration and timeout_s must be > 0")
        if not self.wrong_item_share <= 1 or not self.max_slip <= 1:
            raise ValueError("wrong_item_share and max_slip must be <= 1")

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    # -- derived quantities ------------------------------------------------------------
    def hick_s(self, options: int) -> float:
        """Choosing one of ``options`` (Hick-Hyman)."""
        return self.hick_a_s + self.hick_b_s * math.log2(max(options, 1) + 1)

    def fitts_s(self, bits: float) -> float:
        """One tap of index of difficulty ``bits`` (Fitts)."""
        return self.fitts_a_s + self.fitts_b_s * bits

    def median_s(self, module: FeedingModule, options: int, items: int) -> float:
        """The typical (median) time of a rested, average person for a question
        about ``module`` with ``options`` foods or skills to choose from and ``items``
        items on the plate.

        label (food, skill): M + choice + one button tap;
        box: M + search + two corner taps + confirm;
        points: 2 M (a hard query) + two precise taps + confirm."""
        if module in (FeedingModule.FOOD_TYPE, FeedingModule.SKILL):
            return self.mental_s + self.hick_s(options) + self.fitts_s(self.button_bits)
        if module == FeedingModule.BOUNDING_BOX:
            search = self.search_s_per_item * max(items, 1) / 2
            return (
                self.mental_s
                + search
                + 2 * self.fitts_s(self.corner_bits)
                + self.fitts_s(self.button_bits)
            )
        return (
            2 * self.mental_s + 2 * self.fitts_s(self.point_bits) + self.fitts_s(self.button_bits)
        )

    def slip_mean(self, module: FeedingModule) -> float:
        return {
            FeedingModule.FOOD_TYPE: self.food_slip_mean,
            FeedingModule.BOUNDING_BOX: self.box_slip_mean,
            FeedingModule.SKILL: self.skill_slip_mean,
            FeedingModule.SKILL_PARAMETERS: self.points_slip_mean,
        }[module]

    def fatigued(self, p: float, asked: int) -> float:
        """A slip or lapse probability after ``asked`` questions in the block (fatigue
        raises it to at most :attr:`max_slip`, or ``p`` if that is higher)."""
        return min(p * (1.0 + self.fatigue_slip_rate * asked), max(p, self.max_slip))

    def time_factor(self, asked: int) -> float:
        """How much slower a person is after ``asked`` questions in the block."""
        return 1.0 + self.fatigue_time_rate * asked

    def draw_rate(self, mean: float, rng: np.random.Generator) -> float:
        """One person's rate: Beta with this mean and :attr:`slip_concentration`."""
        if mean <= 0:
            return 0.0
        k = self.slip_concentration
        return float(rng.beta(mean * k, (1 - mean) * k))


DEFAULT_MODEL = ParticipantModel()
