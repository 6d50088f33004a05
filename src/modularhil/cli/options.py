"""Command-line options shared by several ``modularhil`` commands (one definition each).

Every option is checked while the command line is parsed, before a command runs, so
a refused run prints one line and writes nothing. Float options must be finite and
in their range; integer options have bounds (see :data:`MAX_MODULES`, :data:`MAX_SEED`,
:data:`MAX_TRIALS` for why).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path
from typing import Annotated

import typer

from modularhil.querying import ALGORITHMS
from modularhil.selectors import SELECTORS
from modularhil.sim.generator import STRUCTURES

MAX_MODULES = 1000
"""Largest --modules N. The paper goes to 100; a trial's random graph has about
0.15 N^2 edges, so time and memory grow with N^2: N = 1000 takes about 0.2 s and
5 MB per trial, N = 10000 would take minutes and gigabytes for the default 100."""

MAX_EVIDENCE_MODULES = 100
"""Largest N with the evidence-aware option: its belief over which modules are faulty
costs far more than the paper's selectors (with overlapping confidences N = 100 takes
about a second per trial, N = 300 about a minute)."""

MAX_SEED = 2**32 - 1
"""Seeds are 32-bit unsigned integers (every random generator used accepts them)."""

MAX_TRIALS = 1_000_000
"""Largest --trials: every trial's five metrics are kept (and, for reproduce,
written per cell), so memory and files grow with the number of trials."""


def finite(
    lo: float | None = None,
    hi: float | None = None,
    *,
    lo_open: bool = False,
    hi_open: bool = False,
) -> Callable[[float], float]:
    """An option callback refusing NaN, infinities and values outside [lo, hi]
    (an end excluded with ``lo_open`` / ``hi_open``)."""
    if lo is not None and hi is not None:
        what = f" in {'(' if lo_open else '['}{lo:g}, {hi:g}{')' if hi_open else ']'}"
    elif lo is not None:
        what = f" {'>' if lo_open else '>='} {lo:g}"
    else:
        what = ""

    def check(value: float) -> float:
        ok = math.isfinite(value)
        if ok and lo is not None:
            ok = value > lo if lo_open else value >= lo
        if ok and hi is not None:
            ok = value < hi if hi_open else value <= hi
        if not ok:
            raise typer.BadParameter(f"must be a finite number{what}, got {value!r}")
        return value

    return check


def parse_confidences(text: str) -> tuple[float, float]:
    """``HIGH,LOW`` as two finite numbers in [0, 1] (ValueError otherwise)."""
    parts = text.split(",")
    try:
        if len(parts) != 2:
            raise ValueError
        high, low = (float(x) for x in parts)
    except ValueError:
        raise ValueError(f"must be HIGH,LOW (e.g. 1.0,0.1), got {text!r}") from None
    for x in (high, low):
        if not (math.isfinite(x) and 0.0 <= x <= 1.0):
            raise ValueError(f"HIGH and LOW must be finite numbers in [0, 1], got {text!r}")
    return high, low


def _check_confidences(text: str) -> str:
    try:
        parse_confidences(text)
    except ValueError as e:
        raise typer.BadParameter(str(e)) from None
    return text


SelectorOpt = Annotated[str, typer.Option(help=f"Module selector: {', '.join(SELECTORS)}.")]
AlgorithmOpt = Annotated[str, typer.Option(help=f"Querying algorithm: {', '.join(ALGORITHMS)}.")]
TauOpt = Annotated[
    float,
    typer.Option(help="Query-until-Confident threshold tau, in [0, 1].", callback=finite(0, 1)),
]
LambdaOpt = Annotated[
    float,
    typer.Option("--lambda", help="Workload-aware scale lambda, >= 0.", callback=finite(0)),
]
EpsOpt = Annotated[
    float,
    typer.Option(
        help="GraphQuery's query-edge scale epsilon, > 0.", callback=finite(0, lo_open=True)
    ),
]
ModulesOpt = Annotated[
    int,
    typer.Option(
        min=2,
        max=MAX_MODULES,
        help=f"Number of modules N, counting the state: 2 to {MAX_MODULES} (the paper goes "
        "to 100; time and memory grow with N^2).",
    ),
]
StructureOpt = Annotated[str, typer.Option(help=f"Redundancy: {', '.join(STRUCTURES)}.")]
ConfidencesOpt = Annotated[
    str,
    typer.Option(help="HIGH,LOW module confidences, each in [0, 1].", callback=_check_confidences),
]
LowOpt = Annotated[
    int | None,
    typer.Option(
        min=0,
        help="Number of low-confidence modules k, at most N-1 (default: 3, or N-1 when "
        "N is smaller).",
    ),
]
DEFAULT_LOW = 3
QueryCostOpt = Annotated[
    float, typer.Option(help="Nominal query cost Q, >= 0.", callback=finite(0))
]
BetaOpt = Annotated[
    float,
    typer.Option(
        help="Query-cost spread beta in [0, 1]: q ~ U[(1-beta)Q, (1+beta)Q].",
        callback=finite(0, 1),
    ),
]
ExpertOpt = Annotated[
    float, typer.Option(help="Expert confidence c_expert, in [0, 1].", callback=finite(0, 1))
]
SeedOpt = Annotated[
    int,
    typer.Option(min=0, max=MAX_SEED, help="Seed: the same seed gives the same numbers."),
]
JsonOpt = Annotated[bool, typer.Option("--json", help="Print a JSON object.")]
WeightsOpt = Annotated[
    Path | None, typer.Option(help="Offline model weights (.npz); default: the shipped ones.")
]
"""The feeding commands' offline models."""
CalibrationOpt = Annotated[
    Path | None,
    typer.Option(help="Fitted module calibration (JSON); default: the shipped one."),
]
"""The feeding commands' module calibration."""

IntervalRuleOpt = Annotated[
    str,
    typer.Option(
        "--interval-rule",
        help="The interval rule's reading: paper (0 outside I_top, on either side) or "
        "one-sided (beyond I_top's confident end counts as confident).",
    ),
]
"""The interval rule's reading of the module calibration (``feeding study``)."""
SessionIntervalRuleOpt = Annotated[
    str | None,
    typer.Option(
        "--interval-rule",
        help="The interval rule's reading: paper (0 outside I_top, on either side) or "
        "one-sided (beyond I_top's confident end counts as confident). Default: paper, "
        "or with --resume the session's own.",
    ),
]
"""``--interval-rule`` of ``feeding run`` and ``serve`` (kept in the session spec)."""
