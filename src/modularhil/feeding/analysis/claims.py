"""The paper's user-study claims as data, and their verdicts on a simulated study.

Each :class:`Claim` is one comparison the paper states ("Our method ... lower
mental/physical workload than Always Query"): which of its three studies (plates,
methods, heterogeneity), the metric (objective, or a questionnaire item), the two
methods, the expected direction of ``ours`` against the other, whether the paper
says the difference is significant (Wilcoxon signed-rank, alpha 0.05), and its
wording. :func:`evaluate_claims` reads a study summary
(:func:`modularhil.feeding.study.study_summary`) and gives each claim that applies
to the design a :class:`ClaimResult`: the means, the effect size, p and a verdict
(rules: :func:`verdict`; docs/study-report.md).

In simulation the questionnaire items are MODELLED (simulated participants, not
data; docs/participant-model.md): their verdicts say what the Likert response model
implies, never what people would answer.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import asdict, dataclass
from typing import Any, Literal

import numpy as np

from modularhil.feeding.analysis.power import EffectSize, effect_size
from modularhil.feeding.analysis.statistics import ALPHA, METRICS, SUBJECTIVE, per_plate

Direction = Literal["lower", "higher"]
Verdict = Literal["supported", "direction only", "contradicted", "not supported", "not measured"]
VERDICTS: tuple[Verdict, ...] = (
    "supported",
    "direction only",
    "not supported",
    "contradicted",
    "not measured",
)
VERDICT_CODES: dict[str, str] = {
    "supported": "S",
    "direction only": "D",
    "not supported": "N",
    "contradicted": "C",
    "not measured": "-",
}


@dataclass(frozen=True)
class PaperStudy:
    """One of the paper's three user studies: its design."""

    name: str
    title: str
    plates: tuple[str, ...]
    methods: tuple[str, ...]
    heterogeneity: bool
    participants: int


STUDIES: dict[str, PaperStudy] = {
    s.name: s
    for s in (
        PaperStudy(
            "in-lab",
            "In-lab real-robot user study",
            ("savory-salad", "thanksgiving"),
            ("ours", "never", "always"),
            False,
            10,
        ),
        PaperStudy(
            "heterogeneity",
            "In-lab study with module heterogeneity",
            ("savory-salad",),
            ("ours", "confidence"),
            True,
            10,
        ),
        PaperStudy(
            "in-home",
            "In-home real-robot user study",
            ("mixed-salad",),
            ("ours", "never", "always"),
            False,
            2,
        ),
    )
}


@dataclass(frozen=True)
class Claim:
    """One stated comparison: ``a`` (ours) is ``direction`` than ``b`` on ``metric``."""

    id: str
    study: str
    metric: str
    a: str
    b: str
    direction: Direction
    significant: bool
    """Whether the paper says the difference is significant (alpha 0.05)."""
    wording: str
    """The paper's words for it."""
    reading: str = ""
    """How the wording was mapped to a metric, where that took a choice."""

    @property
    def kind(self) -> str:
        return "questionnaire" if self.metric in SUBJECTIVE else "objective"

    @property
    def sign(self) -> int:
        """The expected sign of mean(a) - mean(b)."""
        return -1 if self.direction == "lower" else 1

    def to_dict(self) -> dict[str, Any]:
        return {**asdict(self), "kind": self.kind}


_LAB = "in-lab"
_HET = "heterogeneity"
_HOME = "in-home"
_LAB_SAT = "Our method achieved the highest user satisfaction"
_HOME_SAT = "In general, our method achieves the best user satisfaction score"
_HOME_WORK = (
    "the mental/physical demand and effort of our method are lower compared to Always Query"
)
_HET_ALL = (
    "Our method achieved significantly higher task performance, lower workload, and "
    "higher satisfaction than Confidence Query"
)
CLAIMS: tuple[Claim, ...] = (
    Claim(
        "lab-satisfaction-never",
        _LAB,
        "satisfaction",
        "ours",
        "never",
        "higher",
        False,
        _LAB_SAT,
        "highest: above each baseline (this row: Never Query)",
    ),
    Claim(
        "lab-satisfaction-always",
        _LAB,
        "satisfaction",
        "ours",
        "always",
        "higher",
        False,
        _LAB_SAT,
        "highest: above each baseline (this row: Always Query)",
    ),
    Claim(
        "lab-demand-always",
        _LAB,
        "mental_physical_demand",
        "ours",
        "always",
        "lower",
        True,
        "significantly lower mental/physical workload than Always Query",
    ),
    Claim(
        "lab-success-never",
        _LAB,
        "subjective_success",
        "ours",
        "never",
        "higher",
        False,
        "higher subjective success than Never Query",
        "'significantly' is read as qualifying the workload claim only",
    ),
    Claim(
        "lab-queries-always",
        _LAB,
        "queries_per_plate",
        "ours",
        "always",
        "lower",
        False,
        "Our method is more efficient than Always Query",
        "efficient: fewer queries per plate",
    ),
    Claim(
        "lab-bites-never",
        _LAB,
        "successful_bites_per_plate",
        "ours",
        "never",
        "higher",
        False,
        "with higher task success than Never Query",
    ),
    Claim(
        "het-bites-confidence",
        _HET,
        "successful_bites_per_plate",
        "ours",
        "confidence",
        "higher",
        True,
        _HET_ALL,
        "task performance: successful bites per plate",
    ),
    Claim(
        "het-demand-confidence",
        _HET,
        "mental_physical_demand",
        "ours",
        "confidence",
        "lower",
        True,
        _HET_ALL,
        "workload, subjective: mental/physical demand",
    ),
    Claim(
        "het-queries-confidence",
        _HET,
        "queries_per_plate",
        "ours",
        "confidence",
        "lower",
        True,
        _HET_ALL,
        "workload, objective (querying workload): queries per plate",
    ),
    Claim(
        "het-satisfaction-confidence",
        _HET,
        "satisfaction",
        "ours",
        "confidence",
        "higher",
        True,
        _HET_ALL,
    ),
    Claim(
        "home-demand-always",
        _HOME,
        "mental_physical_demand",
        "ours",
        "always",
        "lower",
        False,
        _HOME_WORK,
    ),
    Claim(
        "home-effort-always",
        _HOME,
        "effort",
        "ours",
        "always",
        "lower",
        False,
        _HOME_WORK,
    ),
    Claim(
        "home-success-never",
        _HOME,
        "subjective_success",
        "ours",
        "never",
        "higher",
        False,
        "users rated our method as more successful compared to Never Query",
    ),
    Claim(
        "home-satisfaction-never",
        _HOME,
        "satisfaction",
        "ours",
        "never",
        "higher",
        False,
        _HOME_SAT,
        "best: above each baseline (this row: Never Query)",
    ),
    Claim(
        "home-satisfaction-always",
        _HOME,
        "satisfaction",
        "ours",
        "always",
        "higher",
        False,
        _HOME_SAT,
        "best: above each baseline (this row: Always Query)",
    ),
)
"""The paper's user-study claims (section "User Studies"), one comparison each."""


def verdict(
    direction: Direction,
    difference: float | None,
    p: float | None,
    significant: bool,
    alpha: float = ALPHA,
) -> Verdict:
    """The verdict of a claim from the measured ``difference`` (mean of ours minus
    mean of the other) and its test's ``p`` (None: undefined, no differences).

    supported: the expected direction, and p < alpha where the paper says
    "significantly"; direction only: the expected direction, but not significant
    where the paper says it is; contradicted: the opposite direction with p < alpha;
    not supported: otherwise (no difference, or the opposite direction without
    significance); not measured: no difference could be computed."""
    if difference is None or not np.isfinite(difference):
        return "not measured"
    sig = p is not None and p < alpha
    expected = -1 if direction == "lower" else 1
    observed = int(np.sign(difference))
    if observed == expected:
        return "supported" if sig or not significant else "direction only"
    if observed == -expected and sig:
        return "contradicted"
    return "not supported"


@dataclass(frozen=True)
class ClaimResult:
    """A claim measured on one simulated study."""

    claim: Claim
    verdict: Verdict
    mean_a: float | None
    mean_b: float | None
    p: float | None
    n: int
    effect: EffectSize | None
    """None when the per-participant values were not given."""
    design: str
    """``same design`` or how the simulated design differs from the paper's study."""
    modelled: bool
    """The metric is a modelled questionnaire item (simulated participants)."""
    note: str = ""

    @property
    def difference(self) -> float | None:
        if self.mean_a is None or self.mean_b is None:
            return None
        return self.mean_a - self.mean_b

    def to_dict(self) -> dict[str, Any]:
        return {
            **self.claim.to_dict(),
            "verdict": self.verdict,
            "mean_a": self.mean_a,
            "mean_b": self.mean_b,
            "difference": self.difference,
            "p": self.p,
            "n": self.n,
            "effect": None if self.effect is None else self.effect.to_dict(),
            "design": self.design,
            "modelled": self.modelled,
            "note": self.note,
        }


def applicable(plates: Sequence[str], methods: Sequence[str], heterogeneity: bool) -> list[Claim]:
    """The claims a simulated design can test: the paper's study has the same
    heterogeneity setting and shares a plate with it, and both methods were run."""
    out = []
    for c in CLAIMS:
        s = STUDIES[c.study]
        if s.heterogeneity != heterogeneity or not set(s.plates) & set(plates):
            continue
        if c.a in methods and c.b in methods:
            out.append(c)
    return out


def design_note(study: PaperStudy, plates: Sequence[str], participants: int) -> str:
    """``same design`` or how the simulated design differs from ``study``'s."""
    diffs = []
    if set(plates) != set(study.plates):
        diffs.append(f"plates {', '.join(plates)} (paper: {', '.join(study.plates)})")
    if participants != study.participants:
        diffs.append(f"{participants} participants (paper: {study.participants})")
    return "same design" if not diffs else "; ".join(diffs)


def participant_values(
    summary: Mapping[str, Any], rows: Iterable[Mapping[str, Any]] | None = None
) -> dict[str, dict[str, dict[str, float]]]:
    """metric -> method -> participant -> value, as the summary's tests pair them:
    the objective metrics from the bite ``rows`` (mean over a participant's plates),
    the questionnaire items from the summary's modelled answers."""
    out: dict[str, dict[str, dict[str, float]]] = defaultdict(lambda: defaultdict(dict))
    if rows is not None:
        cells: dict[tuple[str, str], list[Mapping[str, float]]] = defaultdict(list)
        for (part, method, _plate), v in per_plate(rows).items():
            cells[(part, method)].append(v)
        for (part, method), vs in cells.items():
            for x in METRICS:
                out[x][method][part] = float(np.mean([v[x] for v in vs]))
    answers = (summary.get("questionnaire") or {}).get("answers") or []
    for r in answers:
        for x in SUBJECTIVE:
            if r.get(x) is not None:
                out[x][str(r["method"])][str(r["participant"])] = float(r[x])
    return {k: dict(v) for k, v in out.items()}


def paired(
    values: Mapping[str, Mapping[str, Mapping[str, float]]], metric: str, a: str, b: str
) -> tuple[list[float], list[float]]:
    """The values of the participants with both methods (sorted by participant, as
    :func:`~modularhil.feeding.analysis.statistics.summarise` pairs them)."""
    va, vb = values.get(metric, {}).get(a, {}), values.get(metric, {}).get(b, {})
    parts = sorted(set(va) & set(vb))
    return [va[p] for p in parts], [vb[p] for p in parts]


def _find_test(summary: Mapping[str, Any], metric: str, a: str, b: str) -> Mapping[str, Any] | None:
    tests: Sequence[Mapping[str, Any]] = summary.get("tests", [])
    for t in tests:
        if t.get("metric") == metric and {t.get("a"), t.get("b")} == {a, b}:
            return t  # the test is two-sided: the order of a and b does not matter
    return None


def _mean(summary: Mapping[str, Any], method: str, metric: str) -> float | None:
    stats = summary.get("methods", {}).get(method, {}).get(metric)
    if not isinstance(stats, Mapping) or stats.get("mean") is None:
        return None
    return float(stats["mean"])


def evaluate_claim(
    claim: Claim,
    summary: Mapping[str, Any],
    design: str = "same design",
    values: Mapping[str, Mapping[str, Mapping[str, float]]] | None = None,
    alpha: float = ALPHA,
) -> ClaimResult:
    """``claim`` measured on ``summary``: means and p from the summary, the effect
    size from the per-participant ``values`` (:func:`participant_values`)."""
    mean_a, mean_b = _mean(summary, claim.a, claim.metric), _mean(summary, claim.b, claim.metric)
    stats = summary.get("methods", {}).get(claim.a, {}).get(claim.metric)
    modelled = bool(isinstance(stats, Mapping) and stats.get("modelled"))
    test = _find_test(summary, claim.metric, claim.a, claim.b)
    p = None if test is None or test.get("p") is None else float(test["p"])
    n = 0 if test is None else int(test.get("n", 0))
    effect = None
    if values is not None:
        xa, xb = paired(values, claim.metric, claim.a, claim.b)
        if xa:
            effect = effect_size(xa, xb)
    note = ""
    if mean_a is None or mean_b is None:
        v: Verdict = "not measured"
        note = f"{claim.metric} is not in the summary for both methods"
    else:
        v = verdict(claim.direction, mean_a - mean_b, p, claim.significant, alpha)
        if test is None:
            note = "no test between the two methods in the summary"
        elif p is None:
            note = "every paired difference is zero (the test is undefined)"
    return ClaimResult(claim, v, mean_a, mean_b, p, n, effect, design, modelled, note)


def evaluate_claims(
    summary: Mapping[str, Any],
    config: Any,
    rows: Iterable[Mapping[str, Any]] | None = None,
    alpha: float = ALPHA,
) -> list[ClaimResult]:
    """Every claim of the paper that applies to ``config``'s design (a
    :class:`~modularhil.feeding.study.StudyConfig`, or its dict), measured on
    ``summary``. ``rows`` (the bite rows) give the objective effect sizes."""
    cfg = config.to_dict() if hasattr(config, "to_dict") else dict(config)
    plates, methods = tuple(cfg["plates"]), tuple(cfg["methods"])
    values = participant_values(summary, rows)
    out = []
    for c in applicable(plates, methods, bool(cfg.get("heterogeneity", False))):
        design = design_note(STUDIES[c.study], plates, int(cfg["participants"]))
        out.append(evaluate_claim(c, summary, design, values, alpha))
    return out


def claims_json(results: Sequence[ClaimResult], config: Any) -> dict[str, Any]:
    """``summary["claims"]``: the verdicts, and which of the paper's studies applied."""
    cfg = config.to_dict() if hasattr(config, "to_dict") else dict(config)
    studies = sorted({r.claim.study for r in results}, key=list(STUDIES).index)
    return {
        "studies": [
            {
                **asdict(STUDIES[s]),
                "design": design_note(STUDIES[s], cfg["plates"], int(cfg["participants"])),
            }
            for s in studies
        ],
        "alpha": ALPHA,
        "verdicts": {v: sum(r.verdict == v for r in results) for v in VERDICTS},
        "results": [r.to_dict() for r in results],
    }


def _num(x: float | None, fmt: str = ".2f") -> str:
    return "n/a" if x is None or not np.isfinite(x) else format(x, fmt)


def format_p(p: float | None, alpha: float = ALPHA) -> str:
    """``0.0312 *`` (significant), ``0.41``, or ``n/a`` (undefined)."""
    if p is None:
        return "n/a"
    return f"{p:.4f}{' *' if p < alpha else ''}"


def claims_markdown(results: Sequence[ClaimResult]) -> str:
    """The claims table: the paper's wording beside what the simulation measured."""
    if not results:
        return "No claim of the paper applies to this design.\n"
    lines = [
        "| finding | study | paper's wording | metric | measured means (a vs b) "
        "| effect size | p | verdict |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in results:
        c = r.claim
        sig = " (paper: significant)" if c.significant else ""
        metric = f"{c.metric}{' (MODELLED)' if r.modelled else ''}"
        means = f"{c.a} {_num(r.mean_a)} vs {c.b} {_num(r.mean_b)}; expected {c.direction}"
        if r.effect is None:
            effect = "n/a"
        else:
            from modularhil.feeding.analysis.power import format_effect

            effect = format_effect(r.effect)
        wording = c.wording + (f" [{c.reading}]" if c.reading else "")
        lines.append(
            f"| {c.id} | {c.study} | {wording}{sig} | {metric} | {means} | {effect} "
            f"| {format_p(r.p)} | **{r.verdict}** |"
        )
    return "\n".join(lines) + "\n"
