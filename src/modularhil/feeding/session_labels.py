"""Calibration labels from session logs: every answered question labels the output
the module had when it was asked.

A person's answer is the ground truth for the output they were shown, so a lab's
first sessions (real, or simulated ones in the same log format) give each module
(raw score, agreed?) instances in the lab's own conditions. For each
:class:`~modularhil.events.QueryEvent` the module's output is the last
:class:`~modularhil.events.ForwardPass` output of that module before the question
(the same value the query event keeps as ``previous_output``), and:

=====================  ===========================  =====================================
module                 raw score (as calibrated)    agrees with the answer when
=====================  ===========================  =====================================
``food_type``          top score of ``ranked`` (%)  the same food
``bounding_box``       ``score``                    the same food and IoU >= 0.5
``skill``              top score of ``ranked`` (%)  the same skill
``skill_parameters``   log10 ``variance``           both points within 10% of the crop's
                       (:func:`variance_score`)     diagonal (pairing: :func:`point_pairs`)
=====================  ===========================  =====================================

The labels become rows of the calibration toolkit's long format exactly as
:mod:`modularhil.feeding.calibration_data` makes them from the plate world (label
modules: the ranked top-5 / top-3 with the answer as ground truth; score-only
modules: one row with a success flag), so the interval rule is fitted the same way.

No label comes from: an unanswered question; a module that had no output (no box,
no ranking, no parameters; a skill without a box to crop); an output without its raw
score in the log; a reused correction (``retrieved``: its score is a similarity, and
its confidence is 1 by rule) or the heterogeneity study's injected fault (its
confidence is fixed).

Only asked outputs get labels, so the labels are a biased sample of what a module
outputs: :class:`SessionLabels` also counts every model output the forward passes
logged, which measures how (see :meth:`SessionLabels.bias`).
"""

from __future__ import annotations

import csv
import json
import math
import sqlite3
from collections import Counter
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from modularhil.feeding.confidence import ModuleConfidences, variance_score
from modularhil.feeding.modules import MODULES, OUTPUT_KEY, FeedingModule
from modularhil.interfaces.sessionlog import NotASessionLog, open_read_only

BOX_IOU = 0.5
"""A box answer agrees with the module's box at IoU >= this (and the same food)."""
POINT_TOLERANCE = 0.10
"""Points agree when each is within this fraction of the crop's diagonal."""
MIN_INSTANCES = 10
"""Default minimum of labelled instances per module before a calibration is fitted."""
TOP_K: dict[FeedingModule, int] = {FeedingModule.FOOD_TYPE: 5, FeedingModule.SKILL: 3}
"""Ranked candidates kept per label-module instance (as the plate-world data keeps)."""
UNSURE_BELOW = 0.5
"""A confidence below this counts as 'unsure' in the selection-bias measure."""
ALWAYS_METHODS = ("always",)
"""Study methods that ask every module (Query-For-All): their labels are not chosen
by the confidences."""

Box = tuple[float, float, float, float]


class SessionLabelError(ValueError):
    """A session log cannot give labels (missing, not a session log, unreadable)."""


# -- agreement ---------------------------------------------------------------------------
def _box(value: Any) -> Box | None:
    if not isinstance(value, Sequence) or isinstance(value, str) or len(value) != 4:
        return None
    try:
        x1, y1, x2, y2 = (float(v) for v in value)
    except (TypeError, ValueError):
        return None
    if not all(math.isfinite(v) for v in (x1, y1, x2, y2)):
        return None
    return min(x1, x2), min(y1, y2), max(x1, x2), max(y1, y2)


def _points(value: Any) -> Box | None:
    """Two points ``[x1, y1, x2, y2]`` as given (their order matters: no sorting)."""
    if not isinstance(value, Sequence) or isinstance(value, str) or len(value) != 4:
        return None
    try:
        pts = tuple(float(v) for v in value)
    except (TypeError, ValueError):
        return None
    return (pts[0], pts[1], pts[2], pts[3]) if all(math.isfinite(v) for v in pts) else None


def iou(a: Sequence[float], b: Sequence[float]) -> float:
    """Intersection over union of two boxes ``[x1, y1, x2, y2]`` (corners in any order)."""
    ba, bb = _box(a), _box(b)
    if ba is None or bb is None:
        raise ValueError(f"not boxes: {a!r}, {b!r}")
    w = min(ba[2], bb[2]) - max(ba[0], bb[0])
    h = min(ba[3], bb[3]) - max(ba[1], bb[1])
    inter = max(0.0, w) * max(0.0, h)
    union = (ba[2] - ba[0]) * (ba[3] - ba[1]) + (bb[2] - bb[0]) * (bb[3] - bb[1]) - inter
    return inter / union if union > 0 else 0.0


ORDERED_SKILLS = ("scoop",)
"""Skills whose two points are ordered (scoop: start, then end). Skewer and twirl
points are not: the execution reads a skewer's direction modulo 180 degrees and a
twirl's midpoint only, so a person may tap them either way round."""


def point_pairs(skill: str | None, output: Sequence[float], answer: Sequence[float]) -> float:
    """The larger of the two point distances under the pairing that fits the skill:
    in order for a scoop; for skewer and twirl, whichever of the two pairings
    (in order, or swapped) makes the larger distance smaller."""
    o = [float(v) for v in output]
    a = [float(v) for v in answer]
    direct = max(math.dist(o[0:2], a[0:2]), math.dist(o[2:4], a[2:4]))
    if skill in ORDERED_SKILLS:
        return direct
    swapped = max(math.dist(o[0:2], a[2:4]), math.dist(o[2:4], a[0:2]))
    return min(direct, swapped)


def points_agree(
    skill: str | None, box: Sequence[float], output: Sequence[float], answer: Sequence[float]
) -> bool:
    """Both points within :data:`POINT_TOLERANCE` of the crop's diagonal. The crop is
    the box the points were asked on; its diagonal is taken from the box itself (a
    box inside the picture is its crop, and the log keeps no picture size)."""
    b = _box(box)
    if b is None:
        raise ValueError(f"not a box: {box!r}")
    diagonal = math.hypot(b[2] - b[0], b[3] - b[1])
    return point_pairs(skill, output, answer) <= POINT_TOLERANCE * diagonal


def agrees(module: str, output: Mapping[str, Any], answer: Mapping[str, Any]) -> bool:
    """Whether the person's answer confirms the module's output (module docstring)."""
    m = FeedingModule(module)
    key = OUTPUT_KEY[m]
    mine, theirs = output.get(key), answer.get(key)
    if m is FeedingModule.BOUNDING_BOX:
        if output.get("food") != answer.get("food"):
            return False  # a box around another food: M1's food was not the one to take
        a, b = _box(mine), _box(theirs)
        if a is None or b is None:
            return False  # "no such item" cannot confirm a box
        return iou(a, b) >= BOX_IOU
    if m is FeedingModule.SKILL_PARAMETERS:
        box, p, q = _box(output.get("box")), _points(mine), _points(theirs)
        if box is None or p is None or q is None:
            return False
        return points_agree(output.get("skill"), box, p, q)
    return mine is not None and mine == theirs


# -- raw scores ----------------------------------------------------------------------------
@dataclass(frozen=True)
class RawOutput:
    """A module's output as the calibration sees it: its raw score and candidates."""

    score: float
    candidates: tuple[tuple[str, float], ...] = ()


def raw_output(module: str, output: Any) -> RawOutput | str:
    """The raw score (and ranked candidates) of a model output, or why there is none:
    ``no output``, ``no raw score``, ``retrieved`` or ``injected fault``."""
    m = FeedingModule(module)
    if not isinstance(output, Mapping):
        return "no output"
    if output.get("injected_fault"):
        return "injected fault"
    if m in TOP_K:
        if output.get("retrieved"):
            return "retrieved"
        if output.get(OUTPUT_KEY[m]) is None:
            return "no output"
        if m is FeedingModule.SKILL and output.get("box") is None:
            return "no output"  # no crop: the skill was chosen on the whole plate
        ranked = output.get("ranked")
        if not isinstance(ranked, Sequence) or not ranked:
            return "no raw score"
        cands = []
        for r in ranked[: TOP_K[m]]:
            if not isinstance(r, Sequence) or len(r) != 2 or not isinstance(r[1], int | float):
                return "no raw score"
            if isinstance(r[1], bool) or not math.isfinite(r[1]):
                return "no raw score"
            cands.append((str(r[0]), float(r[1])))
        if cands[0][0] != output.get(OUTPUT_KEY[m]):
            return "no raw score"  # the output is not the ranking's top: not its score
        return RawOutput(cands[0][1], tuple(cands))
    if output.get(OUTPUT_KEY[m]) is None:
        return "no output"
    raw = output.get("score" if m is FeedingModule.BOUNDING_BOX else "variance")
    if not isinstance(raw, int | float) or isinstance(raw, bool) or not math.isfinite(raw):
        return "no raw score"
    if m is FeedingModule.SKILL_PARAMETERS:
        return RawOutput(variance_score(float(raw)))
    return RawOutput(float(raw))


# -- labels --------------------------------------------------------------------------------
@dataclass(frozen=True)
class SessionLabel:
    """One answered question about a model output."""

    module: str
    session: str
    method: str
    bite: int
    t: int
    score: float
    """The raw score as the module's calibrator takes it (M4: log10 variance)."""
    agreed: bool
    confidence: float
    """The calibrated confidence the module had when it was asked."""
    candidates: tuple[tuple[str, float], ...] = ()
    truth: str | None = None
    """Label modules: the person's answer (the ground truth)."""

    @property
    def instance(self) -> str:
        return f"{self.session}/{self.bite}/{self.t}"

    def rows(self) -> list[dict[str, Any]]:
        """This label as rows of the calibration toolkit's long format."""
        if self.candidates:
            return [
                {
                    "module": self.module,
                    "instance": self.instance,
                    "rank": r,
                    "candidate": label,
                    "score": score,
                    "ground_truth": self.truth,
                    "success": "",
                }
                for r, (label, score) in enumerate(self.candidates, start=1)
            ]
        return [
            {
                "module": self.module,
                "instance": self.instance,
                "rank": 1,
                "candidate": "",
                "score": self.score,
                "ground_truth": "",
                "success": int(self.agreed),
            }
        ]


@dataclass(frozen=True)
class ModuleBias:
    """How a module's labelled outputs differ from all its logged outputs."""

    outputs: int
    labelled: int
    unsure_all: float | None
    unsure_labelled: float | None
    mean_score_all: float | None
    mean_score_labelled: float | None
    from_always: int


@dataclass
class SessionLabels:
    """The labels of a log, what was skipped and why, and every model output seen."""

    labels: list[SessionLabel] = field(default_factory=list)
    skipped: Counter[tuple[str, str]] = field(default_factory=Counter)
    """(module, reason) -> questions that gave no label."""
    outputs: dict[str, list[tuple[float, float]]] = field(default_factory=dict)
    """module -> (raw score, confidence) of every model output the forward passes logged."""
    sessions: Counter[str] = field(default_factory=Counter)
    """method -> sessions read."""

    def of(self, module: str) -> list[SessionLabel]:
        return [x for x in self.labels if x.module == module]

    def counts(self) -> dict[str, int]:
        """Labelled instances per module (every module, zeros included)."""
        c = Counter(x.module for x in self.labels)
        return {m.value: c.get(m.value, 0) for m in MODULES}

    def rows(self) -> list[dict[str, Any]]:
        return [row for x in self.labels for row in x.rows()]

    def bias(self, module: str) -> ModuleBias:
        """Labelled vs all outputs of ``module``: the share the confidences called
        unsure, and the mean raw score (the selection bias of asking)."""
        alls = self.outputs.get(module, [])
        mine = self.of(module)

        def share(xs: Sequence[float]) -> float | None:
            known = [c for c in xs if math.isfinite(c)]
            return sum(c < UNSURE_BELOW for c in known) / len(known) if known else None

        def mean(xs: Sequence[float]) -> float | None:
            return math.fsum(xs) / len(xs) if xs else None

        return ModuleBias(
            outputs=len(alls),
            labelled=len(mine),
            unsure_all=share([c for _, c in alls]),
            unsure_labelled=share([x.confidence for x in mine]),
            mean_score_all=mean([s for s, _ in alls]),
            mean_score_labelled=mean([x.score for x in mine]),
            from_always=sum(x.method in ALWAYS_METHODS for x in mine),
        )

    def below(self, minimum: int) -> dict[str, int]:
        """Modules with fewer than ``minimum`` labels (module -> count)."""
        return {m: n for m, n in self.counts().items() if n < minimum}

    def without_successes(self) -> list[str]:
        """Score-only modules none of whose labelled outputs agreed: the interval rule
        builds I_top from the successes, so it cannot be fitted."""
        out = []
        for m in (FeedingModule.BOUNDING_BOX, FeedingModule.SKILL_PARAMETERS):
            mine = self.of(m)
            if mine and not any(x.agreed for x in mine):
                out.append(m.value)
        return out

    def write_csv(self, path: str | Path) -> Path:
        """One row per label, with where it came from (for auditing the labels)."""
        p = Path(path)
        cols = ("module", "session", "method", "bite", "t", "score", "agreed", "confidence")
        with p.open("w", newline="", encoding="utf-8") as f:
            w = csv.writer(f)
            w.writerow([*cols, "truth"])
            for x in self.labels:
                w.writerow([*(getattr(x, c) for c in cols), x.truth or ""])
        return p


def labels_from_events(
    events: Iterable[tuple[int, Mapping[str, Any]]],
    session: str,
    method: str,
    into: SessionLabels | None = None,
) -> SessionLabels:
    """Labels of one session from its logged events, as (bite, event dict) in order."""
    out = into if into is not None else SessionLabels()
    names = {m.value for m in MODULES}
    last: dict[tuple[int, str], Any] = {}  # (bite, module) -> its last model output
    answered: set[tuple[int, str]] = set()  # modules whose output is now a person's answer
    for bite, e in events:
        kind = e.get("type")
        if kind == "forward":
            outputs, confs = e.get("outputs") or {}, e.get("confidences") or {}
            for m in e.get("recomputed") or list(outputs):
                if m not in names:
                    continue
                if (bite, m) in answered:
                    last[(bite, m)] = None  # the cached answer, not a model output
                    continue
                last[(bite, m)] = outputs.get(m)
                raw = raw_output(m, outputs.get(m))
                if isinstance(raw, RawOutput):
                    c = confs.get(m)
                    seen = float(c) if isinstance(c, int | float) else math.nan
                    out.outputs.setdefault(m, []).append((raw.score, seen))
        elif kind == "new_state":
            answered = {k for k in answered if k[0] != bite}
        elif kind == "unanswered":
            if e.get("module") in names:
                out.skipped[(str(e["module"]), "unanswered")] += 1
        elif kind == "query":
            m = str(e.get("module"))
            if m not in names:
                continue
            was_answer = (bite, m) in answered
            # the forward pass's output; a log without one keeps it in the query event
            output = last[(bite, m)] if (bite, m) in last else e.get("previous_output")
            answered.add((bite, m))
            for d in e.get("invalidated") or []:
                answered.discard((bite, str(d)))
            if was_answer:
                out.skipped[(m, "asked about an answer")] += 1
                continue
            raw = raw_output(m, output)
            if isinstance(raw, str):
                out.skipped[(m, raw)] += 1
                continue
            answer = e.get("answer")
            if not isinstance(answer, Mapping) or not isinstance(output, Mapping):
                out.skipped[(m, "unreadable answer")] += 1
                continue
            truth = None
            if raw.candidates:
                value = answer.get(OUTPUT_KEY[FeedingModule(m)])
                if not isinstance(value, str):
                    out.skipped[(m, "unreadable answer")] += 1
                    continue
                truth = value
            conf = e.get("previous_confidence")
            out.labels.append(
                SessionLabel(
                    module=m,
                    session=session,
                    method=method,
                    bite=int(bite),
                    t=int(e.get("t", 0)),
                    score=raw.score,
                    agreed=agrees(m, output, answer),
                    confidence=float(conf) if isinstance(conf, int | float) else math.nan,
                    candidates=raw.candidates,
                    truth=truth,
                )
            )
    return out


def _connect(path: Path) -> sqlite3.Connection:
    """Read-only: labelling never changes (or locks out) a study being logged."""
    try:
        return open_read_only(path)
    except NotASessionLog as e:
        raise SessionLabelError(str(e)) from None


def read_session_labels(path: str | Path, methods: Sequence[str] | None = None) -> SessionLabels:
    """The labels of every session in a log (only sessions of ``methods`` if given)."""
    p = Path(path)
    con = _connect(p)
    out = SessionLabels()
    try:
        sessions = con.execute("SELECT id, method FROM sessions ORDER BY started, id").fetchall()
        for sid, method in sessions:
            if methods is not None and method not in methods:
                continue
            out.sessions[str(method)] += 1
            rows = con.execute(
                "SELECT bite, data FROM events WHERE session = ? ORDER BY seq", (sid,)
            )
            events = ((int(b), json.loads(d)) for b, d in rows)
            labels_from_events(events, str(sid), str(method), out)
    except (sqlite3.DatabaseError, ValueError) as e:
        raise SessionLabelError(f"{p}: cannot read the session log ({e})") from None
    finally:
        con.close()
    return out


# -- fitting and the report ---------------------------------------------------------------
def fit_session_confidences(labels: SessionLabels, rule: str = "paper") -> ModuleConfidences:
    """The interval rule per module on the labels, fitted exactly as
    :func:`~modularhil.feeding.calibration_data.fit_confidences` fits plate-world rows
    (``rule``: the interval rule's reading the calibration is saved with)."""
    from modularhil.feeding.calibration_data import fit_confidences

    return fit_confidences(labels.rows(), rule=rule)


SELECTION_BIAS = (
    "Only asked outputs get labels, so the labels are not a random sample of what a "
    "module outputs. Which outputs were asked depended on the method and on the "
    "calibration in use during the sessions: confidence-driven methods (ours, "
    "confidence) ask mostly where a module was unsure, so the labels over-represent "
    "outputs the old calibration called unsure and under-represent the confident "
    "ones, and the refitted intervals describe those outputs rather than all of them. "
    "A module downstream is asked only in bites that reached it, after the modules "
    "above were settled; failed attempts add questions, so hard items weigh more; and "
    "outputs replaced by a reused correction give no label, so M1 and M3 labels come "
    "mostly from plates unlike earlier ones. Always-query sessions ask every module of "
    "every bite whatever its confidence and are the least biased; never-query "
    "sessions give no labels."
)
"""The selection-bias statement every report carries (with the numbers of the log)."""


def _pct(x: float | None) -> str:
    return "n/a" if x is None else f"{100 * x:.0f}%"


def _num(x: float | None) -> str:
    return "n/a" if x is None else f"{x:.4g}"


def _interval(iv: Sequence[float] | None) -> str:
    return "none" if iv is None else f"[{iv[0]:.4g}, {iv[1]:.4g}]"


def calibration_report(
    labels: SessionLabels,
    confidences: ModuleConfidences,
    *,
    source: str,
    minimum: int,
    extra: Mapping[str, Mapping[str, Any]] | None = None,
) -> str:
    """The Markdown report written next to the calibration: per module the labelled
    instances, what was skipped, the fitted intervals, the selection bias measured on
    the log, and the fit's in-sample reliability (``extra``: another calibrator's
    reliability and file per module)."""
    from modularhil.calibration import brier_score, expected_calibration_error

    params = confidences.describe()
    sessions = ", ".join(f"{n} {m}" for m, n in sorted(labels.sessions.items())) or "none"
    lines = [
        "# Calibration from session labels",
        "",
        f"Source: `{source}` ({sessions} sessions). Minimum labelled instances per "
        f"module: {minimum}.",
        "",
        "| module | labels | agreed | from always-query | I_top | I_second | ECE | Brier |",
        "|---|---:|---:|---:|---|---|---:|---:|",
    ]
    for m in MODULES:
        mine = labels.of(m)
        b = labels.bias(m)
        scores = [x.score for x in mine]
        correct = [x.agreed for x in mine]
        ece = brier = None
        if scores:
            conf = confidences.calibrators[m].transform(scores)
            ece, brier = expected_calibration_error(conf, correct), brier_score(conf, correct)
        p = params[m.value]
        lines.append(
            f"| {m.value} | {len(mine)} | {sum(correct)} | {b.from_always} | "
            f"{_interval(p['top_interval'])} | {_interval(p['second_interval'])} | "
            f"{_num(ece)} | {_num(brier)} |"
        )
    lines += [
        "",
        "ECE and Brier score are in-sample: the interval rule's 0/1 confidence against "
        "agreement, on the labels it was fitted to. For food_type and skill the rule "
        "uses the top and second scores (as the paper does); agreement is what the "
        "reliability is measured on.",
        "",
        "## Selection bias",
        "",
        SELECTION_BIAS,
        "",
        "Measured on this log (a model output is unsure when its calibrated confidence "
        f"was below {UNSURE_BELOW:g}; scores are raw, skill_parameters' is log10 variance):",
        "",
        "| module | model outputs logged | labelled | unsure: all outputs | unsure: labelled "
        "| mean score: all | mean score: labelled |",
        "|---|---:|---:|---:|---:|---:|---:|",
    ]
    for m in MODULES:
        b = labels.bias(m)
        lines.append(
            f"| {m.value} | {b.outputs} | {b.labelled} | {_pct(b.unsure_all)} | "
            f"{_pct(b.unsure_labelled)} | {_num(b.mean_score_all)} | "
            f"{_num(b.mean_score_labelled)} |"
        )
    lines += [
        "",
        "bounding_box labels compare the person's box with the module's, not with the "
        "truth: a module box around another item of the right food disagrees with a "
        "person who boxed a different item, so some of its failure scores are scores "
        "of correct boxes.",
    ]
    skipped = sorted(labels.skipped.items())
    lines += ["", "## Questions that gave no label", ""]
    if skipped:
        lines += [f"- {m}: {n} x {reason}" for (m, reason), n in skipped]
        lines += [
            "",
            "A `retrieved` output is a reused correction (its score is a similarity and "
            "its confidence 1 by rule); an `injected fault` is the heterogeneity study's "
            "faulty detector; `no output` means the module had nothing to show; "
            "`no raw score` means the log lacks the raw score.",
        ]
    else:
        lines.append("None.")
    if extra:
        lines += ["", "## Other calibrator", ""]
        for name, info in extra.items():
            lines.append(f"- {name}: " + ", ".join(f"{k} {v}" for k, v in info.items()))
    lines += [
        "",
        "Use it: `modularhil feeding run --calibration feeding_calibration.json ...`.",
        "",
    ]
    return "\n".join(lines)
