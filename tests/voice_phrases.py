"""What the synthesized person says to the voice interface in tests/test_voice.py: the
in-grammar answers (each with the question it answers and what it must mean) and the
out-of-grammar speech that must never be acted on.

A question is named by its menu: a plate of ``PLATES`` (its foods), ``"all"`` (every
food), ``"skill"`` (the three skills) or ``"numbers"`` (a questionnaire item). The
food questions have no guess except ``"thanksgiving"``, whose guess is green beans
(so "yes" means green beans there).
"""

from __future__ import annotations

from modularhil.feeding.foods import FOODS, PLATES, SKILLS
from modularhil.interfaces.voice import COMMANDS, NUMBERS

GUESSES = {"thanksgiving": "green beans"}

PLURALS = {
    "chicken": "chickens",
    "cherry tomato": "cherry tomatoes",
    "green beans": "green bean",
    "mashed potatoes": "mashed potato",
    "watermelon": "watermelons",
    "cantaloupe": "cantaloupes",
    "banana": "bananas",
    "grape": "grapes",
    "meatball": "meatballs",
}
"""The other way of saying a food that its question understands (honeydew, rice,
broccoli, spaghetti, strawberry and lettuce have none in the dictionary)."""


def _in_grammar() -> list[tuple[str, str, object]]:
    items: list[tuple[str, str, object]] = []
    items += [(food, "all", food) for food in FOODS]
    items += [(PLURALS[food], "all", food) for food in FOODS if food in PLURALS]
    items += [(skill, "skill", skill) for skill in SKILLS]
    for plate, foods in PLATES.items():
        items += [(food, plate, food) for food in foods]
        items += [(PLURALS[food], plate, food) for food in foods if food in PLURALS]
    items += [(said, "thanksgiving", meaning) for said, meaning in COMMANDS.items()]
    items += [(said, "skill", meaning) for said, meaning in COMMANDS.items()]
    items += [("yes", "all", "yes"), ("no", "all", "no")]
    items += [(said, "numbers", value) for said, value in NUMBERS.items()]
    items += [("repeat", "numbers", "repeat"), ("say again", "numbers", "repeat")]
    return items


IN_GRAMMAR = _in_grammar()
"""(said, menu, meaning): 77 answers. Every food (and its plural) among all foods and
on each plate, the skills, the commands, the numbers."""

OUT_OF_GRAMMAR: list[tuple[str, str]] = [
    # near misses: more than a choice, part of one, a food not on the plate
    ("chicken nuggets", "savory-salad"),
    ("cherry", "savory-salad"),
    ("tomato", "savory-salad"),
    ("broccoli", "savory-salad"),
    ("salad", "savory-salad"),
    ("green", "thanksgiving"),
    ("potatoes", "thanksgiving"),
    ("mashed", "thanksgiving"),
    ("turkey", "thanksgiving"),
    ("gravy", "thanksgiving"),
    ("melon", "mixed-salad"),
    ("honey", "mixed-salad"),
    ("grapes", "mixed-salad"),
    ("apple", "mixed-salad"),
    ("pizza", "pasta"),
    ("meat", "pasta"),
    ("noodles", "pasta"),
    ("banana", "pasta"),
    ("orange", "fruit"),
    ("chicken", "fruit"),
    ("cherries", "fruit"),
    ("carrots", "all"),
    ("hamburger", "all"),
    ("spoon", "skill"),
    ("fork", "skill"),
    ("stab", "skill"),
    ("cut it", "skill"),
    ("yesterday", "skill"),
    ("six", "numbers"),
    ("ten", "numbers"),
    ("nine", "numbers"),
    ("zero", "numbers"),
    ("maybe", "numbers"),
    # unrelated
    ("hello there", "savory-salad"),
    ("I don't know", "savory-salad"),
    ("what time is it", "all"),
    ("the weather is nice today", "all"),
    ("thank you", "all"),
    ("good morning", "all"),
    ("stop", "all"),
]
"""(said, menu): 40 things that are not an answer to the question."""
