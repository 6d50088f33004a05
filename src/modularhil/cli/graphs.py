"""``modularhil validate``, ``select`` and ``demo``: the core commands on a module-graph
file (check it, see which module a selector would ask, run the recovery loop)."""

from __future__ import annotations

import json
import math
from importlib import resources
from pathlib import Path
from typing import Annotated, Any

import numpy as np
import typer
from rich.table import Table

from modularhil.cli.common import app, fail, load_or_fail, open_events, out, progress_bar
from modularhil.cli.options import (
    MAX_TRIALS,
    AlgorithmOpt,
    EpsOpt,
    JsonOpt,
    LambdaOpt,
    SeedOpt,
    SelectorOpt,
    TauOpt,
)
from modularhil.events import EpisodeRecord, ExecutionEvent, ForwardPass, QueryEvent
from modularhil.graph import ModuleGraph
from modularhil.graphfile import graph_from_text
from modularhil.method import Method
from modularhil.objectives import (
    product_of_confidences,
    redundancy_dependent,
    reward_estimate,
    sum_of_uncertainties,
)
from modularhil.querying import ALGORITHMS
from modularhil.recovery import RecoveryLoop
from modularhil.selectors import SELECTORS
from modularhil.sim.logic_world import LogicWorld
from modularhil.view import SelectionView


def _method(selector: str, **params: Any) -> Method:
    """The method named on the command line (one of the paper's selectors; ``params``
    are Method's algorithm, tau, lam and eps), built once here so that a bad value is
    one error line before anything runs."""
    if selector not in SELECTORS:
        raise fail(f"unknown selector {selector!r} (choose from {', '.join(SELECTORS)})")
    try:
        method = Method(selector, **params)
        method.build()
    except ValueError as e:
        raise fail(str(e)) from None
    return method


def _num(x: float) -> float | None:
    return None if not math.isfinite(x) else float(x)


@app.command()
def validate(
    graph_file: Annotated[Path, typer.Argument(help="Module-graph file (.json, .yaml, .yml).")],
) -> None:
    """Check a module-graph file; print its topological order or one error line."""
    g = load_or_fail(graph_file)
    out.print(
        f"ok: {len(g)} modules, action {g.action!r}, expert confidence {g.expert_confidence:g}\n"
        f"topological order: {' -> '.join(g.order)}",
        highlight=False,
    )


@app.command()
def select(
    graph_file: Annotated[Path, typer.Argument(help="Module-graph file (.json, .yaml, .yml).")],
    selector: Annotated[
        str,
        typer.Option(help=f"Module selector: {', '.join(SELECTORS)}."),
    ] = "graph",
    queried: Annotated[
        str,
        typer.Option(help="Comma-separated modules already answered (confidence -> expert)."),
    ] = "",
    eps: EpsOpt = 1.0,
    t: Annotated[int, typer.Option(min=0, help="Timestep at which query costs are evaluated.")] = 0,
    as_json: JsonOpt = False,
) -> None:
    """Which module would be asked now, and the objective values behind the choice."""
    g = load_or_fail(graph_file)
    sel, _ = _method(selector, eps=eps).build()
    names = [n.strip() for n in queried.split(",") if n.strip()]
    for n in names:
        if n not in g:
            raise fail(f"--queried: no module {n!r} (modules: {', '.join(g.order)})")
    view = SelectionView.from_graph(g, asked=names, t=t)
    chosen = sel.select_name(view)
    objective = sel.objective(view)
    proxies = {
        "product_of_confidences": product_of_confidences(view.confidence),
        "sum_of_uncertainties": sum_of_uncertainties(view.confidence),
        "redundancy_dependent": redundancy_dependent(view.confidence, view.is_and),
        "reward_estimate": reward_estimate(view.confidence, view.is_and),
    }
    rows = [
        {
            "name": n,
            "gate": "AND" if view.is_and[i] else "OR",
            "confidence": float(view.confidence[i]),
            "query_cost": _num(float(view.cost[i])),
            "queried": bool(view.asked[i]),
            "objective": None if objective is None else _num(float(objective[i])),
        }
        for i, n in enumerate(view.names)
    ]
    if as_json:
        payload = {
            "selector": selector,
            "selected": chosen,
            "queried": names,
            "modules": rows,
            "proxies": proxies,
        }
        typer.echo(json.dumps(payload, indent=2))
        return
    table = Table(title=f"{selector} on {g.name or graph_file.name}")
    for col in ("module", "gate", "confidence", "query cost", "queried", "objective", ""):
        table.add_column(col, justify="left" if col in ("module", "") else "right")
    for r in rows:
        obj = "" if r["objective"] is None else f"{r['objective']:.4f}"
        table.add_row(
            str(r["name"]),
            str(r["gate"]),
            f"{r['confidence']:.3f}",
            "inf" if r["query_cost"] is None else f"{r['query_cost']:.3f}",
            "yes" if r["queried"] else "",
            obj,
            "<- ask" if r["name"] == chosen else "",
        )
    out.print(table)
    out.print(
        f"selected: [bold]{chosen if chosen is not None else 'none (act autonomously)'}[/]   "
        + "   ".join(f"{k}={v:.4f}" for k, v in proxies.items()),
        highlight=False,
    )


def _default_graph() -> ModuleGraph:
    text = resources.files("modularhil").joinpath("data/bite_acquisition.json").read_text()
    return graph_from_text(text, "json", "bite_acquisition.json")


def _episode(
    g: ModuleGraph, method: Method, seed: int, on_event: Any = None
) -> tuple[EpisodeRecord, LogicWorld]:
    world = LogicWorld.sample(g, np.random.default_rng(seed))
    sel, alg = method.build()
    loop = RecoveryLoop(g, world.policies(), sel, alg, on_event=on_event)
    return loop.run(True, world, world, seed=seed, faulty=world.faulty), world


@app.command()
def demo(
    graph_file: Annotated[
        Path | None,
        typer.Option("--graph", help="Module-graph file (default: the bite-acquisition chain)."),
    ] = None,
    selector: SelectorOpt = "graph",
    algorithm: AlgorithmOpt = "quc-wa",
    tau: TauOpt = 0.5,
    lam: LambdaOpt = 1.0,
    eps: EpsOpt = 1.0,
    seed: SeedOpt = 0,
    trials: Annotated[
        int,
        typer.Option(
            min=0,
            max=MAX_TRIALS,
            help="Episodes per selector in the comparison table (0: skip; the episode "
            "seeds are --seed, --seed + 1, ...).",
        ),
    ] = 100,
    events: Annotated[
        Path | None,
        typer.Option(
            help="Also write the episode's events to this JSON Lines file (missing "
            "folders are created)."
        ),
    ] = None,
) -> None:
    """Run the recovery loop on a Boolean logic-gate world and show what it did.

    Module correctness is drawn from the confidences, the simulated person answers
    each query with the module's correct output, and an execution succeeds when
    the action is True. Then every selector is compared on --trials episodes.
    """
    g = load_or_fail(graph_file) if graph_file is not None else _default_graph()
    if algorithm not in ALGORITHMS:
        raise fail(f"unknown algorithm {algorithm!r} (choose from {', '.join(ALGORITHMS)})")
    method = _method(selector, algorithm=algorithm, tau=tau, lam=lam, eps=eps)
    writer = open_events(events) if events is not None else None
    try:
        record, world = _episode(g, method, seed, writer)
    finally:
        if writer is not None:
            writer.close()
    out.print(
        f"[bold]{g.name or 'graph'}[/]: {len(g)} modules, faulty this episode: "
        f"{', '.join(world.faulty) or 'none'}; {selector} + {algorithm}, "
        f"horizon {2 * (len(g) + 1)}",
        highlight=False,
    )
    table = Table(title=f"episode (seed {seed})")
    for col in ("t", "event", "details"):
        table.add_column(col)
    for ev in record:
        if isinstance(ev, ForwardPass):
            detail = ", ".join(
                f"{n}={ev.outputs[n]} (c={ev.confidences[n]:.2f})" for n in ev.recomputed
            )
            table.add_row(str(ev.t), "forward pass", detail)
        elif isinstance(ev, QueryEvent):
            detail = f"ask {ev.module} (cost {ev.cost:.2f}): {ev.previous_output} -> {ev.answer}"
            if ev.invalidated:
                detail += f"; invalidated {', '.join(ev.invalidated)}"
            table.add_row(str(ev.t), "query", detail)
        elif isinstance(ev, ExecutionEvent):
            table.add_row(
                str(ev.t),
                "execute",
                f"action={ev.action}: {'success' if ev.success else 'failure'}",
            )
    out.print(table)
    metrics = record.metrics()
    out.print(
        "metrics: " + ", ".join(f"{k}={v:.6g}" for k, v in metrics.items()),
        highlight=False,
    )
    if events is not None:
        out.print(f"events written to {events}", highlight=False)
    if trials == 0:
        return
    comp = Table(
        title=f"every selector with {algorithm}, {trials} episodes "
        f"(seeds {seed}..{seed + trials - 1})"
    )
    for col in (
        "selector",
        "task cost (mean)",
        "query cost",
        "failed attempts",
        "timesteps",
        "compute ms",
    ):
        comp.add_column(col, justify="left" if col == "selector" else "right")
    with progress_bar() as bar:
        task = bar.add_task("comparing selectors", total=len(SELECTORS) * trials)
        for name in SELECTORS:
            other = _method(name, algorithm=algorithm, tau=tau, lam=lam, eps=eps)
            ms = []
            for k in range(trials):
                ms.append(_episode(g, other, seed + k)[0].metrics())
                bar.advance(task)
            per = {k: np.array([x[k] for x in ms]) for k in ms[0]}
            comp.add_row(
                name,
                f"{per['task_cost'].mean():.2f}",
                f"{np.median(per['query_cost']):.2f}",
                f"{np.median(per['failed_attempts']):.0f}",
                f"{np.median(per['total_timesteps']):.0f}",
                f"{1e3 * np.median(per['computation_time_s']):.3f}",
            )
    out.print(comp)
    out.print("(medians except task cost; compute = selector + querying-algorithm time)")
