"""Robot-assisted bite acquisition: the paper's four-module pipeline (food type ->
bounding box -> skill -> skill parameters) on a simulated plate world that stands in
for the camera and the arm, with offline trained backends, the paper's real
backends behind the same protocols, interval-calibrated confidences, retrieval
feedback, workload-model query costs, simulated participants and the user study."""

from modularhil.feeding.confidence import MODULES, ModuleConfidences
from modularhil.feeding.execution import (
    AttemptResult,
    PlateExecutor,
    correct_parameters,
    execute_attempt,
)
from modularhil.feeding.foods import FOODS, PLATES, SKILLS, Food
from modularhil.feeding.modules import FeedingModule
from modularhil.feeding.participant import (
    ParticipantProfile,
    SimulatedParticipant,
    sample_profiles,
)
from modularhil.feeding.pipeline import Backends, BiteAcquisition
from modularhil.feeding.plate import Item, Plate, generate_plate
from modularhil.images import write_png

__all__ = [
    "FOODS",
    "MODULES",
    "PLATES",
    "SKILLS",
    "AttemptResult",
    "Backends",
    "BiteAcquisition",
    "FeedingModule",
    "Food",
    "Item",
    "ModuleConfidences",
    "ParticipantProfile",
    "Plate",
    "PlateExecutor",
    "SimulatedParticipant",
    "correct_parameters",
    "execute_attempt",
    "generate_plate",
    "sample_profiles",
    "write_png",
]
