"""Robot-assisted bite acquisition: a simulated plate world that stands in for the
camera and the arm (work in progress: the world and its execution model)."""

from modularhil.feeding.execution import AttemptResult, correct_parameters, execute_attempt
from modularhil.feeding.foods import FOODS, PLATES, SKILLS, Food
from modularhil.feeding.plate import Item, Plate, generate_plate
from modularhil.feeding.png import write_png

__all__ = [
    "FOODS",
    "PLATES",
    "SKILLS",
    "AttemptResult",
    "Food",
    "Item",
    "Plate",
    "correct_parameters",
    "execute_attempt",
    "generate_plate",
    "write_png",
]
