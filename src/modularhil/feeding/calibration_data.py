"""Calibration datasets from the plate world, built as the paper builds them.

For each calibration plate (seeds of their own, never the training or study ones),
at several stages of eating (items removed), with the ground truth the world keeps:

- M1: the ranked top-5 labels with percentages. The top label is right when its food
  is on the plate; otherwise the paper's substitution rule stores the highest-ranked
  candidate that is on the plate, or as a fallback a food of the plate, as the
  instance's ground truth (so every plate state contributes an entry).
- M2: for each food on the plate, every box the detector returns; a box is a success
  when the item it holds is of that food (the execution model's rule), else a
  failure. Success scores play the top-choice role, failure scores the second.
- M3: for each successful box, the label and crop, the top-3 skills with
  percentages and the true skill of the item in the box
  (:func:`~modularhil.feeding.execution.right_skill`: it depends on the item's
  form and size).
- M4: for the same boxes with the true skill, the MC-dropout variance (its log10:
  :func:`~modularhil.feeding.confidence.variance_score`); a success when
  the predicted parameters are within the execution model's tolerance.

The rows use the calibration toolkit's long format, so ``modularhil calibrate``
reads them too; :func:`fit_confidences` applies the interval rule per module.
"""

from __future__ import annotations

import csv
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from modularhil.calibration import IntervalCalibrator, parse_rows
from modularhil.calibration.dataset import COLUMNS
from modularhil.feeding.confidence import (
    DIRECTIONS,
    MODULES,
    ModuleConfidences,
    variance_score,
)
from modularhil.feeding.dynamics import mid_meal
from modularhil.feeding.execution import parameters_ok, right_skill
from modularhil.feeding.foods import PLATES
from modularhil.feeding.modules import FeedingModule
from modularhil.feeding.pipeline import Backends, crop, crop_box
from modularhil.feeding.plate import Plate, generate_plate

CALIBRATION_PLATE_SEEDS = 5_000


def calibration_plates(
    n_per_plate: int, plates: Sequence[str] = tuple(PLATES), seed: int = 0, stages: int = 2
) -> Iterable[tuple[str, Plate]]:
    """``n_per_plate`` arrangements of each plate, each at ``stages`` eating stages
    (between two stages, one or two failed attempts disturb the plate
    (:func:`~modularhil.feeding.dynamics.mid_meal`) and two items are eaten)."""
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0xCA1]))
    for name in plates:
        for k in range(n_per_plate):
            plate = generate_plate(name, CALIBRATION_PLATE_SEEDS + 1000 * int(seed) + k)
            for s in range(stages):
                yield f"{name}-{k}-{s}", plate
                visible = plate.visible_items()
                if len(visible) <= 1:
                    break
                if plate.scene is not None:  # a failed attempt or two moved things
                    plate = plate.with_scene(mid_meal(plate.scene, rng, (1, 2), (0, 0)))
                for _ in range(min(2, len(visible) - 1)):
                    visible = plate.visible_items()
                    plate = plate.without(visible[int(rng.integers(len(visible)))].index)


def build_rows(
    backends: Backends,
    plates: Iterable[tuple[str, Plate]],
    progress: Callable[[int], None] | None = None,
) -> list[dict[str, Any]]:
    """The long-format calibration rows of all four modules over ``plates``."""
    rows: list[dict[str, Any]] = []

    def label_rows(module: str, inst: str, ranked: Sequence[Any], truth: str, k: int) -> None:
        for r, cand in enumerate(ranked[:k], start=1):
            rows.append(
                {
                    "module": str(module),
                    "instance": inst,
                    "rank": r,
                    "candidate": cand.label,
                    "score": cand.score,
                    "ground_truth": truth,
                    "success": "",
                }
            )

    def score_row(module: str, inst: str, score: float, ok: bool) -> None:
        rows.append(
            {
                "module": str(module),
                "instance": inst,
                "rank": 1,
                "candidate": "",
                "score": score,
                "ground_truth": "",
                "success": int(ok),
            }
        )

    for n, (inst, plate) in enumerate(plates):
        on_plate = [f for f in plate.foods if plate.visible_items(f)]
        ranked = backends.food_type.identify(plate.image)
        if ranked:
            top = ranked[0].label
            if top in on_plate:
                truth = top
            else:
                present = [r.label for r in ranked if r.label in on_plate]
                truth = present[0] if present else (on_plate[0] if on_plate else top)
            label_rows(FeedingModule.FOOD_TYPE, inst, ranked, truth, 5)
        for food in on_plate:
            for j, det in enumerate(backends.boxes.detect(plate.image, food)):
                item = plate.item_in_box(det.box)
                ok = item is not None and item.food == food
                score_row(FeedingModule.BOUNDING_BOX, f"{inst}-{food}-{j}", float(det.score), ok)
                if not ok or item is None:
                    continue
                c = crop(plate.image, det.box)
                skill = right_skill(plate, item)
                ranked3 = backends.skills.choose(food, c)
                label_rows(FeedingModule.SKILL, f"{inst}-{food}-{j}", ranked3, skill, 3)
                x1, y1, _, _ = crop_box(det.box, plate.image.shape)
                size = (int(plate.image.shape[0]), int(plate.image.shape[1]))
                pred = backends.params.predict(skill, c, det.box, size)
                p = pred.params
                params = (p[0] + x1, p[1] + y1, p[2] + x1, p[3] + y1)
                ok4 = parameters_ok(plate, item, skill, params)
                score = variance_score(pred.variance)
                score_row(FeedingModule.SKILL_PARAMETERS, f"{inst}-{food}-{j}", score, ok4)
        if progress is not None:
            progress(n + 1)
    return rows


def write_rows(rows: Sequence[dict[str, Any]], path: str | Path) -> Path:
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    with p.open("w", newline="", encoding="utf-8") as f:
        w = csv.DictWriter(f, fieldnames=list(COLUMNS))
        w.writeheader()
        w.writerows(rows)
    return p


def fit_confidences(rows: Sequence[dict[str, Any]], rule: str = "paper") -> ModuleConfidences:
    """The paper's interval rule, fitted per module on the rows (read by ``rule``)."""
    data = parse_rows(rows)
    cals = {}
    for m in MODULES:
        if m not in data:
            raise ValueError(f"the calibration data has no rows for module {m.value!r}")
        cal = IntervalCalibrator(DIRECTIONS[m], rule).fit(data[m])
        cal.module = m.value
        cals[m.value] = cal
    return ModuleConfidences(cals)


def reading_counts(
    rows: Sequence[dict[str, Any]], confidences: ModuleConfidences
) -> dict[str, dict[str, int]]:
    """Per module, how the interval rule's two readings mark the calibration instances
    (their top-choice scores): ``instances``, ``beyond_top`` (on I_top's confident side:
    above it, below it for M4), and ``paper_confident`` / ``paper_not`` and
    ``one_sided_confident`` / ``one_sided_not``. The paper's reading gives the
    instances beyond I_top 0, the one-sided reading 1 (unless inside I_second)."""
    data = parse_rows(rows)
    paper, one_sided = confidences.with_rule("paper"), confidences.with_rule("one-sided")
    out: dict[str, dict[str, int]] = {}
    for m in MODULES:
        if m not in data:
            continue
        scores = data[m].top
        p = paper.calibrators[m].transform(scores) > 0.5
        o = one_sided.calibrators[m].transform(scores) > 0.5
        n = int(scores.size)
        out[m.value] = {
            "instances": n,
            "beyond_top": int(paper.calibrators[m].beyond_top(scores).sum()),
            "paper_confident": int(p.sum()),
            "paper_not": n - int(p.sum()),
            "one_sided_confident": int(o.sum()),
            "one_sided_not": n - int(o.sum()),
        }
    return out


READINGS_HEADER = (
    "module",
    "direction",
    "instances",
    "beyond I_top",
    "paper: confident",
    "paper: not",
    "one-sided: confident",
    "one-sided: not",
)


def reading_rows(counts: dict[str, dict[str, int]]) -> list[list[str]]:
    """:func:`reading_counts` as table rows under :data:`READINGS_HEADER`."""
    return [
        [
            m,
            DIRECTIONS[FeedingModule(m)],
            str(c["instances"]),
            str(c["beyond_top"]),
            str(c["paper_confident"]),
            str(c["paper_not"]),
            str(c["one_sided_confident"]),
            str(c["one_sided_not"]),
        ]
        for m, c in counts.items()
    ]


def readings_markdown(counts: dict[str, dict[str, int]]) -> str:
    """The two readings' counts as a Markdown section (for calibration_report.md)."""
    lines = [
        "## The interval rule's two readings",
        "",
        "Calibration instances (top-choice scores) each reading marks confident. "
        "'beyond I_top': on I_top's confident side (above it; below it for a "
        "lower-is-better score); the paper's reading gives them 0, the one-sided reading "
        "1 unless they lie inside I_second (docs/semantics.md#interval-rule).",
        "",
        "| " + " | ".join(READINGS_HEADER) + " |",
        "|" + "|".join("---" for _ in READINGS_HEADER) + "|",
    ]
    lines += ["| " + " | ".join(r) + " |" for r in reading_rows(counts)]
    return "\n".join(lines) + "\n"
