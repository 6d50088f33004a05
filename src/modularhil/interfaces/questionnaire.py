"""The four Likert questions asked after each method block (paper, appendix
"User Study Metrics"), and the validation every interface's answers go through."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from modularhil.interfaces.questions import AnswerError
from modularhil.interfaces.sessionlog import LIKERT

QUESTIONS: dict[str, tuple[str, str]] = {
    "mental_physical_demand": (
        "Mental/Physical Demand",
        "For the last method, how mentally/physically demanding was it for the robot to query you?",
    ),
    "effort": (
        "Effort",
        "For the last method, how hard did you have to work to make the robot pick up food items?",
    ),
    "subjective_success": (
        "Subjective Success",
        "For the last method, how successful was the robot in picking up food items?",
    ),
    "satisfaction": (
        "Satisfaction",
        "For the last method, how satisfied are you with how the robot balanced between "
        "trying to pickup independently when possible and asking for help when required?",
    ),
}
"""key -> (title, the paper's question), in the order they are asked."""
ANCHORS: dict[str, tuple[str, str]] = {
    "mental_physical_demand": ("very low", "very high"),
    "effort": ("very little", "very hard"),
    "subjective_success": ("failure", "perfect"),
    "satisfaction": ("not at all", "very satisfied"),
}
"""What 1 and 5 mean for each item (shown under the scale)."""

assert tuple(QUESTIONS) == LIKERT


def parse_questionnaire(raw: Mapping[str, Any]) -> dict[str, int]:
    """All four answers as integers 1-5, or :class:`AnswerError`."""
    if not isinstance(raw, Mapping):
        raise AnswerError("the questionnaire must be an object")
    unknown = sorted(set(raw) - set(LIKERT))
    if unknown:
        raise AnswerError(f"unknown questionnaire item {unknown[0]!r}")
    out = {}
    for key, (title, _) in QUESTIONS.items():
        v = raw.get(key)
        if isinstance(v, bool) or not isinstance(v, int) or not 1 <= v <= 5:
            raise AnswerError(f"{title}: choose a number from 1 to 5")
        out[key] = v
    return out
