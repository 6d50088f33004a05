"""Default query costs for the four bite-acquisition query types.

The paper conditions its workload model (Banerjee et al. 2024) on these query types
(appendix "Workload Model Conditioning") and reports a mean prediction of 0.32; the
model's coefficients are not published. These numbers are OUR defaults, chosen so
the four modules' mean is 0.32 with the hard box query the most expensive -- not
published values. Fit a :class:`~modularhil.workload.HistoryAwareWorkload` to your
own ratings where you have them.
"""

from __future__ import annotations

from modularhil.feeding.modules import FeedingModule
from modularhil.workload.base import QueryType
from modularhil.workload.table import TableWorkload

BITE_ACQUISITION_TYPES: dict[str, QueryType] = {
    FeedingModule.FOOD_TYPE: QueryType("easy", "MCQ"),  # M1: "a food item that is on the plate?"
    FeedingModule.BOUNDING_BOX: QueryType("easy", "BB"),  # M2: two corners on the plate image
    FeedingModule.SKILL: QueryType("easy", "MCQ"),  # M3: "what skill should I use?"
    FeedingModule.SKILL_PARAMETERS: QueryType("hard", "BB"),  # M4: two points on the crop
}


def bite_acquisition_workload() -> TableWorkload:
    """Our default table: easy/MCQ 0.26, easy/BB 0.32, hard/BB 0.44 (mean 0.32 over M1-M4)."""
    return TableWorkload(
        {
            QueryType("easy", "MCQ"): 0.26,
            QueryType("easy", "BB"): 0.32,
            QueryType("hard", "BB"): 0.44,
        }
    )
