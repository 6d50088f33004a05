"""The ``modularhil`` command line."""

from __future__ import annotations

import inspect
import json
import math
import sys
from collections.abc import Sequence
from importlib import resources
from pathlib import Path
from typing import Annotated, Any

import numpy as np
import typer
from rich.console import Console
from rich.markup import escape
from rich.table import Table
from typer.core import TyperGroup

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
from modularhil.events import (
    EpisodeRecord,
    ExecutionEvent,
    ForwardPass,
    JsonlEventWriter,
    QueryEvent,
)
from modularhil.graph import GraphError, ModuleGraph
from modularhil.graphfile import graph_from_text, load_graph
from modularhil.objectives import (
    product_of_confidences,
    redundancy_dependent,
    reward_estimate,
    sum_of_uncertainties,
)
from modularhil.querying import ALGORITHMS, make_algorithm
from modularhil.recovery import RecoveryLoop
from modularhil.selectors import SELECTORS, GraphQuery, ModuleSelector, make_selector
from modularhil.sim.logic_world import LogicWorld
from modularhil.view import SelectionView

_CLICK_ERROR: type[Exception] = next(
    c for c in typer.BadParameter.__mro__ if c.__name__ == "ClickException"
)
"""Click's base class of the errors it shows to the user (bad options, usage)."""


class OneLineErrors(TyperGroup):
    """The root command group: a command-line usage error (an unknown option, a value
    out of range) is one line ``error: ...`` on stderr, exit code 2, like every other
    error of the command line (which exit with 1)."""

    def main(
        self,
        args: Sequence[str] | None = None,
        prog_name: str | None = None,
        complete_var: str | None = None,
        standalone_mode: bool = True,
        windows_expand_args: bool = True,
        **extra: Any,
    ) -> Any:
        _whole_first_paragraphs(self)
        inner = (args, prog_name, complete_var, False, windows_expand_args)
        if not standalone_mode:
            return super().main(*inner, **extra)
        try:
            code = super().main(*inner, **extra)
        except _CLICK_ERROR as e:
            code = getattr(e, "exit_code", 2)
            if type(e).__name__ == "NoArgsIsHelpError":  # no arguments: the help page
                e.show()  # type: ignore[attr-defined]
                sys.exit(code)
            message = e.format_message()  # type: ignore[attr-defined]
            ctx = getattr(e, "ctx", None)
            if ctx is not None:
                message += f" (see '{ctx.command_path} --help')"
            fail(message)
            sys.exit(code)
        except typer.Abort:
            fail("aborted")
            sys.exit(1)
        sys.exit(code if isinstance(code, int) else 0)


def _whole_first_paragraphs(group: Any) -> None:
    """Command lists show each command's whole first paragraph, wrapped (not cut
    off at the terminal width with "...")."""
    for cmd in getattr(group, "commands", {}).values():
        if not cmd.short_help and cmd.help:
            first = inspect.cleandoc(cmd.help).split("\n\n")[0]
            cmd.short_help = " ".join(first.split())
        _whole_first_paragraphs(cmd)


def _wrap_whole_names() -> None:
    """Help text never breaks inside a hyphenated name ("quc-wa", "brute-force"):
    those are values to type, and "quc-" / "wa" on two lines reads as two words.
    Click (and the copy typer vendors) import their wrapper class at every call."""
    import importlib

    for name in ("click._textwrap", "typer._click._textwrap"):
        try:
            module = importlib.import_module(name)
        except ImportError:
            continue
        base = getattr(module, "TextWrapper")  # noqa: B009
        if getattr(base, "whole_names", False):
            continue

        class WholeNames(base):  # type: ignore[misc, valid-type]
            whole_names = True

            def __init__(self, *args: Any, **kwargs: Any) -> None:
                kwargs.setdefault("break_on_hyphens", False)
                super().__init__(*args, **kwargs)

        setattr(module, "TextWrapper", WholeNames)  # noqa: B010


_wrap_whole_names()


app = typer.Typer(
    cls=OneLineErrors,
    help="Human-in-the-loop failure recovery for modular robot policies.",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    add_completion=False,
    # Plain help pages: boolean flags show as flags (no "<bool>"), and help text is
    # wrapped to the terminal as paragraphs. Every sub-command and sub-app inherits it.
    rich_markup_mode=None,
)
out = Console(soft_wrap=True)
err = Console(stderr=True)


def fail(message: str) -> typer.Exit:
    """Print ``error: message`` (one line, taken literally) and return the exit to raise."""
    message = " ".join(str(message).split())
    err.print(f"[bold red]error:[/] {escape(message)}", highlight=False, soft_wrap=True)
    return typer.Exit(code=1)


def load_or_fail(path: Path) -> ModuleGraph:
    """Load a graph file, or exit with one error line."""
    try:
        return load_graph(path)
    except GraphError as e:
        raise fail(str(e)) from None


def output_file(path: Path, option: str) -> Path:
    """Make ``path`` ready to be written: missing parent folders are created; an
    existing folder in its place, or a parent that cannot be made, is one error line."""
    if path.is_dir():
        raise fail(f"{option} {path}: is a folder, not a file")
    blocking = next((p for p in path.parents if p.exists()), None)
    if blocking is not None and not blocking.is_dir():
        raise fail(f"{option} {path}: {blocking} is a file, not a folder")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise fail(f"{option} {path}: cannot create its folder ({e.strerror or e})") from None
    if not path.parent.is_dir():
        raise fail(f"{option} {path}: {path.parent} is not a folder")
    return path


def output_folder(path: Path, option: str) -> Path:
    """Make the folder ``path`` (and missing parents), or fail with one line."""
    if path.exists() and not path.is_dir():
        raise fail(f"{option} {path}: exists and is not a folder")
    blocking = next((p for p in path.parents if p.exists()), None)
    if blocking is not None and not blocking.is_dir():
        raise fail(f"{option} {path}: {blocking} is a file, not a folder")
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise fail(f"{option} {path}: cannot create the folder ({e.strerror or e})") from None
    return path


def open_events(path: Path) -> JsonlEventWriter:
    """A JSON Lines event writer on ``path`` (parent folders created), or one error line."""
    output_file(path, "--events")
    try:
        return JsonlEventWriter(path)
    except OSError as e:
        raise fail(f"--events {path}: cannot write ({e.strerror or e})") from None


def progress_bar() -> Any:
    """A progress bar on stderr (never on stdout, which may carry --json), removed
    when done; nothing at all when stderr is not a terminal (a log file stays clean)."""
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TimeElapsedColumn

    return Progress(
        "[progress.description]{task.description}",
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        console=err,
        transient=True,
        disable=not err.is_terminal,
    )


def _selector(name: str, eps: float) -> ModuleSelector:
    if name not in SELECTORS:
        raise fail(f"unknown selector {name!r} (choose from {', '.join(SELECTORS)})")
    try:
        return GraphQuery(eps=eps) if name == "graph" else make_selector(name)
    except ValueError as e:
        raise fail(str(e)) from None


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
    sel = _selector(selector, eps)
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
    g: ModuleGraph,
    sel: ModuleSelector,
    algorithm: str,
    tau: float,
    lam: float,
    seed: int,
    on_event: Any = None,
) -> tuple[EpisodeRecord, LogicWorld]:
    world = LogicWorld.sample(g, np.random.default_rng(seed))
    loop = RecoveryLoop(
        g, world.policies(), sel, make_algorithm(algorithm, tau=tau, lam=lam), on_event=on_event
    )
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
    sel = _selector(selector, eps)
    try:
        make_algorithm(algorithm, tau=tau, lam=lam)
    except ValueError as e:
        raise fail(str(e)) from None
    writer = open_events(events) if events is not None else None
    try:
        record, world = _episode(g, sel, algorithm, tau, lam, seed, writer)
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
            s = _selector(name, eps)
            ms = []
            for k in range(trials):
                ms.append(_episode(g, s, algorithm, tau, lam, seed + k)[0].metrics())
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


def main() -> None:
    """Entry point of the ``modularhil`` script."""
    try:
        app()
    except KeyboardInterrupt:  # pragma: no cover
        err.print("interrupted")
        sys.exit(130)


# The synthetic-study commands register themselves on ``app``.
from modularhil.cli import (  # noqa: E402, F401
    analysis,
    calibrate,
    feeding,
    session,
    synthetic,
)
