"""Command-line options shared by several ``modularhil`` commands (one definition each)."""

from __future__ import annotations

from typing import Annotated

import typer

from modularhil.querying import ALGORITHMS
from modularhil.selectors import SELECTORS
from modularhil.sim.generator import STRUCTURES

SelectorOpt = Annotated[str, typer.Option(help=f"Module selector: {', '.join(SELECTORS)}.")]
AlgorithmOpt = Annotated[str, typer.Option(help=f"Querying algorithm: {', '.join(ALGORITHMS)}.")]
TauOpt = Annotated[float, typer.Option(help="Query-until-Confident threshold tau.")]
LambdaOpt = Annotated[float, typer.Option("--lambda", help="Workload-aware scale lambda.")]
EpsOpt = Annotated[float, typer.Option(help="GraphQuery's query-edge scale epsilon.")]
ModulesOpt = Annotated[int, typer.Option(help="Number of modules N (counts the state).")]
StructureOpt = Annotated[str, typer.Option(help=f"Redundancy: {', '.join(STRUCTURES)}.")]
ConfidencesOpt = Annotated[str, typer.Option(help="HIGH,LOW module confidences.")]
LowOpt = Annotated[int, typer.Option(help="Number of low-confidence modules k.")]
QueryCostOpt = Annotated[float, typer.Option(help="Nominal query cost Q.")]
BetaOpt = Annotated[float, typer.Option(help="Query-cost spread: q ~ U[(1-beta)Q, (1+beta)Q].")]
ExpertOpt = Annotated[float, typer.Option(help="Expert confidence c_expert.")]
JsonOpt = Annotated[bool, typer.Option("--json", help="Print a JSON object.")]
