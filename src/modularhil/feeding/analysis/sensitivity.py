"""How much the modelled questionnaire findings depend on the Likert model's values.

The four questionnaire items of a simulated study come from the Likert response
model (:mod:`modularhil.feeding.likert`), whose parameters are anchors and
assumptions, not fits. A verdict that flips when one of them is halved or raised by
half says more about the model than about the methods. :func:`sensitivity` re-scores
the same simulated study under every one-at-a-time variation (each parameter times
0.5 and 1.5, the participants' experience unchanged) and re-evaluates the
questionnaire claims; a finding is robust when its verdict is the same under every
variation. The objective findings do not depend on the Likert model and are not
varied.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

from modularhil.feeding.analysis.claims import (
    VERDICT_CODES,
    Claim,
    ClaimResult,
    Verdict,
    evaluate_claim,
    participant_values,
)

FACTORS = (0.5, 1.5)
"""Each parameter at -50% and +50%."""


@dataclass(frozen=True)
class SensitivityRow:
    """One modelled finding under every variation: parameter -> verdict per factor."""

    claim: Claim
    baseline: Verdict
    factors: tuple[float, ...]
    verdicts: dict[str, tuple[Verdict, ...]]

    @property
    def robust(self) -> bool:
        return all(v == self.baseline for vs in self.verdicts.values() for v in vs)

    def changes(self) -> list[str]:
        """``name x0.5: verdict`` for every variation that changes the verdict."""
        out = []
        for name, vs in self.verdicts.items():
            for f, v in zip(self.factors, vs, strict=True):
                if v != self.baseline:
                    out.append(f"{name} x{f:g}: {v}")
        return out

    def to_dict(self) -> dict[str, Any]:
        return {
            "finding": self.claim.id,
            "metric": self.claim.metric,
            "baseline": self.baseline,
            "factors": list(self.factors),
            "verdicts": {k: list(v) for k, v in self.verdicts.items()},
            "robust": self.robust,
            "changes": self.changes(),
        }


def sensitivity(
    result: Any,
    claims: Sequence[ClaimResult],
    factors: Sequence[float] = FACTORS,
    summarise: Callable[..., dict[str, Any]] | None = None,
) -> list[SensitivityRow]:
    """The verdicts of the questionnaire ``claims`` (measured on ``result``, a
    :class:`~modularhil.feeding.study.StudyResult`) with each Likert-model parameter
    scaled by each factor. ``summarise`` is
    :func:`~modularhil.feeding.study.study_summary` unless given."""
    if summarise is None:
        from modularhil.feeding.study import study_summary

        summarise = study_summary
    modelled = [c for c in claims if c.claim.kind == "questionnaire"]
    if not modelled:
        return []
    base = result.likert
    grid: dict[str, dict[str, tuple[Verdict, ...]]] = {c.claim.id: {} for c in modelled}
    for name in base.parameter_names():
        per_factor: dict[str, list[Verdict]] = {c.claim.id: [] for c in modelled}
        for f in factors:
            summary = summarise(result, likert=base.scaled(name, f))
            values = participant_values(summary)
            for c in modelled:
                again = evaluate_claim(c.claim, summary, c.design, values)
                per_factor[c.claim.id].append(again.verdict)
        for cid, vs in per_factor.items():
            grid[cid][name] = tuple(vs)
    return [SensitivityRow(c.claim, c.verdict, tuple(factors), grid[c.claim.id]) for c in modelled]


def sensitivity_markdown(rows: Sequence[SensitivityRow]) -> str:
    """The table (parameter x finding: verdict at each factor) and a line per finding."""
    if not rows:
        return "No modelled questionnaire finding applies to this design.\n"
    factors = rows[0].factors
    pct = " / ".join(f"{(f - 1) * 100:+.0f}%" for f in factors)
    legend = ", ".join(f"{code} {v}" for v, code in VERDICT_CODES.items())
    lines = [
        f"Verdict of each modelled finding with one Likert-model parameter at {pct} "
        f"(cells: {pct}; {legend}).",
        "",
        "| parameter | " + " | ".join(r.claim.id for r in rows) + " |",
        "|---|" + "---|" * len(rows),
        "| (baseline) | " + " | ".join(VERDICT_CODES[r.baseline] for r in rows) + " |",
    ]
    for name in rows[0].verdicts:
        cells = [" / ".join(VERDICT_CODES[v] for v in r.verdicts[name]) for r in rows]
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    lines.append("")
    for r in rows:
        if r.robust:
            lines.append(f"- {r.claim.id}: robust ({r.baseline} under every variation)")
        else:
            lines.append(
                f"- {r.claim.id}: NOT robust ({r.baseline} at baseline; "
                + "; ".join(r.changes())
                + ")"
            )
    return "\n".join(lines) + "\n"
