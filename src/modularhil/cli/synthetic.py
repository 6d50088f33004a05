"""``modularhil simulate``, ``reproduce`` and ``recommend`` (the synthetic study)."""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Annotated, Any

import typer

from modularhil.cli.common import app, err, fail, load_or_fail, out, output_folder, progress_bar
from modularhil.cli.options import (
    DEFAULT_LOW,
    MAX_EVIDENCE_MODULES,
    MAX_MODULES,
    MAX_TRIALS,
    AlgorithmOpt,
    BetaOpt,
    ConfidencesOpt,
    EpsOpt,
    ExpertOpt,
    JsonOpt,
    LambdaOpt,
    LowOpt,
    ModulesOpt,
    QueryCostOpt,
    SeedOpt,
    StructureOpt,
    TauOpt,
)
from modularhil.cli.options import parse_confidences as _parse_confidences
from modularhil.graph import OBSERVATION_MODELS
from modularhil.querying import ALGORITHMS
from modularhil.selectors import BEYOND_SELECTORS, SELECTORS
from modularhil.sim.engine import METRICS
from modularhil.sim.generator import WorldSetting
from modularhil.sim.statistics import describe_all

DEFAULT_OUT = Path("out/reproduce")

METRIC_TITLES = {
    "task_cost": "Task Cost",
    "query_cost": "Query Cost",
    "failed_attempts": "Failed Attempts",
    "computation_time_s": "Computation Time (s)",
    "total_timesteps": "Total Timesteps",
}


def parse_confidences(text: str) -> tuple[float, float]:
    try:
        return _parse_confidences(text)
    except ValueError as e:
        raise fail(f"--confidences {e}") from None


def low_for(low: int | None, modules: int) -> int:
    """The number of low modules: the default 3 (clamped to N-1 when the trials are
    drawn, as in the grids), or an explicit --low, which must fit in N-1 modules."""
    if low is None:
        return DEFAULT_LOW
    if low > modules - 1:
        raise fail(
            f"--low {low}: at most N-1 = {modules - 1} modules can be low "
            f"(--modules {modules} counts the state)"
        )
    return low


def trial_chunks(trials: int, modules: int, evidence: bool = False) -> list[range]:
    """Trial indices in chunks of about the same work (a trial's graph has ~0.15 N^2
    edges; the evidence-aware belief costs far more), so progress moves steadily and
    memory stays bounded. Results do not depend on the chunks: each trial depends
    only on the seed, the setting and its index."""
    work = 1000 * modules if evidence else modules * modules
    size = max(1, min(1000, 100_000 // work))
    return [range(a, min(a + size, trials)) for a in range(0, trials, size)]


SimTrialsOpt = Annotated[
    int, typer.Option(min=1, max=MAX_TRIALS, help=f"Number of trials (1 to {MAX_TRIALS:,}).")
]


def _need_experiments() -> None:
    try:
        import matplotlib  # noqa: F401
        import pandas  # noqa: F401
        import pyarrow  # noqa: F401
    except ImportError as e:
        raise fail(
            f"this command needs the experiments extra ({e.name} is missing): "
            "pip install 'modularhil[experiments]'"
        ) from None


@app.command()
def simulate(
    selector: Annotated[
        str,
        typer.Option(
            help=f"Module selector: {', '.join(SELECTORS)}; beyond the paper: "
            f"{', '.join(BEYOND_SELECTORS)}, planner (voi and planner need --evidence; "
            "the planner decides whether to ask too, so --algorithm is ignored)."
        ),
    ] = "graph",
    algorithm: AlgorithmOpt = "quc-wa",
    modules: ModulesOpt = 10,
    structure: StructureOpt = "all-and",
    confidences: ConfidencesOpt = "1.0,0.1",
    low: LowOpt = None,
    query_cost: QueryCostOpt = 0.32,
    beta: BetaOpt = 0.0,
    expert: ExpertOpt = 1.0,
    tau: TauOpt = 0.5,
    lam: LambdaOpt = 1.0,
    eps: EpsOpt = 1.0,
    trials: SimTrialsOpt = 100,
    seed: SeedOpt = 0,
    workload: Annotated[
        str,
        typer.Option(
            help="constant: q_i fixed; history: q_i(t) = q_i * (1 + 0.5 sum_k exp(-(t - t_k) / 3)) "
            "over earlier queries (a history-aware workload model)."
        ),
    ] = "constant",
    evidence: Annotated[
        bool,
        typer.Option(
            "--evidence",
            help="The evidence-aware option (beyond the paper): selectors and algorithms "
            "see posterior confidences given the answers and outcomes so far, and an "
            "execution the evidence says must fail is not repeated. N up to "
            f"{MAX_EVIDENCE_MODULES} (it costs far more per trial).",
        ),
    ] = False,
    observations: Annotated[
        str | None,
        typer.Option(
            help="With --evidence: what the belief may read from an answer -- "
            "answers-reveal-inputs (the synthetic expert's semantics, the default) or "
            "changed-only (only whether the answer changed the module's output, as on a "
            "real robot; exact belief only, at most 14 uncertain modules).",
        ),
    ] = None,
    task_weight: Annotated[
        float,
        typer.Option(
            min=0.0,
            help="The planner's price of a failed task, in query-cost units "
            "(--selector planner only).",
        ),
    ] = 10.0,
    planner: Annotated[
        str,
        typer.Option(
            help="Which planner --selector planner plays: exact (expectimin over belief "
            "states: seconds per trial near 10 uncertain modules), rollout (one step of "
            "lookahead over TopoQuery + Query-then-Execute), or auto: exact up to 10 "
            "uncertain modules with a sure expert and 5 with a noisy one, the rollout "
            "beyond.",
        ),
    ] = "auto",
    rollout_samples: Annotated[
        int | None,
        typer.Option(
            min=1,
            help="Worlds sampled per decision by the rollout planner (--selector planner "
            "beyond exact planning's reach: more than 10 uncertain modules with a sure "
            "expert, 5 with a noisy one). Default 32.",
        ),
    ] = None,
    rollout_candidates: Annotated[
        int | None,
        typer.Option(
            min=0,
            help="Unanswered modules of highest posterior fault probability the rollout "
            "planner tries at each decision, besides executing and its base's choice. "
            "Default 16.",
        ),
    ] = None,
    attempt_weight: Annotated[
        float,
        typer.Option(
            min=0.0,
            help="The planner's price of each failed attempt, in query-cost units "
            "(0: executions are free tests). With a price the exact planner keys every "
            "belief by the time left, which makes it slower.",
        ),
    ] = 0.0,
    as_json: JsonOpt = False,
) -> None:
    """Simulate one setting of the synthetic study and summarise the five metrics.

    Trials depend only on the seed, the setting and their index, so the same seed
    gives the same trials for every selector and algorithm.
    """
    from modularhil.method import Method

    high, lo = parse_confidences(confidences)
    k_low = low_for(low, modules)
    if evidence and modules > MAX_EVIDENCE_MODULES:
        raise fail(
            f"--evidence works up to --modules {MAX_EVIDENCE_MODULES} (its belief costs "
            f"far more per trial than the paper's selectors), got {modules}"
        )
    if selector == "voi" and not evidence:
        raise fail("--selector voi needs --evidence (it scores modules by the posterior belief)")
    if selector == "planner" and not evidence:
        raise fail("--selector planner needs --evidence (it plans over the posterior belief)")
    if observations is not None and not evidence:
        raise fail("--observations needs --evidence (it says what the belief may read)")
    if observations is not None and observations not in OBSERVATION_MODELS:
        raise fail(
            f"unknown --observations {observations!r} (choose from {', '.join(OBSERVATION_MODELS)})"
        )
    if algorithm not in ALGORITHMS:
        raise fail(f"unknown algorithm {algorithm!r} (choose from {', '.join(ALGORITHMS)})")
    if planner != "auto" and selector != "planner":
        raise fail(f"--planner {planner} chooses the planner of --selector planner only")
    if workload not in ("constant", "history"):
        raise fail(f"unknown workload {workload!r} (choose from constant, history)")
    try:
        world = WorldSetting(modules, structure, high, lo, k_low, query_cost, beta, expert)
        method = Method(
            selector,
            algorithm,
            tau,
            lam,
            eps,
            evidence=evidence,
            observations=observations,
            task_weight=task_weight,
            planner=planner,
        )
        planned = selector == "planner"
        sel, alg = (None, None) if planned else method.build()
    except ValueError as e:
        raise fail(str(e)) from None
    from modularhil.planning import RolloutPolicy
    from modularhil.sim.engine import HistoryWorkload, run_trials
    from modularhil.sim.evidence_episode import EXACT_UP_TO, planner_for

    if observations == "changed-only" and world.uncertain > EXACT_UP_TO:
        raise fail(
            "--observations changed-only needs the exact belief (the planner too): "
            f"at most {EXACT_UP_TO} modules with confidence strictly between 0 and 1, "
            f"this setting has {world.uncertain}"
        )
    schedule = HistoryWorkload() if workload == "history" else None
    policy = (
        planner_for(
            method, world, schedule, rollout_samples, seed, rollout_candidates, attempt_weight
        )
        if planned
        else None
    )
    if attempt_weight and not planned:
        raise fail("--attempt-weight prices failed attempts in --selector planner only")
    tic = time.perf_counter()
    parts: list[dict[str, Any]] = []
    with progress_bar() as bar:
        task = bar.add_task(f"{trials} trials, N={modules}", total=trials)
        for chunk in trial_chunks(trials, modules, evidence):
            parts.append(
                run_trials(world, sel, alg, chunk, seed, schedule, evidence, observations, policy)
            )
            bar.advance(task, len(chunk))
    wall = time.perf_counter() - tic
    import numpy as np

    cols = {m: np.concatenate([p[m] for p in parts]) for m in METRICS}
    stats = describe_all(cols)
    setting: dict[str, Any] = {
        "selector": selector,
        "algorithm": algorithm,
        "modules": modules,
        "structure": structure,
        "confidences": [high, lo],
        "low": k_low,
        "query_cost": query_cost,
        "beta": beta,
        "expert": expert,
        "tau": tau,
        "lambda": lam,
        "eps": eps,
        "workload": workload,
        "evidence": evidence,
        "observations": observations or ("answers-reveal-inputs" if evidence else None),
        "seed": seed,
    }
    if planned:
        setting["task_weight"] = task_weight
        setting["algorithm"] = None
        setting["algorithm_ignored"] = (
            f"--algorithm {algorithm} is ignored: the planner decides whether to ask"
        )
        if isinstance(policy, RolloutPolicy):
            setting["planner"] = "rollout"
            setting["rollout"] = policy.describe()
        else:
            setting["planner"] = "exact"
            setting["attempt_weight"] = attempt_weight
    if as_json:
        typer.echo(json.dumps({"setting": setting, "metrics": stats, "trials": trials}, indent=2))
        return
    from rich.table import Table

    table = Table(
        title=f"{method.label}: N={modules}, {structure}, ({high:g}, {lo:g}), "
        f"Q={query_cost:g}, beta={beta:g}, c_expert={expert:g}; {trials} trials"
    )
    for col in ("metric", "mean", "median", "q1", "q3"):
        table.add_column(col, justify="left" if col == "metric" else "right")
    for m in METRICS:
        s = stats[m]
        fmt = "{:.3g}" if m == "computation_time_s" else "{:.3f}"
        table.add_row(METRIC_TITLES[m], *(fmt.format(s[k]) for k in ("mean", "median", "q1", "q3")))
    out.print(table)
    out.print(f"{trials} trials in {wall:.2f} s (seed {seed})", highlight=False)


@app.command()
def reproduce(
    out_dir: Annotated[
        Path, typer.Option("--out", help="Output folder (resumed if it exists).")
    ] = DEFAULT_OUT,
    trials: Annotated[
        int, typer.Option(min=1, max=MAX_TRIALS, help=f"Trials per cell (1 to {MAX_TRIALS:,}).")
    ] = 100,
    only: Annotated[
        list[str] | None,
        typer.Option(
            help="Only this figure (repeatable): fig4, num-modules, structure, confidence, "
            "query-cost, expert, heterogeneity."
        ),
    ] = None,
    seed: SeedOpt = 0,
    executor: Annotated[str, typer.Option(help="local (worker processes) or dask.")] = "local",
    scheduler: Annotated[
        str | None, typer.Option(help="Dask scheduler address for --executor dask.")
    ] = None,
    workers: Annotated[
        int | None,
        typer.Option(
            min=1,
            help="Local worker processes (default: all cores; at most 4 per core).",
        ),
    ] = None,
    beyond: Annotated[
        bool | None,
        typer.Option(
            help="Also run the evidence-aware study (beyond the paper): its figure and "
            "report section. Default: on when every figure is drawn."
        ),
    ] = None,
) -> None:
    """Run the paper's synthetic study: every figure's grid, the figures and report.md.

    Each finished cell is written at once; rerunning with the same --out, --trials
    and --seed resumes an interrupted run without recomputing finished cells.
    """
    _need_experiments()
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TimeElapsedColumn

    from modularhil.experiments.reproduce import figure_names
    from modularhil.experiments.reproduce import reproduce as run
    from modularhil.experiments.runner import check_workers

    try:
        figure_names(only)
    except ValueError as e:
        raise fail(str(e)) from None
    try:
        check_workers(workers)
    except ValueError as e:
        raise fail(f"--{e}") from None
    if executor not in ("local", "dask"):
        raise fail(f"unknown executor {executor!r} (choose from local, dask)")
    if executor == "dask" and not scheduler:
        raise fail("--executor dask needs --scheduler ADDRESS")
    output_folder(out_dir, "--out")  # after every check: a refused run writes nothing
    with Progress(
        "[progress.description]{task.description}",
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        console=err,
    ) as bar:
        task = bar.add_task("cells", total=None)
        result = run(
            out_dir,
            trials=trials,
            seed=seed,
            only=only,
            executor=executor,
            workers=workers,
            scheduler=scheduler,
            progress=lambda k: bar.advance(task, k),
            total=lambda k: bar.update(task, total=k),
            beyond=beyond,
        )
    out.print(
        f"{result.cells} cells x {trials} trials in {result.grid_wall_s:.1f} s -> {result.out}\n"
        f"trials: {result.out / 'trials.parquet'}\nsummary: {result.out / 'summary.csv'}\n"
        f"figures: {', '.join(p.name for p in result.figures)}\nreport: {result.report}",
        highlight=False,
    )


@app.command()
def recommend(
    graph_file: Annotated[
        Path | None,
        typer.Option("--graph", help="Describe the system by its module-graph file."),
    ] = None,
    modules: ModulesOpt = 10,
    structure: StructureOpt = "all-and",
    confidences: ConfidencesOpt = "1.0,0.1",
    low: LowOpt = None,
    query_cost: QueryCostOpt = 0.32,
    beta: BetaOpt = 0.0,
    expert: ExpertOpt = 1.0,
    metric: Annotated[
        str,
        typer.Option(
            help="The metric that matters most: task_cost, total_timesteps, query_cost, "
            "failed_attempts or computation_time_s (the rest keep the default order)."
        ),
    ] = "task_cost",
    trials: Annotated[
        int,
        typer.Option(
            min=2,
            max=MAX_TRIALS,
            help="Trials per candidate and setting (at least 2: sampling error needs two).",
        ),
    ] = 100,
    seed: SeedOpt = 0,
    beyond: Annotated[
        bool,
        typer.Option(
            "--beyond",
            help="Also consider the methods beyond the paper (the evidence-aware option, "
            "ValueOfInformation, HybridQuery, and a planner: the exact one up to N = 8, "
            "the rollout up to N = 50).",
        ),
    ] = False,
    as_json: JsonOpt = False,
) -> None:
    """Recommend a module selector and querying algorithm for a system.

    Simulates the closest synthetic setting for every selector/algorithm pair, ranks
    them by the metric order (ties within sampling error), breaks ties by robustness
    at neighbouring settings and then by Computation Time, as the paper does for its
    feeding system.
    """
    from modularhil.experiments.recommend import (
        DEFAULT_ORDER,
        RANKABLE,
        candidates,
        paper_note,
        world_from_graph,
    )
    from modularhil.experiments.recommend import recommend as run

    if metric not in RANKABLE:
        raise fail(f"unknown metric {metric!r} (choose from {', '.join(RANKABLE)})")
    try:
        if graph_file is not None:
            g = load_or_fail(graph_file)
            if len(g) + 1 > MAX_MODULES:
                raise fail(
                    f"--graph {graph_file}: {len(g)} modules; recommend simulates graphs of "
                    f"up to {MAX_MODULES - 1} modules (N = {MAX_MODULES} with the state)"
                )
            world = world_from_graph(g)
        else:
            high, lo = parse_confidences(confidences)
            k_low = low_for(low, modules)
            world = WorldSetting(modules, structure, high, lo, k_low, query_cost, beta, expert)
    except ValueError as e:
        raise fail(str(e)) from None
    order = (metric, *[m for m in DEFAULT_ORDER if m != metric])
    n = len(candidates(beyond, world))
    with err.status(f"simulating {n} candidates x {trials} trials..."):
        rec = run(world, order, trials, seed, beyond=beyond)
    note = paper_note(rec)
    if as_json:
        payload = {
            "setting": {k: getattr(world, k) for k in world.__dataclass_fields__},
            "order": list(order),
            "recommended": {
                "selector": rec.chosen.selector,
                "algorithm": rec.chosen.algorithm,
                "evidence": rec.chosen.evidence,
                "label": rec.chosen.label,
            },
            "tied": rec.tied,
            "steps": rec.steps,
            "note": note,
            "ranking": [
                {
                    "selector": r.method.selector,
                    "algorithm": r.method.algorithm,
                    "evidence": r.method.evidence,
                    "label": r.method.label,
                    "mean": r.mean,
                    "median": r.median,
                }
                for r in rec.table
            ],
        }
        typer.echo(json.dumps(payload, indent=2))
        return
    from rich.table import Table

    w = world
    table = Table(
        title=f"N={w.modules}, {w.structure}, ({w.c_high:g}, {w.c_low:g}) x{w.low}, "
        f"Q={w.query_cost:g}, beta={w.beta:g}, c_expert={w.expert:g}; {trials} trials"
    )
    for col in (
        "rank",
        "selector + algorithm",
        "task cost",
        "timesteps",
        "query cost",
        "failed",
        "compute ms",
    ):
        table.add_column(col, justify="left" if col == "selector + algorithm" else "right")
    for i, r in enumerate(rec.table[:12], 1):
        mark = " <- recommended" if r.method == rec.chosen else ""
        table.add_row(
            str(i),
            r.method.label + mark,
            f"{r.mean['task_cost']:.2f}",
            f"{r.mean['total_timesteps']:.2f}",
            f"{r.mean['query_cost']:.2f}",
            f"{r.mean['failed_attempts']:.2f}",
            f"{1e3 * r.median['computation_time_s']:.3f}",
        )
    out.print(table)
    out.print("(means; ranked by " + " > ".join(order) + ")", highlight=False)
    out.print(f"recommended: [bold]{rec.chosen.label}[/]", highlight=False)
    for step in rec.steps:
        out.print(f"  - {step}", highlight=False)
    if note:
        out.print(f"note: {note}", highlight=False)
